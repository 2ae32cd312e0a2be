"""The contact runs beside the assembly, one on each of two threads (stepper.advance on models
with serial nodal passes: a job of a team, or a region of its own: test_fe_team.py): a cut
through a plate gives the same bits as the step's phases run one after another, and the
contact forces all reach f_ext."""
import math

import numpy as np
from numba import njit

from corneal_cut_sim.fe import stepper as S
from corneal_cut_sim.fe.bundles import Controls
from corneal_cut_sim.fe.global_step import global_estimate
from corneal_cut_sim.fe.kernels import CK_STEPS, CK_T, CK_DT, OK
from corneal_cut_sim.fe.team import new_team
from corneal_cut_sim.fe.viscoelastic import stiffening_bound
from test_edge_cutting import _insert_steps, _plate


@njit
def _sequential(m, d, c):
    """stepper.advance's phases one after another: assembly, contact, estimate."""
    stiffening = stiffening_bound(m.prony_g)
    team = new_team()  # jobs off: each phase on its own
    while d.clock[CK_T] < c.t_end * (1.0 - 1e-12) - 1e-15:
        dt_prev = d.clock[CK_DT]
        dt_elem, n_inv, first_inv, e_hg = S.forces(m, d, dt_prev, team)
        n_deleted = S.failure(m, d)
        t = d.clock[CK_T]
        S.keep_damage(d, c.global_every, n_deleted)
        num, den, w_ext_old = S.assemble(m, d, min(t, c.hold_time), team)
        hit, rigid, n_runs = S.contact(m, d, t)
        S.add_contact_forces(m, d, rigid, n_runs)
        lam_inc = num / den if den > 0.0 else 0.0
        lam_e = 4.0 / (dt_elem * dt_elem)
        lam_hat = global_estimate(m, d, c.global_every, lam_e, stiffening, n_deleted, lam_inc,
                                  team)
        lam_c, lam_new = S.hold_contact(d, hit, lam_e)
        dt_crit, dt = S.stable_step(d, c, dt_elem, lam_e, lam_hat, lam_c, lam_new, t)
        S.motion(m, d, c, t, dt, dt_prev, num, den, w_ext_old, e_hg, team)
    return OK


class _Sequential:
    """Runs a solver's advance_to through _sequential instead of stepper.advance."""

    def __init__(self, s):
        self.s = s

    def __call__(self, t_end):
        s = self.s
        c = Controls(s.damping, s.adaptive_dr, s.dt_max, s.dt_fixed, s.safety, float(t_end),
                     10**9, math.inf, s.global_every, True)
        assert _sequential(s.model.arrays, s.state, c) == OK


def test_contact_beside_the_assembly_gives_the_sequential_bits():
    """A blade through a plate, 0.3 mm in 5 ms samples: positions, forces and the blade's
    impulse equal bit for bit; f_contact is zero after every call (all of it reached f_ext)."""
    a, _ = _plate(2e-4)  # 1,404 nodes: serial nodal passes, the contact beside them
    b, _ = _plate(2e-4)
    b.advance_to = _Sequential(b)
    fa, fb = [], []
    for f1, f2 in zip(_insert_steps(a, 0.3e-3), _insert_steps(b, 0.3e-3)):
        fa.append(f1)
        fb.append(f2)
        assert not a.f_contact.any()
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.f_ext, b.f_ext)
    assert fa == fb
    assert a.cpt_cut.any() and max(fa) > 0.0   # the blade cut
    assert a.clock[CK_STEPS] > 16              # the estimate took power iterations
