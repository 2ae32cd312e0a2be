"""The solver's state bundle: snapshot and restore cover all of it, it is updated in place
only, and a mesh's element sets feed the embedded contact points."""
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
