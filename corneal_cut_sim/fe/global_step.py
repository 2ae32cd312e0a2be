"""Global stable-step estimate of the assembled model: a power iteration on M^-1 K.

The element bound (Flanagan-Belytschko, :func:`model.characteristic_length`) is a true upper
bound of the assembled model's highest frequency, but a loose one where the elements are thin:
it lets each element dilate in its three directions at once, which neighbouring elements
sharing its nodes do not allow. On the corneal dome's bricks (0.5 x 0.5 x 0.345 mm in the
band) the assembled whole-eye model's critical step, from dense eigen-solves of M^-1 K, is
1.46x the element bound at the pressurised state, 1.78x at 1 mm of the cut and 1.46x at 2.5 mm.
The shortcut of taking the thinnest dimension as the length (LS-DYNA's V / A_max) is no
bound: on small uniform meshes its step was 0.66-0.95x the critical one.

So, like Abaqus/Explicit's global estimator, the stepper keeps an iterate v of M^-1 (K + D)
(free dofs) and takes one power iteration every ``Controls.global_every`` steps:

    w = M^-1 (f_int(x + h v) - f_int(x)) / h + M^-1 D v,   lam_RQ = (v . M w) / (v . M v),

with h v of at most PERTURB_REL times the shortest element length. D = diag(k_a) holds the
contact springs' stiffness on each node as the stepper holds it (``stepper.hold_contact``:
k_a = sum over the points in contact of k N_a, falling by CONTACT_RELEASE per step once they
leave): the springs' stiffness K_c is at most D (``kernels.add_embedded_contact_chunked``), so
lam_max(M^-1 (K + D)) bounds the assembled model's highest frequency with its contact. The
element bound and the springs' bound max_a k_a / m_a add (frequencies in series), a loose sum
where the blade's springs and the stiffest elements sit at different nodes: on the whole eye
at 0.5-2.2 mm of the cut, dense eigen-solves gave a critical step of M^-1 (K + D) 1.19-1.25x the
series sum of the elements' true frequency and the springs'. The Rayleigh quotient reaches
lam_max from below, so the estimate lam_hat is guarded. It is kept as the ratio
rho = lam_hat / lam_e to the element bound lam_e = (2 / dt_e)^2, which follows the material's
stiffening (and softening) at every step between the updates:

* it starts at the series bound, lam_e + max_a k_a / m_a;
* at each update it falls by at most DECAY from the frequency the last step used, and not
  below (1 + MARGIN) lam_RQ;
* a step that deletes elements (their nodes lose mass, and a mode may become local there)
  seeds the iterate at their nodes and takes BURST iterations; rho does not fall then;
* the increment of every step is a trial vector too: its quotient (the adaptive damping's,
  ``stepper.assemble``) raises rho at once when it exceeds the estimate, and the iterate then
  restarts from it (a mode the motion excites, such as one left behind by a sudden release);
* rho >= RHO_MIN: the step is at most 1.6x the element bound;
* between updates, springs that came into contact (or stiffened) since the last update add
  in series: lam <= lam_hat + max_a (k_a - k_a at the update)_+ / m_a (Weyl's inequality),
  and lam never exceeds the series bound (``stepper.stable_step``).

The step then is safety x 2 / sqrt(lam); an instability needs the estimate below 0.81 lam_max
at safety 0.9. The Prony overstress stiffens the element by at most 1 + sum g
(``viscoelastic.stiffening_bound``), which multiplies the elements' part of lam_RQ.
Follower-pressure load stiffness is not counted (as in the element bound).
"""
import math

import numpy as np
from numba import njit

from corneal_cut_sim.fe.element_kernel import element_forces
from corneal_cut_sim.fe.kernels import CK_GS_LAM, CK_GS_RATIO, CK_STEPS
from corneal_cut_sim.fe.team import ON, PROBE, element_job

#: the probe displacement's largest component over the shortest element length (-)
PERTURB_REL = 1e-6
#: largest fall of the ratio to the element bound per update (-)
DECAY = 0.05
#: the estimate stays at least (1 + MARGIN) times the Rayleigh quotient (-)
MARGIN = 0.05
#: steps between two power iterations in the solver's default
GLOBAL_EVERY = 16
#: power iterations on a step that deleted elements
BURST = 10
#: the estimate's step is at most 1 / sqrt(RHO_MIN) = 1.6x the element bound
RHO_MIN = 1.0 / 1.6 ** 2


def initial_iterate(nn):
    """A fixed starting iterate (nn, 3): the same on every run (reproducible steps)."""
    return np.random.default_rng(20261223).standard_normal((nn, 3))


@njit(cache=True, inline="always")
def node_force(rows, node_ptr, node_slot, n):
    """Node n's assembled force (3 components, N) from the element-force rows (8 ne, 3)."""
    n = np.uint64(n)  # unsigned indices: no negative-index fix-ups
    s0 = s1 = s2 = 0.0
    for k in range(np.uint64(node_ptr[n]), np.uint64(node_ptr[n + 1])):
        q = np.uint64(node_slot[k])
        s0 += rows[q, 0]
        s1 += rows[q, 1]
        s2 += rows[q, 2]
    return s0, s1, s2


