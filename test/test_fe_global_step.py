"""Verification: the global stable-step estimate (fe.global_step) against dense eigen-solves of
M^-1 K of the assembled model, on a thin-brick plate like the corneal band's elements."""
import numpy as np
import pytest

from corneal_cut_sim.fe import kernels as K
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.global_step import MARGIN
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import structured_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

T_RAMP = 10e-3  # s: about 300 steps


def _plate(stretch=0.06):
    """6 x 6 x 2 bricks of 0.5 x 0.5 x 0.345 mm (the realtime band's), x0 held in x, z0 in z,
    x1 pulled by `stretch` of the length over T_RAMP: a stiffened, non-uniform state."""
    mesh = structured_mesh(np.linspace(0, 3e-3, 7), np.linspace(0, 3e-3, 7),
                           np.linspace(0, 0.69e-3, 3))
    loads = Loads(fixed=[("x0", "x"), ("y0", "y"), ("z0", "z")],
                  prescribed=[("x1", "x", stretch * 3e-3)],
                  bc_amplitude=(np.array([0.0, T_RAMP]), np.array([0.0, 1.0])))
    return build_model(mesh, CorneaMaterial(), loads, mass_scale_factor=1e4)


def _internal(s, x):
    """Assembled internal forces (nn, 3) N at coordinates x, the solver's state untouched."""
    m, d = s.model, s.state
    fe = np.zeros_like(d.fe)
    K.element_forces(m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len, m.rho_e,
                     m.params, m.eps_f, m.elem_blocks, False, x, np.zeros_like(x), 0.0, d.alive,
                     fe, d.frames.copy(), d.e_int.copy(), d.e_strain.copy(), d.sig_vm.copy(),
                     d.dt_e.copy(), d.dmg.copy(), d.eps0.copy())
    f = np.zeros_like(x)
    np.add.at(f, m.conn.ravel(), fe.reshape(-1, 3))
    return f


def _true_critical_step(s, k_z=None):
    """2 / sqrt(lambda_max) (s) of M^-1 (K + K_c) at the current state, K by central
    differences over the free dofs, K_c the springs k_z (nn,) N/m along z at each node (none if
    None), from a dense symmetric eigen-solve."""
    x0 = s.x.copy()
    free = np.ones(x0.size, bool)
    free[s.model.bc_dofs] = False
    free &= np.repeat(s.mass > 0, 3)
    idx = np.flatnonzero(free)
    h = 1e-10
    k = np.zeros((idx.size, idx.size))
    for j, dof in enumerate(idx):
        xp, xm = x0.copy(), x0.copy()
        xp.ravel()[dof] += h
        xm.ravel()[dof] -= h
        k[:, j] = (_internal(s, xp) - _internal(s, xm)).ravel()[idx] / (2 * h)
    k = 0.5 * (k + k.T)
    if k_z is not None:
        kc = np.zeros(x0.shape)
        kc[:, 2] = k_z
        k += np.diag(kc.ravel()[idx])
    m = np.repeat(s.mass, 3)[idx]
    lam = np.linalg.eigvalsh(k / np.sqrt(np.outer(m, m)))[-1]
    return 2.0 / np.sqrt(lam)


def _element_bound(s):
    return float(np.min(s.dt_e[s.alive.astype(bool)]))


def test_estimate_stays_below_the_true_critical_step_and_well_above_the_element_bound():
    """The plate pulled to 6 % over 10 ms, then held, with the default estimate (one power
    iteration every 16 steps), checked at 5 instants against the dense eigen-solve.

    Expected: the element bound is loose on these bricks (the assembled model's critical step
    is 1.3-1.5x it); the estimate starts at the element bound and never exceeds the true
    critical step; after the ramp (its ratio to the element bound falls by at most DECAY per
    update: about 17 updates from 1 to the 0.43 here) it sits within 1/sqrt(1 + MARGIN) x 0.98
    of the true step, i.e. above 1.3x the element bound."""
    s = ExplicitSolver(_plate(), damping=200.0)
    s.step(1)
    assert s.clock[K.CK_DTCRIT] == pytest.approx(_element_bound(s), rel=1e-12)  # cold start
    for t in (0.25, 0.5, 0.75, 1.0, 1.4):
        s.advance_to(t * T_RAMP)
        s.step(1)  # the used step belongs to the state the last step started from
        used = s.clock[K.CK_DTCRIT]
        true = _true_critical_step(s)
        bound = _element_bound(s)
        assert true > 1.25 * bound, (true, bound)
        assert used <= true * 1.001, (t, used, true)
    assert used >= true / np.sqrt(1.0 + MARGIN) * 0.98, (used, true)
    assert used > 1.3 * bound


