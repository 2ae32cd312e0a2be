"""Rigid-plane penalty contact with regularised Coulomb friction (off by default)."""
import numpy as np
import pytest

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

P = 2.0e3  # Pa on the top face
SIDE = 1e-3


def _block(friction=0.0, plane_velocity=(0.0, 0.0, 0.0), hold_top_x=False):
    mesh = box_mesh(2, 2, 2, (SIDE, SIDE, SIDE))
    t = np.linspace(0.0, 2e-3, 21)
    loads = Loads(pressures=[("z1", P)], load_amplitude=(t, 0.5 - 0.5 * np.cos(np.pi * t / t[-1])),
                  planes=[((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), plane_velocity)], contact_set="z0",
                  friction=friction, friction_v_eps=1e-5,
                  # held top face (friction) or symmetry planes: no rigid-body drift
                  fixed=[("z1", "x")] if hold_top_x else [("x0", "x"), ("y0", "y")])
    model = build_model(mesh, CorneaMaterial(poisson=0.45), loads, mass_scale_factor=100.0)
    return ExplicitSolver(model, damping=3e3), mesh


def test_frictionless_contact_carries_the_load():
    s, mesh = _block()
    s.advance_to(6e-3)
    fz = s.plane_force[0, 2]
    assert abs(-fz / (P * SIDE * SIDE) - 1.0) < 0.01  # the plane carries p A
    assert abs(s.plane_force[0, 0]) < 1e-6 * abs(fz)
    bottom = mesh.node_sets["z0"]
    pen = -s.x[bottom, 2]
    assert np.all(pen > 0) and pen.max() < 0.01 * SIDE  # small penetration of the penalty


def test_friction_force_equals_mu_times_normal_when_sliding():
    mu = 0.3
    s, _ = _block(friction=mu, plane_velocity=(1e-3, 0.0, 0.0), hold_top_x=True)
    s.advance_to(6e-3)
    fx, fz = s.plane_force[0, 0], s.plane_force[0, 2]
    assert abs(abs(fx) / abs(fz) - mu) < 0.02 * mu
    assert fx < 0  # the tissue drags on the plane against its motion (+x)
    s0, _ = _block(friction=0.0, plane_velocity=(1e-3, 0.0, 0.0), hold_top_x=True)
    s0.advance_to(6e-3)
    assert abs(s0.plane_force[0, 0]) < 1e-9 * abs(s0.plane_force[0, 2])


def test_contact_inputs_checked():
    mesh = box_mesh(1, 1, 1, (SIDE,) * 3)
    with pytest.raises(FEInputError, match="friction coefficient"):
        build_model(mesh, CorneaMaterial(), Loads(friction=-0.1))
    with pytest.raises(FEInputError, match="contact_set"):
        build_model(mesh, CorneaMaterial(), Loads(planes=[((0, 0, 0), (0, 0, 1))]))
    with pytest.raises(FEInputError, match="normal must be non-zero"):
        build_model(mesh, CorneaMaterial(), Loads(planes=[((0, 0, 0), (0, 0, 0))], contact_set="z0"))