@njit(cache=True, inline="always")
def copy_flat(src, dst):
    """dst <- src, contiguous arrays of one size, as one flat loop (2.5x numba's dst[...] =
    src on the probe's frames)."""
    a = src.reshape(src.size)
    b = dst.reshape(dst.size)
    for i in range(a.size):
        b[i] = a[i]


@njit(cache=True, inline="always")
def _abs_max(v):
    """The largest |v_i| of a contiguous array (NaN where v holds one: the caller restarts)."""
    a = v.reshape(v.size)
    vmax = 0.0
    for i in range(a.size):
        vmax = max(vmax, abs(a[i]))
    return vmax


@njit(cache=True)
def _probe_forces(m, d, at_probe, team):
    """Element forces at the probed coordinates d.gs_x (at_probe) or at d.x, into d.gs_fe
    (zero for deleted elements: the kernel skips them, kernels.delete_failed zeroed them), the
    state untouched (its frames, onset strains and the damage the step's element forces saw,
    d.gs_elem[6] (see :func:`keep_damage`), are copied into scratch first). team:
    :mod:`team`'s arrays; with its jobs on, the kernel's runs are a job for the team."""
    copy_flat(d.frames, d.gs_frames)
    copy_flat(d.gs_elem[6], d.gs_elem[4])
    copy_flat(d.eps0, d.gs_elem[5])
    if team[0][ON] != 0:
        element_job(m, d, team, PROBE, 0.0, at_probe)
    else:
        element_forces(m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len, m.rho_e,
                       m.params, m.eps_f, m.elem_blocks, not m.has_cut,
                       d.gs_x if at_probe else d.x, d.v, 0.0, d.alive,
                       d.gs_fe, d.gs_frames, d.gs_elem[0], d.gs_elem[1], d.gs_elem[2],
                       d.gs_elem[3], d.gs_elem[4], d.gs_elem[5])


@njit(cache=True)
def power_iteration(m, d, stiffening, team):
    """One power iteration on M^-1 (K + D) at the current coordinates, D = diag(d.gs_k) (nn,)
    N/m the contact springs' bound: d.gs_v (nn, 3) becomes M^-1 (K + D) v, M-normalised.
    f_int(x) is d.f_int, unless the material has a Prony series (the stepper's forces include
    its overstress), when it is evaluated here too. stiffening: the factor (>= 1) on the
    elements' part of the quotient. team: see _probe_forces. Returns lam_RQ (1/s^2), 0 if the
    iterate vanished (it is then started again). Four passes over the nodes: |v|max, the
    probed coordinates, M^-1 (K + D) v with the quotient's and the norm's sums, the
    normalisation."""
    v, w = d.gs_v, d.gs_w
    nn = v.shape[0]
    vmax = _abs_max(v)
    if vmax == 0.0 or not math.isfinite(vmax):
        return 0.0
    h = PERTURB_REL * m.char_len_min / vmax
    rows = d.gs_fe.reshape((d.gs_fe.shape[0] * 8, 3))
    base = m.prony_g.shape[0] > 0
    if base:  # f_int(x) without the overstress, into w
        _probe_forces(m, d, False, team)
        for n in range(nn):
            w[n, 0], w[n, 1], w[n, 2] = node_force(rows, m.node_ptr, m.node_slot, n)
    f0 = w if base else d.f_int  # f_int(x)
    xp, x = d.gs_x.reshape(3 * nn), d.x.reshape(3 * nn)
    vf = v.reshape(3 * nn)
    for i in range(3 * nn):
        xp[i] = x[i] + h * vf[i]
    _probe_forces(m, d, True, team)
    vmw = vdv = vmv = wmw = 0.0
    for n in range(nn):
        mn = d.mass[n]
        kn = d.gs_k[n] / mn if mn > 0.0 else 0.0
        f = node_force(rows, m.node_ptr, m.node_slot, n)
        for i in range(3):
            w[n, i] = (f[i] - f0[n, i]) / (h * mn) if mn > 0.0 else 0.0
        for j in range(m.bc_ptr[n], m.bc_ptr[n + 1]):
            w[n, m.bc_dofs[j] - 3 * n] = 0.0
            v[n, m.bc_dofs[j] - 3 * n] = 0.0
        for i in range(3):
            if mn > 0.0:
                vmw += mn * v[n, i] * w[n, i]
                vdv += mn * kn * v[n, i] * v[n, i]
                vmv += mn * v[n, i] * v[n, i]
                w[n, i] += kn * v[n, i]
            wmw += mn * w[n, i] * w[n, i]
    if not (vmv > 0.0 and math.isfinite(vmw)):
        copy_flat(d.gs_v0, v)
        return 0.0
    if not (wmw > 0.0 and math.isfinite(wmw)):
        copy_flat(d.gs_v0, v)
        return 0.0
    scale = 1.0 / math.sqrt(wmw)
    wf = w.reshape(3 * nn)
    for i in range(3 * nn):
        vf[i] = wf[i] * scale
    return max(vmw * stiffening + vdv, 0.0) / vmv