def test_switched_off_the_step_is_the_element_bound():
    """global_every = 0: every step's critical step is the element bound (the kernel's minimum
    over the live elements), bit for bit."""
    s = ExplicitSolver(_plate(), damping=200.0, global_every=0)
    for _ in range(5):
        s.step(7)
        assert s.clock[K.CK_DTCRIT] == _element_bound(s)


def test_estimate_survives_a_deletion():
    """An element of the pulled plate is deleted (damage 1) after the ramp: its nodes lose mass.

    Expected: the step that deletes it takes the burst of power iterations seeded at its
    nodes; right after, the estimate is still at or below the true critical step of the
    model without the element, and above the element bound; the run goes on stably with finite
    energies."""
    s = ExplicitSolver(_plate(), damping=200.0)
    s.advance_to(1.2 * T_RAMP)
    e = 7  # an element of the top layer, inside the plate
    s.dmg[e] = 1.0
    s.eps0[e] = 0.0
    s.step(1)
    assert s.alive[e] == 0
    s.step(1)
    used, true = s.clock[K.CK_DTCRIT], _true_critical_step(s)
    assert used <= true * 1.001, (used, true)
    assert used > _element_bound(s)
    s.advance_to(1.5 * T_RAMP)
    assert np.isfinite(list(s.energies().values())).all()


def test_bad_global_every_is_rejected():
    with pytest.raises(FEInputError, match="global_every"):
        ExplicitSolver(_plate(), global_every=-1)
    with pytest.raises(FEInputError, match="global_every"):
        ExplicitSolver(_plate(), global_every=2.5)


def _pressed_plate(k_scale):
    """The pulled plate of _plate with a rigid wall coming down on a 1 x 1 mm patch of its top
    face (contact_set), 0.06 mm over T_RAMP after touching at 0.2 T_RAMP; contact stiffness
    k_scale times k0 = a top node's mass times the element bound's frequency^2 at rest.
    Returns (model, k N/m)."""
    mesh = structured_mesh(np.linspace(0, 3e-3, 7), np.linspace(0, 3e-3, 7),
                           np.linspace(0, 0.69e-3, 3))
    top = np.asarray(mesh.node_sets["z1"])
    xy = mesh.nodes[top, :2]
    mesh.node_sets["patch"] = top[np.all((xy >= 1e-3 - 1e-9) & (xy <= 2e-3 + 1e-9), axis=1)]
    probe = ExplicitSolver(_plate(), global_every=0)
    probe.step(1)
    k0 = probe.mass[top].max() * 4.0 / _element_bound(probe) ** 2
    v = 0.06e-3 / T_RAMP
    wall = ((0.0, 0.0, 0.69e-3 + 0.2 * T_RAMP * v), (0.0, 0.0, -1.0), (0.0, 0.0, -v))
    loads = Loads(fixed=[("x0", "x"), ("y0", "y"), ("z0", "z")],
                  prescribed=[("x1", "x", 0.06 * 3e-3)],
                  bc_amplitude=(np.array([0.0, T_RAMP]), np.array([0.0, 1.0])),
                  planes=[wall], contact_set="patch", contact_stiffness=k_scale * k0)
    return build_model(mesh, CorneaMaterial(), loads, mass_scale_factor=1e4), k_scale * k0


@pytest.mark.parametrize("k_scale", [1.0, 4.0])
def test_estimate_counts_the_contact_springs(k_scale):
    """The pulled plate with a wall pressing a patch of its top face, springs as stiff as the
    elements (k_scale 1) or stiffer (4), checked against dense eigen-solves of M^-1 (K + K_c)
    at 4 instants after first contact.

    Expected: the springs matter (at some instant the true step with them is below 0.9x the
    one without); the step used never exceeds the true one; by the end of the ramp it is above
    0.8x it (measured 0.83-0.85, where the 1.6x cap on the element bound binds)."""
    model, k = _pressed_plate(k_scale)
    s = ExplicitSolver(model, damping=200.0)
    ratios = []
    for t in (0.4, 0.7, 1.0, 1.4):
        s.advance_to(t * T_RAMP)
        s.step(1)
        assert s.node_k_contact.max() == pytest.approx(k, rel=1e-12)  # one spring a node
        used = s.clock[K.CK_DTCRIT]
        true = _true_critical_step(s, np.where(s.node_k_contact > 0, k, 0.0))  # wall springs
        ratios.append(true / _true_critical_step(s))
        assert used <= true * 1.001, (t, used, true)
    assert min(ratios) < 0.9, ratios
    assert used >= 0.8 * true, (used, true)
