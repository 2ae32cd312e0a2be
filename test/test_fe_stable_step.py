"""Verification: the adaptive stable step follows the exponential stiffening of the material.

These check the element bound itself (global_every = 0); test_fe_global_step checks the
global estimate built on it."""
import math

import numpy as np
import pytest

from corneal_cut_sim.fe import kernels as K
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

SIDE = 1e-3  # m, 3 x 3 x 3 elements
STRETCH = 1.17  # final axial stretch: Hencky 0.157, tangent a b exp(b eps) ~ 160 x initial
T_RAMP = 2e-3  # s, ~40 periods of the bar's first mode at the initial stiffness


def _model():
    mat = CorneaMaterial(equivalent_strain="von_mises", poisson=0.45)
    mesh = box_mesh(3, 3, 3, (SIDE, SIDE, SIDE))
    # uniaxial tension: symmetry planes x0, y0, z0; x1 pulled; y1, z1 free (homogeneous state)
    loads = Loads(fixed=[("x0", "x"), ("y0", "y"), ("z0", "z")],
                  prescribed=[("x1", "x", (STRETCH - 1.0) * SIDE)],
                  bc_amplitude=(np.array([0.0, T_RAMP]), np.array([0.0, 1.0])))
    return mat, mesh, build_model(mesh, mat, loads)


def _stretches(mesh, s):
    u = s.displacement
    return tuple(1.0 + u[mesh.node_sets[f"{c}1"], i].mean() / SIDE for i, c in enumerate("xyz"))


def test_adaptive_step_keeps_undamped_stiffening_run_bounded():
    """Undamped uniaxial tension of a 1 mm cube to stretch 1.17 in 2 ms (von Mises form, r = 1).

    Expected: the von Mises Hencky strain reaches ~0.155, so the tangent modulus
    a b r exp(b r eps) is >= 100 x its initial value, and the stable step
    dt ~ L lambda_min / sqrt(M / rho), M = K0 cosh(b r eps) + 4/3 G_t the current P-wave
    modulus, shrinks by ~ 1/sqrt(stiffening). Asserted: the run completes; energies and s.x
    finite; final dt < 0.2 x initial dt; dt ratio within 5 % of the ratio predicted from the
    material's wave modulus at the final stretches (homogeneous state) and within a factor 2 of
    1/sqrt(tangent stiffening); kinetic energy < 5 % of strain energy over the whole second half
    of the ramp; energy balance error < 1 % of the external work.
    """
    mat, mesh, model = _model()
    s = ExplicitSolver(model, damping=0.0, global_every=0)
    crit0 = s.critical_dt()
    s.step(1)
    dt0 = s.dt  # first step (no target time to balance the steps over)
    assert dt0 == pytest.approx(s.safety * crit0, rel=1e-6)
    worst_ke = 0.0
    for k in range(1, 21):
        s.advance_to(T_RAMP * k / 20)
        e = s.energies()
        assert np.isfinite(list(e.values())).all(), e
        if k > 10:
            worst_ke = max(worst_ke, e["kinetic"] / e["strain"])
    s.step(1)  # one step with no target time, prescribed values held
    dt_end = s.dt
    assert np.isfinite(s.x).all()
    e = s.energies()
    assert np.isfinite(list(e.values())).all(), e
    assert worst_ke < 0.05, f"kinetic / strain energy reached {worst_ke:.2e} in the second half"
    assert abs(e["balance_error"]) < 0.01 * e["external_work"], e

    l1, l2, l3 = _stretches(mesh, s)
    assert l1 == pytest.approx(STRETCH, rel=1e-9)
    h = np.log([l1, l2, l3])
    evm = math.sqrt(2.0 / 3.0 * np.sum((h - h.mean()) ** 2))
    stiffening = math.exp(mat.b * mat.r * evm)  # tangent a b r exp(b r eps) / a b r
    assert stiffening >= 100.0, f"eps_vm = {evm:.4f}: tangent only {stiffening:.1f} x initial"
    ratio = dt_end / dt0
    assert ratio < 0.2, f"dt shrank only to {ratio:.3f} of the initial step"
    assert 0.5 < ratio * math.sqrt(stiffening) < 2.0, (ratio, stiffening)
    # P-wave modulus of the law: M = K0 cosh(b r eps_vm) + 4/3 G0 exp(b r eps_vm)
    x = mat.b * mat.r * evm
    m0 = mat.bulk_modulus + 4.0 / 3.0 * mat.shear_modulus0
    m1 = mat.bulk_modulus * math.cosh(x) + 4.0 / 3.0 * mat.shear_modulus0 * math.exp(x)
    predicted = min(l1, l2, l3) * math.sqrt(m0 / m1)
    assert ratio == pytest.approx(predicted, rel=0.05), (ratio, predicted)


def test_fixed_step_at_initial_stable_step_is_rejected_as_material_stiffens():
    """Same run with dt_fixed = the initial adaptive step (0.9 x initial critical step).

    Expected: accepted at t = 0 (below the limit), then FEInputError ('above the stable limit')
    once the stiffening pushes the critical step below dt_fixed, partway through the ramp; the
    state at the failure has a critical step below dt_fixed.
    """
    _, _, model = _model()
    probe = ExplicitSolver(model)
    dt_fixed = probe.safety * probe.critical_dt()
    s = ExplicitSolver(model, dt_fixed=dt_fixed, global_every=0)
    with pytest.raises(FEInputError, match="above the stable limit"):
        s.advance_to(T_RAMP)
    assert 0.02 * T_RAMP < s.time < T_RAMP, s.time
    assert s.clock[K.CK_DTCRIT] < dt_fixed
    assert np.isfinite(s.x).all()
