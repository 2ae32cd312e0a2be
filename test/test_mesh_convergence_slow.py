"""The issue's mesh check: the `realtime` preset within 10 % of the `refined` mesh on the peak
and the cutting force (2 mm/s, 15 mmHg, runs that stop 0.3 mm past full width). One refined
run takes 10-20 min on a 2-core machine, so this test runs only when asked:

    CORNEAL_CUT_SIM_SLOW=1 .venv/bin/python -m pytest test/test_mesh_convergence_slow.py

`corneal-cut-sim validate --checks` measures the same (and the mass-scaling check) on whole runs.
"""
import os
from dataclasses import replace

import pytest

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.scenario.insertion import Insertion
from corneal_cut_sim.validation import MESH_TOL, features_of

pytestmark = pytest.mark.skipif(os.environ.get("CORNEAL_CUT_SIM_SLOW") != "1",
                                reason="slow (one refined-mesh run): set CORNEAL_CUT_SIM_SLOW=1")


def test_realtime_within_10_percent_of_refined():
    base = replace(load_insertion_config(), travel_m=1.9e-3, hold_s=0.0)
    feats = {m: features_of(Insertion(replace(base, mesh=m)).run())
             for m in ("realtime", "refined")}
    for key in ("peak_force_n", "cutting_force_n"):
        a, b = feats["realtime"][key], feats["refined"][key]
        assert abs(a - b) / b < MESH_TOL, (key, a, b)
