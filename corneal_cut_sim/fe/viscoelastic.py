"""Viscoelastic overstress of the tissue: a Prony series (generalised Maxwell branches) on top
of the hyperelastic equilibrium response, in the reference configuration (objective).

Per element e and term i, a second Piola-Kirchhoff internal variable h_i (6,) Pa obeys

    dh_i/dt + h_i / tau_i = 2 g_i G0 dE/dt,

E the Green-Lagrange strain at the element's centre (its one-point / mean-gradient F; the
main kernel's one-point stress point), G0 the small-strain shear modulus, g_i (-) the term's
fraction of it, tau_i (s) its relaxation time. Over a step dt with E linear in time the exact
update is h_i <- a h_i + 2 g_i G0 phi dE, a = exp(-dt / tau_i), phi = (1 - a) tau_i / dt. The
overstress S_v = sum_i h_i gives f_a += (1 - D) V F S_v dN_a/dX (V the element's volume, D its
damage, dN_a/dX its mean gradient). At small strain the shear relaxation modulus is
G0 (1 + sum_i g_i exp(-t / tau_i)): the hyperelastic law is the relaxed (long-term) response.

Energy: branch i stores h_i : h_i / (4 g_i G0) per unit reference volume and dissipates
h_i : h_i / (2 g_i G0 tau_i) >= 0 per unit time (trapezoidal over the step); both are exact
for this law at any strain, and the work of the overstress is their sum. The stored part is
added to e_strain, the dissipation accumulates in visc_diss, the work in e_int (with the main
kernel's trapezoidal rule: its old-force term already holds the overstress of the step before).

Left as they are: the hourglass control (elastic, on the displacement) and the failure
criterion (Eq. 4 on the equilibrium von Mises stress; the puncture of the posterior layer
acts on the blade's load, which carries the overstress). Stable step: the branches stiffen
the instantaneous tangent by at most (1 + sum_i g_i), so every element's critical step is
scaled by :func:`stable_step_factor`.

Shapes: ne elements, nq quadrature points, nt terms; visc_h (ne, nt, 6), visc_e (ne, 6) the
centre's E at the last evaluation, visc_diss (ne,) J; the six components are ordered
00, 11, 22, 01, 02, 12 (tensor components).
"""
import math

import numpy as np
from numba import carray, njit, prange

from corneal_cut_sim.fe.hex8 import deformation_gradient
from corneal_cut_sim.fe.lanes import stack_f64

#: most Prony terms a material may have (the per-step coefficients live on the stack)
MAX_TERMS = 8
_NCOEF = 4  # per term: decay a, increment gain 2 g G0 phi, 1 / (2 k), dt / (2 k tau)
_NSCRATCH = MAX_TERMS * _NCOEF


@njit(cache=True)
def stiffening_bound(g):
    """1 + sum g (-): the most the Prony fractions g (nt,) stiffen the instantaneous tangent."""
    s = 0.0
    for i in range(g.shape[0]):
        s += g[i]
    return 1.0 + s


@njit(cache=True)
def stable_step_factor(g):
    """1 / sqrt(1 + sum g) (-): the critical step's factor for the Prony fractions g (nt,)."""
    return 1.0 / math.sqrt(stiffening_bound(g))


@njit(cache=True, inline="always")
def _green(f00, f01, f02, f10, f11, f12, f20, f21, f22):
    """Green-Lagrange strain (E00, E11, E22, E01, E02, E12) of F."""
    return (0.5 * (f00 * f00 + f10 * f10 + f20 * f20 - 1.0),
            0.5 * (f01 * f01 + f11 * f11 + f21 * f21 - 1.0),
            0.5 * (f02 * f02 + f12 * f12 + f22 * f22 - 1.0),
            0.5 * (f00 * f01 + f10 * f11 + f20 * f21),
            0.5 * (f00 * f02 + f10 * f12 + f20 * f22),
            0.5 * (f01 * f02 + f11 * f12 + f21 * f22))