@njit(cache=True)
def seed_deleted(m, d):
    """Add to the iterate d.gs_v, at the live nodes of the deleted elements, its fixed start
    d.gs_v0 there with the same M-norm as the iterate: a mode that a deletion made local there
    is then found in a few iterations."""
    v = d.gs_v
    nn = v.shape[0]
    vmv = lml = 0.0
    for n in range(nn):
        for i in range(3):
            vmv += d.mass[n] * v[n, i] * v[n, i]
    mark = d.gs_x[:, 0]  # scratch: 1 at the affected nodes
    mark[:] = 0.0
    for e in range(m.conn.shape[0]):
        if d.alive[e] == 0:
            for a in range(8):
                if d.mass[m.conn[e, a]] > 0.0:
                    mark[m.conn[e, a]] = 1.0
    for n in range(nn):
        if mark[n] > 0.0:
            for i in range(3):
                lml += d.mass[n] * d.gs_v0[n, i] * d.gs_v0[n, i]
    if not (lml > 0.0):
        return
    c = math.sqrt(max(vmv, 1e-300) / lml)
    for n in range(nn):
        if mark[n] > 0.0:
            for i in range(3):
                v[n, i] += c * d.gs_v0[n, i]


@njit(cache=True)
def updates_now(d, every, n_deleted):
    """Whether :func:`global_estimate` takes power iterations on this step (it probes the
    elements' forces at the current state): every ``every`` steps (every > 0), and on a step
    that deleted n_deleted > 0 elements once the estimate has started."""
    if every <= 0:
        return False
    return (n_deleted > 0 and d.clock[CK_GS_RATIO] > 0.0) or int(d.clock[CK_STEPS]) % every == 0


@njit(cache=True)
def keep_damage(d, every, n_deleted):
    """On a step where :func:`global_estimate` probes, keep the damage d.dmg (ne,) as the
    step's element forces saw it in d.gs_elem[6]: the contact, which may run first, damages
    the elements it cuts, and a probe seeing that damage beside forces that did not would
    difference the two."""
    if updates_now(d, every, n_deleted):
        copy_flat(d.dmg, d.gs_elem[6])


@njit(cache=True)
def global_estimate(m, d, every, lam_e, stiffening, n_deleted, lam_inc, team):
    """The guarded global estimate lam_hat (1/s^2) of the highest frequency^2 of M^-1 (K + D)
    (module docstring), 0 when every <= 0 (the stepper then takes the series bound). lam_e
    (1/s^2): the element bound (2 / dt_e)^2, 0 without live elements; rho = lam_hat / lam_e
    is updated by a power iteration when
    the step count is a multiple of every (D then taken from the held springs,
    d.contact_k_hold, into d.gs_k), and by BURST of them, with the iterate seeded at the
    deleted elements, on a step that deleted n_deleted > 0 elements. stiffening: the Prony
    factor 1 + sum g (-). lam_inc (1/s^2): the Rayleigh quotient of the last increment
    (dx . (f_int - the last f_int)) / (dx . M dx), another lower bound of lam_max, and the one
    the motion excites: when (1 + MARGIN) lam_inc exceeds the estimate, rho is raised to it at
    once and the iterate restarts from that increment. team: see _probe_forces."""
    if every <= 0 or not (lam_e > 0.0):
        return 0.0
    rho = d.clock[CK_GS_RATIO]
    burst = n_deleted > 0 and rho > 0.0
    if updates_now(d, every, n_deleted):
        lam_c = 0.0  # the springs' bound at the update
        for n in range(d.mass.shape[0]):
            k = d.contact_k_hold[n]
            d.gs_k[n] = k
            if k > 0.0 and d.mass[n] > 0.0:
                lam_c = max(lam_c, k / d.mass[n])
        if burst:
            seed_deleted(m, d)
        lam_rq = 0.0
        for _ in range(BURST if burst else 1):
            lam_rq = power_iteration(m, d, stiffening, team)
        lam_used = d.clock[CK_GS_LAM]
        if rho > 0.0 and lam_used > 0.0:
            lam = max((1.0 + MARGIN) * lam_rq, lam_used if burst else (1.0 - DECAY) * lam_used)
        else:
            lam = lam_e + lam_c
        rho = min(max(lam / lam_e, RHO_MIN), 1.0 + lam_c / lam_e)
        d.clock[CK_GS_RATIO] = rho
    if rho <= 0.0:
        return 0.0
    if (1.0 + MARGIN) * lam_inc > rho * lam_e:
        rho = (1.0 + MARGIN) * lam_inc / lam_e
        d.clock[CK_GS_RATIO] = rho
        copy_flat(d.dx_prev, d.gs_v)
    return rho * lam_e
