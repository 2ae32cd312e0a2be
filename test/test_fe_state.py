"""The solver's state bundle: snapshot and restore cover all of it, it is updated in place
only, and a mesh's element sets feed the embedded contact points."""
import numba
import numpy as np
import pytest

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, RigidBody, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from fe_helpers import ramp


def _cutting_block(elem_set="band"):
    """A block under side pressure, indented by a descending plate whose face cuts the points
    of a vertical cut plane (seeded after the first steps, as a session does when the blade
    arrives): every phase of the step (pressure, contact, breach, cutting, damping) is
    active."""
    mesh = box_mesh(4, 2, 2, (2e-3, 1e-3, 1e-3))
    mesh.elem_sets["band"] = np.arange(mesh.n_elems)
    top = RigidBody([((0.0, 0.0, 1.02e-3), (0.0, 0.0, -1.0))], (0.0, 0.0, -0.5),
                    (0.0, 0.0, 1.02e-3), cutting_planes=(0,))
    loads = Loads(pressures=[("x1", 50.0)], load_amplitude=ramp(2e-4), fixed=[("z0", "xyz")],
                  contact_set="z1", cut_elem_set=elem_set, cut_layer_set="z0",
                  bodies=[top], friction=0.2)
    material = CorneaMaterial(failure_stress_pa=2e4, cutting_toughness_j_m2=5.0,
                              cut_spacing_m=0.1e-3, cut_release_m=0.05e-3,
                              puncture_layer_m=0.3e-3)
    model = build_model(mesh, material, loads, mass_scale_factor=100.0)
    return ExplicitSolver(model, damping=500.0)


def test_restore_reproduces_the_run_bit_for_bit():
    """A run continued from a restored snapshot is the same, bit for bit, as the first
    continuation: every array the stepper updates is in the state."""
    s = _cutting_block()
    s.advance_to(1e-4)
    before = s.snapshot()  # no points yet
    assert s.seed_cut_plane((0.75e-3, 0.0, 1.02e-3), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)) > 0
    s.advance_to(2e-4)
    snap = s.snapshot()
    s.advance_to(6e-4)
    first = s.snapshot()
    assert s.body_wrench[0, 2] > 0.0 and s.cpt_cut.any() and s.dmg.max() > 0.0  # it cut
    s.restore(snap)
    s.advance_to(6e-4)
    again = s.snapshot()
    assert first.keys() == again.keys()
    for k in first:
        np.testing.assert_array_equal(first[k], again[k], err_msg=k)
    assert s.cpt_gated.any() and not s.cpt_cut[s.cpt_gated == 1].any()  # the layer holds
    # back to before the seeding: the points go, the state is the earlier one
    s.restore(before)
    assert s.cpt_elem.size == 0 and s.cpt_cut.size == 0 and s.time == pytest.approx(1e-4)


def test_state_arrays_are_updated_in_place_only():
    s = _cutting_block()
    x = s.x
    with pytest.raises(AttributeError, match="in place"):
        s.x = x + 1.0
    assert s.x is x
    s.v[:, 0] = 1e-3  # an in-place change reaches the stepper
    s.step(1)
    fixed = np.zeros(s.model.mesh.n_nodes, bool)
    fixed[s.model.mesh.node_sets["z0"]] = True
    dx = s.displacement[:, 0]
    assert np.all(dx[~fixed] > 0.5e-3 * s.dt) and np.all(dx[fixed] == 0.0)


def test_unknown_element_set_is_named():
    with pytest.raises(FEInputError, match="unknown element set 'cut'.*'band'"):
        _cutting_block(elem_set="cut")


def _run_to(s, t_end):
    """The same advance as s.advance_to(t_end, land=False), through numba's dispatcher."""
    from corneal_cut_sim.fe.bundles import Controls
    from corneal_cut_sim.fe.stepper import advance
    c = Controls(s.damping, s.adaptive_dr, s.dt_max, s.dt_fixed, s.safety, t_end, 10**9,
                 np.inf, s.global_every, False)
    advance(s.model.arrays, s.state, c, numba.get_num_threads())


def test_the_compiled_entry_point_steps_as_the_dispatcher_does():
    """advance_to calls the compiled advance's entry point, found once per state bundle (the
    new bundle after the seeding included); the run is the dispatcher's, bit for bit."""
    fast, ref = _cutting_block(), _cutting_block()
    for s in (fast, ref):
        s.advance_to(1e-4)
        s.seed_cut_plane((0.75e-3, 0.0, 1.02e-3), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    t = 1e-4
    for _ in range(40):
        t += 1.3e-5
        fast.advance_to(t, land=False)
        _run_to(ref, t)
    assert fast._entry[0] is fast.state and fast._entry[1] is not None
    assert fast.cpt_cut.any()
    a, b = fast.snapshot(), ref.snapshot()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_advance_on_segment_is_the_placement_then_the_steps():
    """One compiled placement on the segment, then full steps: the same bits as placing the
    planes by set_body_motion at the segment's point now, then advance_to(land=False); the
    mean wrench is the impulse over the steps taken, divided by their length."""
    seg, ref = _cutting_block(), _cutting_block()
    lo, hi = seg.model.body_ptr[0], seg.model.body_ptr[1]
    local_p = seg.plane_p[lo:hi] - seg.body_ref[0]          # the plate's planes about its
    local_n = seg.plane_n[lo:hi].copy()                     # reference point, unturned
    rot = np.eye(3)
    tip0, t0 = seg.body_ref[0].copy(), 0.0
    for k in range(1, 30):
        t1 = k * 2e-5
        tip1 = np.array([0.0, 0.0, 1.02e-3 - 0.5 * t1])
        w = seg.advance_on_segment(0, local_p, local_n, rot, tip0, t0, tip1, t1)
        v = (tip1 - tip0) / (t1 - t0)
        now = tip0 + v * ((ref.time - 0.0) - t0)
        imp0, t_start = ref.body_impulse[0].copy(), ref.time
        ref.set_body_motion(0, now + local_p, local_n, now, v)
        ref.advance_to(t1, land=False)
        expect = ((ref.body_impulse[0] - imp0) / (ref.time - t_start)
                  if ref.time > t_start else ref.body_wrench[0])
        np.testing.assert_array_equal(w, expect)
        assert seg.time <= t1 and seg.time > t1 - seg.dt * (1 + 1e-9)
        tip0, t0 = tip1, t1
    assert np.abs(w[2]) > 0.0
    a, b = seg.snapshot(), ref.snapshot()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_advance_on_segment_refuses_a_bad_segment_untouched():
    s = _cutting_block()
    lo, hi = s.model.body_ptr[0], s.model.body_ptr[1]
    local_p, local_n = s.plane_p[lo:hi] - s.body_ref[0], s.plane_n[lo:hi].copy()
    tip = s.body_ref[0].copy()
    before = s.snapshot()
    bad = tip.copy()
    bad[1] = np.nan
    with pytest.raises(FEInputError, match="NaN or Inf"):
        s.advance_on_segment(0, local_p, local_n, np.eye(3), tip, 0.0, bad, 1e-4)
    with pytest.raises(FEInputError, match="not after"):
        s.advance_on_segment(0, local_p, local_n, np.eye(3), tip, 1e-4, tip, 1e-4)
    with pytest.raises(FEInputError, match="1 planes"):
        s.advance_on_segment(0, local_p[:0], local_n[:0], np.eye(3), tip, 0.0, tip, 1e-4)
    after = s.snapshot()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k], err_msg=k)