@njit(cache=True, inline="always")
def _norm2(h, e, i):
    """h : h of the symmetric tensor h[e, i] (6,) (Pa^2)."""
    return (h[e, i, 0] ** 2 + h[e, i, 1] ** 2 + h[e, i, 2] ** 2
            + 2.0 * (h[e, i, 3] ** 2 + h[e, i, 4] ** 2 + h[e, i, 5] ** 2))


@njit(cache=True, parallel=True)
def viscoelastic_forces(nr, conn, g_mean, volume, prony_g, prony_tau, g0_pa,
                        x, v, dt_prev, alive, dmg,
                        fe, e_int, e_strain, dt_e, visc_h, visc_e, visc_diss):
    """Add the Prony overstress of every live element to fe (ne, 8, 3) N at the current x, in
    nr runs of the elements in parallel (viscoelastic_run; any nr gives the same bits).

    g_mean (ne, 1, 8, 3) 1/m the elements' volume-averaged gradients and volume (ne,) m^3 (the
    model's); prony_g (nt,) fractions of g0_pa (the small-strain shear modulus, Pa), prony_tau (nt,) s,
    nt <= MAX_TERMS; dt_prev (s) the step that led to x; v (nn, 3) m/s the velocity over it;
    dmg (ne,) damage. Updates visc_h, visc_e (see the module), e_int (ne,) by the overstress's
    share of the trapezoidal work, e_strain (ne,) by the branches' stored energy, visc_diss
    (ne,) by their dissipation over the step (J), and scales dt_e (ne,) s by
    :func:`stable_step_factor`. Deleted elements keep their state. Returns that factor (-).
    """
    for r in prange(nr):
        viscoelastic_run(r, nr, conn, g_mean, volume, prony_g, prony_tau, g0_pa, x, v, dt_prev,
                         alive, dmg, fe, e_int, e_strain, dt_e, visc_h, visc_e, visc_diss)
    return stable_step_factor(prony_g)


