"""The whole eye against the half model, on the bundled scenario's insertion to 1.2 mm past the
entry point (cutting, through the puncture): an independent check of the half model's
whole-eye wrench (the session doubles its F_x, F_z, M_y and zeroes the rest, so the half
model's own output cannot show that the lateral force is small or that doubling is right)."""
from dataclasses import replace

import numpy as np
import pytest

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.fe.kernels import CK_DTCRIT
from corneal_cut_sim.scenario.insertion import insertion_start_pose
from corneal_cut_sim.scenario.session import CuttingSession

APPROACH_M, PAST_ENTRY_M, SAMPLE_S = 0.05e-3, 1.2e-3, 0.005


def _insert(half):
    """Axial force (n,) N along the insertion and wrenches (n, 6) of a straight insertion at
    the bundled 2 mm/s, sampled every 5 ms, the whole-eye values the session reports; and the
    critical step (n,) s after each pose, and the elements' own (n,) s."""
    cfg = replace(load_insertion_config(), half=half, approach_m=APPROACH_M)
    tip0, axis, rot = insertion_start_pose(cfg)
    s = CuttingSession(cfg)
    s.place_blade(tip0, rot)
    n = int(round((APPROACH_M + PAST_ENTRY_M) / cfg.velocity_m_s / SAMPLE_S))
    w, dt, dt_elem = [], [], []
    for k in range(1, n + 1):
        w.append(s.advance_to_pose(k * SAMPLE_S, tip0 + axis * cfg.velocity_m_s * k * SAMPLE_S,
                                   rot))
        dt.append(s.solver.clock[CK_DTCRIT])
        dt_elem.append(s.solver.dt_e.min())
    w = np.array(w)
    assert s.breached  # through the puncture
    return -w[:, :3] @ axis, w, np.array(dt), np.array(dt_elem)


@pytest.fixture(scope="module")
def both():
    return _insert(True), _insert(False)


def test_whole_eye_axial_force_is_twice_the_half_models(both):
    """The whole eye (1,320 elements, no symmetry plane) resists the blade as the half model
    (660, y = 0 held) doubled: within 1 % on the axial force once in contact (the cut points
    of the half model are exactly the y > 0 ones of the whole eye)."""
    (f_half, *_), (f_whole, *_) = both
    assert f_half[-1] > 0.05 and f_whole[-1] > 0.05  # well into the cut
    touching = f_half > 0.02
    ratio = f_whole[touching] / f_half[touching]
    print(f"whole / half axial force in contact: {ratio.round(4)}")
    assert np.all(np.abs(ratio - 1.0) < 0.01)


def test_whole_eye_lateral_force_is_small(both):
    """The blade on the meridian y = 0 of a mesh symmetric about y = 0, its cut points mirror
    images in pairs: the whole eye's F_y, which nothing zeroes, under 2 % of the axial force
    once in contact."""
    _, (f_whole, w_whole, *_) = both
    touching = f_whole > 0.02
    assert touching.sum() >= 5
    lateral = np.abs(w_whole[touching, 1]) / f_whole[touching]
    print(f"|F_y| / F_axial in contact: {lateral.round(4)}")
    assert np.all(lateral < 0.02)


def test_contact_step_from_the_points_in_contact(both):
    """The cut points' springs bound the stable step by the stiffness of the points in
    contact (kernels.add_embedded_contact), not of every point seeded: through the puncture
    into the plateau the run stays finite (the session raises on instability), and the contact
    springs in series with the elements cut the step by less than 20 % of the elements' own
    (the bound of every seeded point of the elements around a node gave 36 % less than the
    step before contact)."""
    for f, w, dt, dt_elem in both:
        assert np.all(np.isfinite(w)) and np.all(np.isfinite(dt))
        touching = f > 0.02
        assert touching.sum() >= 5 and not touching[0]
        ratio = dt[touching] / dt_elem[touching]
        print(f"step in contact / elements' step: min {ratio.min():.3f}")
        assert ratio.min() > 0.8
