"""The mesh check: the `realtime` and `refined` presets agree within 5 % on the peak P, the
plateau (Q..R) and the cutting force (Q..full width), at 2 mm/s and 15 mmHg with the bundled
calibration, through the puncture of the posterior layer. The runs stop at 2.7 mm, past T
(the force is back to zero by 2.5 mm); the refined run takes about 10 s on a 2-core machine.
`corneal-cut-sim validate --checks` reports the same comparison on whole runs.
"""
import math
from dataclasses import replace

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.scenario.insertion import Insertion
from corneal_cut_sim.validation import MESH_TOL, features_of


def test_realtime_within_5_percent_of_refined():
    base = replace(load_insertion_config(), travel_m=2.7e-3, hold_s=0.0)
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
