"""The issue's mesh check: the `realtime` and `refined` presets agree within 5 % on the peak P,
the plateau (Q..R) and the cutting force (Q..full width), at 2 mm/s and 15 mmHg, through a
puncture of the posterior layer at the load A t_L^2 = 0.05 N (P about 0.23 N and a 12 % drop,
the paper's; A is set from the configured layer thickness t_L). The runs stop at 2.7 mm, past
T (the force is back to zero by 2.5 mm). The refined run takes 2-4 minutes on a 2-core machine
(the realtime one 20 s; the test 3.7 min in all), so it runs only when asked:

    CORNEAL_CUT_SIM_SLOW=1 .venv/bin/python -m pytest test/test_mesh_convergence_slow.py

`corneal-cut-sim validate --checks` measures the peak and the cutting force on whole runs.
"""
import math
import os
from dataclasses import replace

import pytest

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.scenario.insertion import Insertion
from corneal_cut_sim.validation import MESH_TOL, features_of

pytestmark = pytest.mark.skipif(os.environ.get("CORNEAL_CUT_SIM_SLOW") != "1",
                                reason="slow (one refined-mesh run): set CORNEAL_CUT_SIM_SLOW=1")

LAYER_LOAD_N = 0.05  # A t_L^2, whole eye


def test_realtime_within_5_percent_of_refined():
    base = load_insertion_config()
    mat = replace(base.material,
                  failure_stress_pa=LAYER_LOAD_N / base.material.puncture_layer_m ** 2)
    base = replace(base, material=mat, travel_m=2.7e-3, hold_s=0.0)
    feats = {m: features_of(Insertion(replace(base, mesh=m)).run())
             for m in ("realtime", "refined")}
    for m, f in feats.items():
        print(f"{m}: P {f['peak_force_n']:.4f} N at {f['peak_insertion_m'] * 1e3:.3f} mm, drop "
              f"{f['drop_fraction']:.1%}, plateau {f['plateau_force_n']:.4f} N, cutting force "
              f"{f['cutting_force_n']:.4f} N")
        assert f["has_pqrst"] and 0.6e-3 < f["peak_insertion_m"] < 1.3e-3, m  # the puncture
    for key in ("peak_force_n", "plateau_force_n", "cutting_force_n"):
        a, b = feats["realtime"][key], feats["refined"][key]
        assert math.isfinite(a) and abs(a - b) / b < MESH_TOL, (key, a, b)