@njit(cache=True)
def viscoelastic_run(r, nr, conn, g_mean, volume, prony_g, prony_tau, g0_pa,
                     x, v, dt_prev, alive, dmg,
                     fe, e_int, e_strain, dt_e, visc_h, visc_e, visc_diss):
    """Run r of nr of :func:`viscoelastic_forces` (a team's item, or an iteration of its
    parallel loop): elements r ne // nr .. (r + 1) ne // nr - 1. Returns the step's factor
    (-)."""
    coef = carray(stack_f64(_NSCRATCH), (MAX_TERMS, _NCOEF))
    _coefficients(prony_g, prony_tau, g0_pa, dt_prev, coef)
    factor = stable_step_factor(prony_g)
    ne = conn.shape[0]
    for e in range(r * ne // nr, (r + 1) * ne // nr):
        _branch(e, conn, g_mean, volume, prony_g.shape[0], coef, factor, x, v, dt_prev, alive,
                dmg, fe, e_int, e_strain, dt_e, visc_h, visc_e, visc_diss)
    return factor


@njit(cache=True, inline="always")
def _coefficients(prony_g, prony_tau, g0_pa, dt_prev, coef):
    """The terms' per-step coefficients into coef (MAX_TERMS, 4): decay a, increment gain
    2 g G0 phi, 1 / (2 k), dt / (2 k tau) (k = 2 g G0), the same for every element."""
    for i in range(prony_g.shape[0]):
        k = 2.0 * prony_g[i] * g0_pa
        r = dt_prev / prony_tau[i]
        coef[i, 0] = math.exp(-r)
        coef[i, 1] = k * (-math.expm1(-r) / r if r > 0.0 else 1.0)
        coef[i, 2] = 0.5 / k
        coef[i, 3] = 0.5 * dt_prev / (k * prony_tau[i])


@njit(cache=True, inline="always")
def _branch(e, conn, g_mean, volume, nt, coef, factor, x, v, dt_prev, alive, dmg, fe, e_int,
            e_strain, dt_e, visc_h, visc_e, visc_diss):
    """Element e of :func:`viscoelastic_forces` (nothing if it is deleted)."""
    if alive[e] != 0:
        f00, f01, f02, f10, f11, f12, f20, f21, f22 = deformation_gradient(x, conn, g_mean, e, 0)
        E = _green(f00, f01, f02, f10, f11, f12, f20, f21, f22)
        s0 = s1 = s2 = s3 = s4 = s5 = 0.0
        stored = 0.0
        diss = 0.0
        for i in range(nt):
            a, gain = coef[i, 0], coef[i, 1]
            old = _norm2(visc_h, e, i)
            for c in range(6):
                visc_h[e, i, c] = a * visc_h[e, i, c] + gain * (E[c] - visc_e[e, c])
            new = _norm2(visc_h, e, i)
            stored += new * coef[i, 2]
            diss += (old + new) * coef[i, 3]
            s0 += visc_h[e, i, 0]
            s1 += visc_h[e, i, 1]
            s2 += visc_h[e, i, 2]
            s3 += visc_h[e, i, 3]
            s4 += visc_h[e, i, 4]
            s5 += visc_h[e, i, 5]
        for c in range(6):
            visc_e[e, c] = E[c]
        keep = 1.0 - dmg[e]
        w = volume[e] * keep
        # P = F S_v times the volume and 1 - damage
        p00 = (f00 * s0 + f01 * s3 + f02 * s4) * w
        p01 = (f00 * s3 + f01 * s1 + f02 * s5) * w
        p02 = (f00 * s4 + f01 * s5 + f02 * s2) * w
        p10 = (f10 * s0 + f11 * s3 + f12 * s4) * w
        p11 = (f10 * s3 + f11 * s1 + f12 * s5) * w
        p12 = (f10 * s4 + f11 * s5 + f12 * s2) * w
        p20 = (f20 * s0 + f21 * s3 + f22 * s4) * w
        p21 = (f20 * s3 + f21 * s1 + f22 * s5) * w
        p22 = (f20 * s4 + f21 * s5 + f22 * s2) * w
        work_new = 0.0
        for a in range(8):
            n = conn[e, a]
            g0, g1, g2 = g_mean[e, 0, a, 0], g_mean[e, 0, a, 1], g_mean[e, 0, a, 2]
            q0 = p00 * g0 + p01 * g1 + p02 * g2
            q1 = p10 * g0 + p11 * g1 + p12 * g2
            q2 = p20 * g0 + p21 * g1 + p22 * g2
            fe[e, a, 0] += q0
            fe[e, a, 1] += q1
            fe[e, a, 2] += q2
            work_new += q0 * v[n, 0] + q1 * v[n, 1] + q2 * v[n, 2]
        e_int[e] += 0.5 * dt_prev * work_new
        e_strain[e] += stored * w
        visc_diss[e] += diss * w
        dt_e[e] *= factor


@njit(parallel=True, cache=True)
def relax(conn, g_mean, x, visc_h, visc_e):
    """The branches at rest in the current configuration: h = 0 and visc_e = E(x), the
    long-term equilibrium (a quasi-static solve's state, the pressurised eye before a cut);
    g_mean (ne, 1, 8, 3) the volume-averaged gradients."""
    for e in prange(conn.shape[0]):
        f00, f01, f02, f10, f11, f12, f20, f21, f22 = deformation_gradient(x, conn, g_mean, e, 0)
        E = _green(f00, f01, f02, f10, f11, f12, f20, f21, f22)
        for c in range(6):
            visc_e[e, c] = E[c]
        for i in range(visc_h.shape[1]):
            for c in range(6):
                visc_h[e, i, c] = 0.0


def state_arrays(prony_g, ne):
    """The State's viscoelastic arrays at rest in the reference configuration, for nt =
    len(prony_g) terms: {'visc_h': (ne, nt, 6), 'visc_e': (ne, 6), 'visc_diss': (ne,)}; empty
    (0 rows) without a Prony series, which then costs nothing."""
    n = ne if len(prony_g) else 0
    return {"visc_h": np.zeros((n, len(prony_g), 6)), "visc_e": np.zeros((n, 6)),
            "visc_diss": np.zeros(n)}
