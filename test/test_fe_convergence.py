"""Verification: mesh convergence of a bending problem (cantilever with prescribed tip deflection)."""
import math

import numpy as np

from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

L, H = 10e-3, 1e-3  # beam length and square section side (m)
TIP = 1e-5  # prescribed tip deflection (m): bending strain 3 H TIP / (2 L^2) = 1.5e-4
T_LOAD = 2e-4  # s, ramp of the prescribed deflection before the dynamic-relaxation solve


def tip_force(n, rule="reduced"):
    """Tip reaction (N) of a 5n x n x n mesh: x0 clamped, tip face x1 given w = TIP in z only.

    The tip nodes are free in x and y, so the tip face can rotate: a cantilever, not a
    clamped-guided beam. Returns (force, solver).
    """
    mat = CorneaMaterial(equivalent_strain="von_mises", poisson=0.45)
    mesh = box_mesh(5 * n, n, n, (L, H, H))
    loads = Loads(fixed=[("x0", "xyz")], prescribed=[("x1", "z", TIP)],
                  bc_amplitude=(np.array([0.0, T_LOAD]), np.array([0.0, 1.0])))
    s = ExplicitSolver(build_model(mesh, mat, loads, rule=rule))
    s.solve_static(T_LOAD, tol=1e-6)
    return s.reaction(3 * mesh.node_sets["x1"] + 2), s


def timoshenko_cantilever_force(mat):
    """F = w / (L^3 / (3 E I) + L / (k G A)), k = 5/6 (Euler-Bernoulli: F = 3 E I w / L^3)."""
    E, G = mat.youngs_modulus0, mat.shear_modulus0
    inertia, area = H**4 / 12.0, H * H
    return TIP / (L**3 / (3.0 * E * inertia) + L / (5.0 / 6.0 * G * area))


def test_cantilever_tip_force_converges_at_second_order():
    """Cantilever 10 x 1 x 1 mm, meshes 10x2x2, 20x4x4, 40x8x8 (refinement ratio 2), default
    reduced rule (one point + hourglass control).

    Observed order p = log2(|F1 - F2| / |F2 - F3|); expected 2 (energy-like quantity of
    trilinear elements, error O(h^2)). Measured F = 1.352e-5, 1.662e-5, 1.739e-5 N, p = 2.01,
    converging from below (under-integrated, soft). Asserted 1.5 < p < 2.5 and monotone approach.
    Analytic: Timoshenko cantilever F = w / (L^3/(3EI) + L/(kGA)) = 1.733e-5 N
    (Euler-Bernoulli 3EIw/L^3 = 1.748e-5 N); the finest mesh (measured +0.3 %) and the
    Richardson extrapolate (measured +1.8 %: the clamped root also blocks the Poisson
    contraction, stiffening a beam of L/H = 10 by O(1 %)) must both lie within 3 %.
    Cross-check: the fully integrated element (shear locking, too stiff) on 10x2x2 and 20x4x4
    must decrease monotonically towards the same limit from above.
    """
    mat = CorneaMaterial(equivalent_strain="von_mises", poisson=0.45)
    forces, solvers = zip(*(tip_force(n) for n in (2, 4, 8)))
    f1, f2, f3 = forces
    assert 0.0 < f1 < f2 < f3, forces
    p = math.log2(abs(f1 - f2) / abs(f2 - f3))
    assert 1.5 < p < 2.5, f"observed order p = {p:.3f}, forces {forces}"
    f_rich = f3 + (f3 - f2) / (2.0**p - 1.0)
    f_timo = timoshenko_cantilever_force(mat)
    assert abs(f3 / f_timo - 1.0) < 0.03, f"finest {f3:.5e} vs Timoshenko {f_timo:.5e}"
    assert abs(f_rich / f_timo - 1.0) < 0.03, f"Richardson {f_rich:.5e} vs Timoshenko {f_timo:.5e}"
    # linear and static: work of the tip force = strain energy, no kinetic energy left
    for f, s in zip(forces, solvers):
        e = s.energies()
        assert abs(0.5 * f * TIP / e["strain"] - 1.0) < 5e-3
        assert e["kinetic"] < 1e-6 * e["strain"]
    # full integration converges from above to the same limit
    g1, g2 = tip_force(2, "full")[0], tip_force(4, "full")[0]
    assert g1 > g2 > f_rich, (g1, g2, f_rich)
