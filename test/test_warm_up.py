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


def test_a_hand_s_jitter_does_not_seed_the_cut_again():
    """The blade's rotation wobbling within the reseed angle (a hand's or an encoder's noise)
    keeps the cut points seeded once; a turn beyond it before the edges engage seeds them
    again, in the turned blade's plane."""
    from scipy.spatial.transform import Rotation
    from corneal_cut_sim.scenario.insertion import straight_poses
    from corneal_cut_sim.scenario.session import turned_less
    cfg = load_insertion_config()
    s = CuttingSession(cfg)
    assert 1e-4 < s._reseed_angle < 1e-2
    seeds = []
    seed = s.solver.seed_cut_plane
    s.solver.seed_cut_plane = lambda *a: seeds.append(a) or seed(*a)
    rate = cfg.sample_rate_hz
    tips, rot = straight_poses(cfg, cfg.approach_m / cfg.velocity_m_s + 0.02, rate)
    rng = np.random.default_rng(3)
    wobble = 0.45 * s._reseed_angle   # two such poses differ by less than the reseed angle

    def jittered():
        axis = rng.normal(size=3)
        return rot @ Rotation.from_rotvec(wobble * axis / np.linalg.norm(axis)).as_matrix()
    s.place_blade(tips[0], rot)
    k = 1
    while not seeds:
        s.advance_to_pose(k / rate, tips[k], jittered())
        k += 1
    first = s.solver.cpt_elem.copy()
    turned = s._seeded_rotation @ Rotation.from_rotvec([0.0, 0.0, 3 * s._reseed_angle]).as_matrix()
    assert not turned_less(s._seeded_rotation, turned, s._reseed_trace)
    for _ in range(3):
        s.advance_to_pose(k / rate, tips[k], jittered())
        k += 1
    assert len(seeds) == 1 and not s.solver.cpt_gmax.any()   # not engaged yet: it could reseed
    s.advance_to_pose(k / rate, tips[k], turned)
    assert len(seeds) == 2 and s.solver.cpt_elem.size > 0
    np.testing.assert_allclose(seeds[-1][1], turned[:, 0])
    assert first.size > 0
