"""Verification: thick-walled cylinder under internal pressure against the plane-strain Lame solution."""
import numpy as np
import pytest

from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import cylinder_sector_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

R_IN, R_OUT, HEIGHT = 5e-3, 10e-3, 1e-3  # m
PRESSURE = 200.0  # Pa: hoop strain at r_in ~ 6e-5, so b*eps_eq ~ 3e-3 (material linear to ~0.2 %)
T_LOAD = 1e-4  # s, pressure ramp before the dynamic-relaxation solve


def lame_radial_displacement(r, p, a, b, E, nu):
    """Plane-strain Lame: u(r) = (1+nu)/E * p a^2/(b^2-a^2) * ((1-2 nu) r + b^2/r)."""
    return (1.0 + nu) / E * p * a**2 / (b**2 - a**2) * ((1.0 - 2.0 * nu) * r + b**2 / r)


def _solve_sector(rule, n_r=8, n_theta=12):
    mat = CorneaMaterial(equivalent_strain="von_mises", poisson=0.45)
    mesh = cylinder_sector_mesh(R_IN, R_OUT, n_r, n_theta, 1, HEIGHT)
    loads = Loads(pressures=[("inner", PRESSURE)],
                  # plane strain (z fixed on both faces) and the two symmetry planes of the quarter
                  fixed=[("z0", "z"), ("z1", "z"), ("theta0", "y"), ("theta1", "x")],
                  load_amplitude=(np.array([0.0, T_LOAD]), np.array([0.0, 1.0])))
    model = build_model(mesh, mat, loads, rule=rule)
    s = ExplicitSolver(model)
    s.solve_static(T_LOAD, tol=1e-6)
    out = {}
    for name in ("inner", "outer"):
        ids = mesh.node_sets[name]
        X = mesh.nodes[ids]
        r = np.hypot(X[:, 0], X[:, 1])
        u_r = (s.displacement[ids, 0] * X[:, 0] + s.displacement[ids, 1] * X[:, 1]) / r
        out[name] = (r.mean(), u_r)
    return mat, s, out


@pytest.mark.parametrize("rule, tol", [("reduced", 0.02), ("full", 0.02)])
def test_lame_thick_cylinder_internal_pressure(rule, tol):
    """Quarter sector r = 5..10 mm, 8 x 12 x 1 hex8, plane strain, p = 200 Pa on the inner face.

    Analytic (plane-strain Lame, E = E0, nu = 0.45 of the small-strain material):
    u(r) = (1+nu)/E p a^2/(b^2-a^2) ((1-2nu) r + b^2/r), a = 5 mm, b = 10 mm.
    Asserted: the mean radial displacement of the inner and outer nodes within 2 % of u(a), u(b)
    (measured: reduced -0.06 %, full -1.0 % -- mild volumetric locking at nu = 0.45, which falls
    to -0.3 % on 16 x 24), axisymmetry (spread of u_r along theta < 1e-4 relative), no motion out
    of the plane, and a static state (kinetic energy negligible).
    """
    mat, s, out = _solve_sector(rule)
    E, nu = mat.youngs_modulus0, mat.poisson
    for name in ("inner", "outer"):
        r, u_r = out[name]
        exact = lame_radial_displacement(r, PRESSURE, R_IN, R_OUT, E, nu)
        err = u_r.mean() / exact - 1.0
        assert abs(err) < tol, f"{rule}: u_r({name}) = {u_r.mean():.6e} vs Lame {exact:.6e} ({err:+.3%})"
        assert np.ptp(u_r) < 1e-4 * exact, f"{rule}: u_r on {name} not axisymmetric"
    # small strain indeed (so that the exponential law is linear)
    assert out["inner"][1].max() / R_IN < 1e-3
    assert np.abs(s.displacement[:, 2]).max() == 0.0
    e = s.energies()
    assert np.isfinite(list(e.values())).all()
    assert e["kinetic"] < 1e-6 * e["strain"]
