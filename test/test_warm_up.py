"""The warm-up of a session (scenario.insertion.warm_up): through the first cut of the default
insertion, then back to the pressurised state."""
import numpy as np

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.scenario.insertion import warm_up
from corneal_cut_sim.scenario.session import CuttingSession


def test_warm_up_cuts_then_leaves_the_pressurised_state():
    """Expected: on the way the cut points are seeded and the blade loads the tissue; after it
    the state is the pressurised one, array for array, bit for bit (no cut points, time 0)."""
    cfg = load_insertion_config()
    s = CuttingSession(cfg)
    before = s.solver.snapshot()
    seen = []
    step = s.advance_to_pose

    def spy(t, tip, rotation):
        w = step(t, tip, rotation)
        seen.append((s.solver.cpt_elem.size, float(np.linalg.norm(w[:3]))))
        return w

    s.advance_to_pose = spy
    assert warm_up(s, cfg) > 0.0
    points, force = np.array(seen).T
    assert points.max() > 0 and force.max() > 1e-3  # seeded, and cutting
    after = s.solver.snapshot()
    assert after.keys() == before.keys()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    assert s.solver.cpt_elem.size == 0
