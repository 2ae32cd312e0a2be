"""Central-difference time stepper (numba). One call advances the state to t_end.

:func:`advance` takes the three bundles of :mod:`bundles` (m: ModelArrays, d: State, c:
Controls) and runs the phases of a step, each a small function of them, in order:
forces (element kernel, f_int^n) -> failure (deletion, Eq. 4) -> assembly of f_int and the
external loads (nodal loads, follower pressure) -> contact (rigid bodies with friction, cut
points and their cutting; on a model with contact and serial nodal passes it runs beside the
assembly, one on each of two threads) -> the global stable-step estimate -> stable step
(dt^{n+1/2} from the current tangent stiffness) -> motion (velocity with mass-proportional
damping alpha, fixed or adaptive dynamic relaxation by Underwood's Rayleigh quotient;
prescribed dofs and reactions; energies and x^{n+1} = x^n + dt v^{n+1/2}). On more than one
thread a model of one-point elements runs the whole call in one parallel region, a team of two
threads whose parallel phases are jobs (:mod:`team`, :func:`advance`).
"""
import math

import numpy as np
from numba import njit, prange

from corneal_cut_sim.fe.element_kernel import one_point_runs
from corneal_cut_sim.fe.global_step import global_estimate, keep_damage, node_force
from corneal_cut_sim.fe.kernels import (CK_ALPHA, CK_DT, CK_DTCRIT, CK_GS_LAM, CK_HELD,
                                        CK_STEPS, CK_T, DT_ABOVE_STABLE, EN_DAMP, EN_EXT,
                                        EN_HG, EN_KIN, INVERTED, MAX_STEPS, NONFINITE, OK, RAISED,
                                        add_embedded_contact_chunked, add_follower_pressure,
                                        add_rigid_contact, check_breach, delete_failed,
                                        element_forces, interp)
from corneal_cut_sim.fe.material import P_G0
from corneal_cut_sim.fe.team import (ELEMENTS, FAULT, ON, PROBE, ROLE, STOP, atomic_add,
                                     atomic_store, claim, element_item, element_job, finish,
                                     new_team, next_job, post, wait_done)
from corneal_cut_sim.fe.viscoelastic import (stable_step_factor, stiffening_bound,
                                             viscoelastic_forces, viscoelastic_run)


#: The nodal passes: two per step, each fused over the nodes (gather and loads; velocity,
#: boundary conditions, energies and motion). Models of at least NODAL_PARALLEL_MIN nodes run
#: them in parallel over fixed blocks of NODE_BLOCK nodes (the team's jobs, or a region each),
#: each block's sums kept apart and added in block order: the same bits on any number of
#: threads. Smaller ones run them serially, the assembly beside the contact
#: (assemble_beside_contact). On the idle 2-core machine (AMD EPYC), 10k elements (11,638
#: nodes) on 2 threads, a region each: 8.9 M element-steps/s with serial passes, 10.3 with
#: blocked ones (0.33 -> 0.36x the bare kernel); 2k elements (2,548 nodes): 8.3 serial, 7.3
#: blocked.
NODE_BLOCK = 512
NODAL_PARALLEL_MIN = 8192
#: a team runs a blocked pass as a job of at most this many items, runs of consecutive blocks
BLOCK_ITEMS = 16
#: fall per step of a node's contact stiffness held by hold_contact once its springs leave (-)
CONTACT_RELEASE = 0.01
#: a held spring is let go once its frequency^2 is below this fraction of the elements' bound
RELEASED = 1e-4


@njit(cache=True, inline="always")
def _gather_node(n, fe_rows, node_ptr, node_slot, mass, dx_prev, f_int, f_nodal, lam, f_ext,
                 num, den, w):
    """Node n: f_int[n] <- the sum of the element forces fe_rows (8 ne, 3) (fe as one row per
    element node) over its rows node_slot (CSR); f_ext[n] <- lam f_nodal[n]. Adds to the sums
    the Rayleigh quotient's terms of the last increment dx_prev (num += dx . (f_int - the last
    f_int) N m, den += dx . M dx kg m^2) and the power term w += f_ext . dx_prev (J) of the
    loads it replaces; returns them."""
    s0, s1, s2 = node_force(fe_rows, node_ptr, node_slot, n)
    n = np.uint64(n)  # unsigned indices: no negative-index fix-ups
    d0, d1, d2 = dx_prev[n, 0], dx_prev[n, 1], dx_prev[n, 2]
    mn = mass[n]
    num += d0 * (s0 - f_int[n, 0])
    den += mn * d0 * d0
    num += d1 * (s1 - f_int[n, 1])
    den += mn * d1 * d1
    num += d2 * (s2 - f_int[n, 2])
    den += mn * d2 * d2
    f_int[n, 0], f_int[n, 1], f_int[n, 2] = s0, s1, s2
    w += f_ext[n, 0] * d0 + f_ext[n, 1] * d1 + f_ext[n, 2] * d2
    for i in range(3):
        f_ext[n, i] = f_nodal[n, i] * lam
    return num, den, w


@njit(cache=True, inline="always")
def _move_node(n, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha,
               c1, c2, x, v, v_old, dx_prev, react, pv, pbc, w, ke, wbc):
    """Node n over the step dt (s; dt_avg the mean of this one and the last):
    v <- ((1 - alpha dt/2) v + dt a) / (1 + alpha dt/2) (c1, c2 the two factors; a node with
    zero mass stays at rest), v^{n-1/2} kept in v_old; its prescribed dofs (bc_dofs
    bc_ptr[n]..bc_ptr[n+1]-1, at bc_vals times the amplitude amp) get the velocity that lands
    on their target at t + dt, and their reactions in react; then x <- x + dt v, the increment
    kept in dx_prev. Adds to the sums: pv += m v_mid^2 of the free velocities (kg m^2/s^2),
    pbc the damping power's change (W) where a prescribed velocity replaced one, w += f_ext .
    dx_prev (J, the loads now over the last increment), ke the kinetic energy (J) at step n
    from v^n = (v^{n-1/2} + v^{n+1/2}) / 2, wbc the reactions' work (J) over the last
    increment (trapezoidal); returns them."""
    n = np.uint64(n)  # unsigned indices: no negative-index fix-ups
    m = mass[n]
    w += f_ext[n, 0] * dx_prev[n, 0] + f_ext[n, 1] * dx_prev[n, 1] + f_ext[n, 2] * dx_prev[n, 2]
    if m > 0.0:
        h = dt_avg / m
        p = 0.0
        for i in range(3):
            vo = v[n, i]
            v_old[n, i] = vo
            vn = (c1 * vo + h * (f_ext[n, i] - f_int[n, i])) * c2
            v[n, i] = vn
            vm = 0.5 * (vo + vn)
            p += vm * vm
        pv += m * p
    else:
        for i in range(3):
            v_old[n, i] = v[n, i]
            v[n, i] = 0.0
    for j in range(np.uint64(bc_ptr[n]), np.uint64(bc_ptr[n + 1])):
        i = np.uint64(bc_dofs[j] - 3 * np.int64(n))
        vn = (X[n, i] + bc_vals[j] * amp - x[n, i]) / dt
        vo = v_old[n, i]
        vfree = v[n, i]
        v[n, i] = vn
        r = (m * (vn - vo) / dt_avg + alpha * m * 0.5 * (vn + vo)
             - (f_ext[n, i] - f_int[n, i]))
        wbc += 0.5 * (react[j] + r) * dx_prev[n, i]
        react[j] = r
        pbc += 0.25 * alpha * m * ((vn + vo) ** 2 - (vfree + vo) ** 2)
    k = 0.0
    for i in range(3):
        vm = 0.5 * (v[n, i] + v_old[n, i])
        k += vm * vm
        dd = dt * v[n, i]
        dx_prev[n, i] = dd
        x[n, i] += dd
    ke += 0.5 * m * k
    return pv, pbc, w, ke, wbc


# The passes take their arrays one by one: a parallel loop would not write through arrays
# reached inside a named tuple (numba copies them for its threads).
@njit(cache=True)
def _gather_serial(fe, node_ptr, node_slot, mass, dx_prev, f_int, f_nodal, lam, f_ext):
    """_gather_node over all nodes in order, fe (ne, 8, 3). Returns (num, den, w)."""
    fe_rows = fe.reshape((fe.shape[0] * 8, 3))
    num = den = w = 0.0
    for n in range(mass.shape[0]):
        num, den, w = _gather_node(n, fe_rows, node_ptr, node_slot, mass, dx_prev, f_int,
                                   f_nodal, lam, f_ext, num, den, w)
    return num, den, w


@njit(cache=True)
def node_blocks(nn):
    """The blocks of NODE_BLOCK nodes that the nodal passes of a model of nn nodes run over
    (0: serial passes, below NODAL_PARALLEL_MIN nodes)."""
    return (nn + NODE_BLOCK - 1) // NODE_BLOCK if nn >= NODAL_PARALLEL_MIN else 0


@njit(cache=True)
def block_items(n_blocks):
    """The items of a team's job over n_blocks node blocks: runs of consecutive blocks."""
    return min(n_blocks, BLOCK_ITEMS)


@njit(cache=True, inline="always")
def _item_blocks(i, n_blocks):
    """The blocks b0 .. b1 - 1 of item i of a job over n_blocks node blocks."""
    ni = block_items(n_blocks)
    return i * n_blocks // ni, (i + 1) * n_blocks // ni


@njit(cache=True)
def _block_total(sums, j):
    """Column j of the blocks' sums (n_blocks, 8), added in block order."""
    t = 0.0
    for b in range(sums.shape[0]):
        t += sums[b, j]
    return t


@njit(cache=True)
def _gather_item(i, fe, node_ptr, node_slot, mass, dx_prev, f_int, f_nodal, lam, f_ext, sums):
    """Item i of the blocked gather (a team's item, or an iteration of _gather_blocks): its
    blocks (_item_blocks), each block's (num, den, w) into sums[b, :3]."""
    fe_rows = fe.reshape((fe.shape[0] * 8, 3))
    b0, b1 = _item_blocks(i, sums.shape[0])
    for b in range(b0, b1):
        num = den = w = 0.0
        for n in range(b * NODE_BLOCK, min(mass.shape[0], (b + 1) * NODE_BLOCK)):
            num, den, w = _gather_node(n, fe_rows, node_ptr, node_slot, mass, dx_prev, f_int,
                                       f_nodal, lam, f_ext, num, den, w)
        sums[b, 0], sums[b, 1], sums[b, 2] = num, den, w


@njit(cache=True, parallel=True)
def _gather_blocks(fe, node_ptr, node_slot, mass, dx_prev, f_int, f_nodal, lam, f_ext, sums):
    """The items of the blocked gather in parallel, the blocks' sums into sums (nblocks, 8)."""
    for i in prange(block_items(sums.shape[0])):
        _gather_item(i, fe, node_ptr, node_slot, mass, dx_prev, f_int, f_nodal, lam, f_ext, sums)


@njit(cache=True)
def _move_part(k, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha, c1,
               c2, x, v, v_old, dx_prev, react):
    """_move_node over half k (0, 1) of the nodes, in order (a team's item). Returns its (pv,
    pbc, w, ke, wbc)."""
    nn = mass.shape[0]
    pv = pbc = w = ke = wbc = 0.0
    for n in range(k * (nn // 2), nn if k else nn // 2):
        pv, pbc, w, ke, wbc = _move_node(n, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int,
                                         dt, dt_avg, alpha, c1, c2, x, v, v_old, dx_prev, react,
                                         pv, pbc, w, ke, wbc)
    return pv, pbc, w, ke, wbc


@njit(cache=True)
def _move_serial(X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha, c1,
                 c2, x, v, v_old, dx_prev, react):
    """_move_node over all nodes in order, the sums of the two halves (_move_part) kept apart
    and added in order as a team adds them. Returns (pv, pbc, w, ke, wbc). One loop from node
    0: two loops, the second from a computed start, ran the pass 1.2x slower."""
    nn = mass.shape[0]
    half = nn // 2
    s0 = s1 = s2 = s3 = s4 = 0.0
    pv = pbc = w = ke = wbc = 0.0
    for n in range(nn):
        if n == half:
            s0, s1, s2, s3, s4 = pv, pbc, w, ke, wbc
            pv = pbc = w = ke = wbc = 0.0
        pv, pbc, w, ke, wbc = _move_node(n, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int,
                                         dt, dt_avg, alpha, c1, c2, x, v, v_old, dx_prev, react,
                                         pv, pbc, w, ke, wbc)
    return (0.0 + s0) + pv, (0.0 + s1) + pbc, (0.0 + s2) + w, (0.0 + s3) + ke, (0.0 + s4) + wbc


@njit(cache=True)
def _move_item(i, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha, c1,
               c2, x, v, v_old, dx_prev, react, sums):
    """Item i of the blocked motion (a team's item, or an iteration of _move_blocks): its
    blocks (_item_blocks), each block's (pv, pbc, w, ke, wbc) into sums[b, :5]."""
    b0, b1 = _item_blocks(i, sums.shape[0])
    for b in range(b0, b1):
        pv = pbc = w = ke = wbc = 0.0
        for n in range(b * NODE_BLOCK, min(mass.shape[0], (b + 1) * NODE_BLOCK)):
            pv, pbc, w, ke, wbc = _move_node(n, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext,
                                             f_int, dt, dt_avg, alpha, c1, c2, x, v, v_old,
                                             dx_prev, react, pv, pbc, w, ke, wbc)
        sums[b, 0], sums[b, 1], sums[b, 2], sums[b, 3], sums[b, 4] = pv, pbc, w, ke, wbc


@njit(cache=True, parallel=True)
def _move_blocks(X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha, c1,
                 c2, x, v, v_old, dx_prev, react, sums):
    """The items of the blocked motion in parallel, the blocks' sums into sums (nblocks, 8)."""
    for i in prange(block_items(sums.shape[0])):
        _move_item(i, X, bc_ptr, bc_dofs, bc_vals, amp, mass, f_ext, f_int, dt, dt_avg, alpha,
                   c1, c2, x, v, v_old, dx_prev, react, sums)


# -- the phases of a step: m ModelArrays (read-only), d State (updated in place), c Controls --
@njit(cache=True)
def forces(m, d, dt_prev, team):
    """Forces: the element kernel, fe (ne, 8, 3) at the current x, damage on the way, then the
    Prony overstress if the material has one (each a job for the team when its jobs are on,
    see :mod:`team`). Returns (the elements' critical step s, inverted elements, first
    inverted, hourglass energy J)."""
    ctl, res, args, _ = team
    if ctl[ON] != 0:
        dt_elem, n_inv, first_inv, e_hg = element_job(m, d, team, ELEMENTS, dt_prev, False)
    else:
        dt_elem, n_inv, first_inv, e_hg = element_forces(
            # Model
            m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len, m.rho_e, m.params,
            m.eps_f, m.elem_blocks, not m.has_cut,  # with a cut, Eq. 4 acts through the puncture
            # Data in
            d.x, d.v, dt_prev, d.alive,
            # Data out
            d.fe, d.frames, d.e_int, d.e_strain, d.sig_vm, d.dt_e, d.dmg, d.eps0)
    if m.prony_g.shape[0] > 0 and ctl[ON] != 0:
        args[0] = dt_prev
        _run_job(m, d, team, PRONY, one_point_runs(m.conn.shape[0]))
        dt_elem *= stable_step_factor(m.prony_g)
    elif m.prony_g.shape[0] > 0:
        dt_elem *= viscoelastic_forces(
            one_point_runs(m.conn.shape[0]), m.conn, m.g_mean, m.volume, m.prony_g, m.prony_tau, m.params[P_G0],
            d.x, d.v, dt_prev, d.alive, d.dmg,
            d.fe, d.e_int, d.e_strain, d.dt_e, d.visc_h, d.visc_e, d.visc_diss)
    return dt_elem, n_inv, first_inv, e_hg


@njit(cache=True)
def failure(m, d):
    """Failure (Eq. 4): delete the elements whose damage reached 1. Returns how many."""
    return delete_failed(
        # Model
        m.conn, m.elem_mass,
        # Data in
        d.dmg, d.e_int,
        # Data out
        d.v, d.alive, d.node_nalive, d.mass, d.fe, d.gs_fe, d.en)


@njit(cache=True)
def assemble(m, d, t_load, team):
    """Assembly and external loads, one pass over the nodes: f_int (nn, 3) from the element
    forces, f_ext <- the nodal loads, then the follower pressure, scaled by the load amplitude
    at t_load (s). The pass is serial, or over the blocks of the team's sums (see NODE_BLOCK),
    as a job for the team when its jobs are on. Returns (num, den): the Rayleigh quotient's
    terms of the last increment (dx . (f_int - the last f_int) N m, dx . M dx kg m^2), and
    the work term f_ext . dx_prev (J) of the loads replaced."""
    ctl, res, args, sums = team
    if sums.shape[0] == 0:
        return _assemble_serial(m, d, t_load)
    lam = interp(t_load, m.load_t, m.load_v)
    if ctl[ON] != 0:
        args[0] = lam
        _run_job(m, d, team, GATHER, block_items(sums.shape[0]))
    else:
        _gather_blocks(d.fe, m.node_ptr, m.node_slot, d.mass, d.dx_prev, d.f_int, m.f_nodal, lam,
                       d.f_ext, sums)
    num, den, w_old = _block_total(sums, 0), _block_total(sums, 1), _block_total(sums, 2)
    add_follower_pressure(d.x, m.facets, m.facet_elem, m.facet_p, lam, d.alive, d.f_ext)
    return num, den, w_old


@njit(cache=True)
def _assemble_serial(m, d, t_load):
    """assemble with the serial pass (the side-by-side item's)."""
    lam = interp(t_load, m.load_t, m.load_v)
    num, den, w_old = _gather_serial(d.fe, m.node_ptr, m.node_slot, d.mass, d.dx_prev, d.f_int,
                                     m.f_nodal, lam, d.f_ext)
    add_follower_pressure(d.x, m.facets, m.facet_elem, m.facet_p, lam, d.alive, d.f_ext)
    return num, den, w_old


@njit(cache=True)
def contact(m, d, t):
    """Contact at time t (s): contact nodes and cut points against the rigid bodies
    (penalty, friction), the cutting of the points and the puncture check on the posterior
    layer's load. Adds to d.f_contact (zero before; add_contact_forces moves it to f_ext),
    sets body_wrench and d.node_k_contact (the springs' active
    stiffness on each node, N/m, from which the stable step follows: hold_contact; it is
    zero already where no spring is held). Returns (whether a spring acts, whether a rigid
    contact node's does, the runs of cut points given forces: d.cpt_hit[:n])."""
    if d.clock[CK_HELD] > 0.0:
        d.node_k_contact[:] = 0.0
    dt_c = add_rigid_contact(
        # Model
        m.contact_nodes, m.body_ptr, m.plane_cuts, m.contact_stiffness, m.friction,
        m.friction_v_eps,
        # Data in
        d.x, d.v, d.mass, t, d.plane_p, d.plane_n, d.body_v, d.body_ref,
        # Data out
        d.f_contact, d.body_wrench, d.node_k_contact)
    rigid = dt_c < np.inf
    n_runs = 0
    if d.cpt_elem.shape[0] > 0:
        dt_cut, layer_load, n_runs = add_embedded_contact_chunked(
            # Model
            m.conn, m.cut_law, m.cut_k, m.body_ptr, m.plane_cuts, m.friction, m.friction_v_eps,
            # Data in
            d.cpt_elem, d.cpt_run, d.cpt_n, d.cpt_gated, d.elem_npts,
            d.cpt_chunk, d.cpt_nlo, d.cpt_nhi, True,
            d.x, d.v, d.mass, t, d.alive, d.plane_p, d.plane_n, d.body_v, d.body_ref, d.clock,
            # Data out
            d.dmg, d.cpt_cut, d.cpt_gmax, d.elem_ncut, d.node_k_contact, d.cpt_hit, d.f_contact,
            d.body_wrench, d.en)
        check_breach(layer_load, m.breach_force, d.clock)  # the points see it from the next step
        dt_c = min(dt_c, dt_cut)
    return dt_c < np.inf, rigid, n_runs


@njit(cache=True)
def add_contact_forces(m, d, rigid, n_runs):
    """f_ext += d.f_contact, and f_contact <- 0, at the nodes :func:`contact` gave forces:
    the rigid contact's nodes with a spring acting (rigid), the nodes of the elements of the
    runs d.cpt_hit[:n_runs]. A node met twice gets zero the second time."""
    f, fc = d.f_ext, d.f_contact
    if rigid:
        for k in range(m.contact_nodes.shape[0]):
            n = m.contact_nodes[k]
            if d.node_k_contact[n] > 0.0:
                for i in range(3):
                    f[n, i] += fc[n, i]
                    fc[n, i] = 0.0
    for h in range(n_runs):
        e = d.cpt_elem[d.cpt_run[d.cpt_hit[h]]]
        for a in range(8):
            n = m.conn[e, a]
            for i in range(3):
                f[n, i] += fc[n, i]
                fc[n, i] = 0.0


@njit(cache=True, parallel=True)
def assemble_beside_contact(m, d, t_load, t, out):
    """_assemble_serial and contact at time t (s) side by side, one on each of two threads:
    neither writes an array the other touches (the contact forces go to d.f_contact, f_ext
    and f_int are the assembly's). out (6,) scratch. Returns (num, den, w_old) of the
    assembly and contact's three results."""
    for k in prange(2):
        _assembly_or_contact(m, d, k, t_load, t, out)
    return out[0], out[1], out[2], out[3] > 0.0, out[4] > 0.0, int(out[5])


@njit(cache=True)
def _assembly_or_contact(m, d, k, t_load, t, out):
    """Item k of the assembly beside the contact: 0 assemble (out[0:3]), 1 contact (out[3:6])."""
    if k == 0:
        out[0], out[1], out[2] = _assemble_serial(m, d, t_load)
    else:
        hit, rigid, n_runs = contact(m, d, t)
        out[3], out[4], out[5] = hit, rigid, n_runs


#: the team's job kinds of the stepper: the assembly beside the contact (items 0 and 1,
#: _assembly_or_contact), the motion (its two halves, _move_part, or runs of its blocks,
#: _move_item), the blocked gather (runs of its blocks, _gather_item), the Prony overstress
#: (runs of the elements, viscoelastic.viscoelastic_run)
ASSEMBLY_CONTACT = 3
MOTION = 4
GATHER = 5
PRONY = 6


@njit(cache=True)
def _team_item(m, d, team, kind, i):
    """Item i of a team's job of any kind (see :mod:`team`), its results into the team's
    res[i] (res[0] for the assembly beside the contact), or for a blocked pass its blocks'
    into the team's sums; the job's scalars in args."""
    ctl, res, args, sums = team
    if kind == ELEMENTS or kind == PROBE:
        element_item(m, d, team, kind, i)
    elif kind == ASSEMBLY_CONTACT:
        _assembly_or_contact(m, d, i, args[0], args[1], res[0])
    elif kind == GATHER:
        _gather_item(i, d.fe, m.node_ptr, m.node_slot, d.mass, d.dx_prev, d.f_int, m.f_nodal,
                     args[0], d.f_ext, sums)
    elif kind == PRONY:
        viscoelastic_run(i, one_point_runs(m.conn.shape[0]), m.conn, m.g_mean, m.volume,
                         m.prony_g, m.prony_tau, m.params[P_G0], d.x, d.v, args[0], d.alive,
                         d.dmg, d.fe, d.e_int, d.e_strain, d.dt_e, d.visc_h, d.visc_e,
                         d.visc_diss)
    elif sums.shape[0] > 0:  # MOTION over runs of the blocks
        _move_item(i, m.X, m.bc_ptr, m.bc_dofs, m.bc_vals, args[0], d.mass, d.f_ext, d.f_int,
                   args[1], args[2], args[3], args[4], args[5], d.x, d.v, d.v_old, d.dx_prev,
                   d.react, sums)
    else:  # MOTION, a half of the nodes
        res[i, 0], res[i, 1], res[i, 2], res[i, 3], res[i, 4] = _move_part(
            i, m.X, m.bc_ptr, m.bc_dofs, m.bc_vals, args[0], d.mass, d.f_ext, d.f_int, args[1],
            args[2], args[3], args[4], args[5], d.x, d.v, d.v_old, d.dx_prev, d.react)


@njit(cache=True)
def _run_job(m, d, team, kind, n_items):
    """The leader posts a job of the stepper's, works on it from the front and waits until
    it is done (the job's scalars written before)."""
    ctl = team[0]
    job = post(ctl, kind, n_items)
    while True:
        i = claim(ctl, job, True)
        if i < 0:
            break
        _team_item(m, d, team, kind, i)
        finish(ctl)
    wait_done(ctl, n_items)


@njit(cache=True)
def assemble_and_contact(m, d, t_load, t, out, beside, team):
    """The assembly (at load time t_load s) and the contact (at t s), where beside (the model
    has contact and serial nodal passes) side by side: as a job of two items for the team
    when its jobs are on, else on two threads of their own; otherwise one after the other.
    Returns (num, den, w_old, hit, rigid, n_runs) (see assemble, contact)."""
    if beside and team[0][ON] != 0:
        ctl, res, args, _ = team
        args[0], args[1] = t_load, t
        _run_job(m, d, team, ASSEMBLY_CONTACT, 2)
        r = res[0]
        return r[0], r[1], r[2], r[3] > 0.0, r[4] > 0.0, int(r[5])
    if beside:
        return assemble_beside_contact(m, d, t_load, t, out)
    num, den, w_ext_old = assemble(m, d, t_load, team)
    hit, rigid, n_runs = contact(m, d, t)
    return num, den, w_ext_old, hit, rigid, n_runs


@njit(cache=True)
def hold_contact(d, hit, lam_e):
    """The contact springs' stiffness on each node, held: d.contact_k_hold (nn,) N/m <-
    max(d.node_k_contact, (1 - CONTACT_RELEASE) d.contact_k_hold). A node that bounces off
    comes back within a few steps, and a free step several times its spring's critical one
    (the elements' global step, without contact) pumps energy into it: a pressed block chattered
    off its plane that way. A held spring whose frequency^2 has fallen below RELEASED times
    the elements' bound lam_e (1/s^2) is let go; the nodes still held are counted in the clock
    (CK_HELD), and with none and no spring acting (hit False) nothing is visited. Returns
    (lam_c, lam_new) 1/s^2: the springs' bound max_a k_a / m_a and that of their stiffening
    since the global estimate's last update, max_a (k_a - d.gs_k[a])_+ / m_a."""
    lam_c = lam_new = 0.0
    if not hit and d.clock[CK_HELD] == 0.0:
        return lam_c, lam_new
    held = 0
    for n in range(d.mass.shape[0]):
        k_now = d.node_k_contact[n]
        k = max(k_now, (1.0 - CONTACT_RELEASE) * d.contact_k_hold[n])
        mn = d.mass[n]
        if k_now > 0.0 or k > RELEASED * lam_e * mn:
            held += 1
            if mn > 0.0:
                lam_c = max(lam_c, k / mn)
                lam_new = max(lam_new, (k - d.gs_k[n]) / mn)
        else:
            k = 0.0
        d.contact_k_hold[n] = k
    d.clock[CK_HELD] = held
    return lam_c, lam_new


@njit(cache=True)
def stable_step(d, c, dt_elem, lam_e, lam_hat, lam_c, lam_new, t):
    """Stable step from time t (s). The highest frequency^2 lam is the series bound of the
    elements (dt_elem s, their bound; lam_e = (2 / dt_elem)^2) and the held contact springs
    (lam_c, see hold_contact), lam_e + lam_c, or, with the global estimate lam_hat > 0
    (1/s^2, fe.global_step), lam_hat plus the springs' stiffening since its update lam_new,
    never above the series bound; it is kept in the clock (CK_GS_LAM). dt_crit = 2 / sqrt(lam).
    The step taken is dt_fixed, cut to land on t_end, or dt_want = min(dt_max, safety
    dt_crit) balanced over what is left to t_end: (t_end - t) / ceil((t_end - t) / dt_want).
    Equal steps, not a short one at the end: central differences with a short step before each
    long one (the interval of every advance call) grew a mode at 0.86 of its critical step, with
    a step below the critical step throughout. Without c.land, dt_want, cut to what is left
    (the loop takes a step only where the last one fits, so a cut step is at least that
    long). Returns (dt_crit, dt) s."""
    if lam_hat > 0.0:
        lam = min(lam_e + lam_c, lam_hat + lam_new)
        d.clock[CK_GS_LAM] = lam
        dt_crit = 2.0 / math.sqrt(lam)
    elif lam_c > 0.0:
        dt_crit = 1.0 / math.sqrt(1.0 / (dt_elem * dt_elem) + 0.25 * lam_c)
    else:
        dt_crit = dt_elem  # the element bound, bit for bit
    d.clock[CK_DTCRIT] = dt_crit
    left = c.t_end - t
    if c.dt_fixed > 0.0:
        dt = c.dt_fixed
        if dt > left:
            dt = max(left, 1e-3 * dt)
    else:
        dt = min(c.dt_max, c.safety * dt_crit)
        if not c.land:
            dt = min(dt, left)
        elif left < np.inf:
            dt = left / math.ceil(left / dt * (1.0 - 1e-12))
    return dt_crit, dt


@njit(cache=True)
def motion(m, d, c, t, dt, dt_prev, num, den, w_ext_old, e_hg, team):
    """Integration, boundary conditions and bookkeeping of the step from t (s) over dt (s),
    one pass over the nodes (_move_node): the damping alpha (fixed, or Underwood's adaptive
    dynamic relaxation from the Rayleigh quotient num / den of the last increment, see
    assemble), v^{n+1/2} by central differences, the prescribed dofs' velocities that land
    exactly on their targets at t + dt and their reactions, x^{n+1} = x^n + dt v^{n+1/2}; the
    energies (kinetic at step n, damping, hourglass e_hg J, the external work of the last step,
    trapezoidal like the element work in e_int, from w_ext_old J, the work term of the loads it
    started with), the bodies' impulse and the clock. The pass is serial, or over the blocks
    of the team's sums; with the team's jobs on, its halves or runs of its blocks are a job.
    Returns the kinetic energy (J)."""
    dt_avg = dt if dt_prev == 0.0 else 0.5 * (dt + dt_prev)
    alpha = c.damping
    if c.adaptive_dr:
        if den > 0.0 and num > 0.0:
            alpha = min(2.0 * math.sqrt(num / den), 1.9 / dt)
        else:
            alpha = d.clock[CK_ALPHA]
    d.clock[CK_ALPHA] = alpha
    c1 = 1.0 - 0.5 * alpha * dt_avg
    c2 = 1.0 / (1.0 + 0.5 * alpha * dt_avg)
    amp = interp(min(t + dt, c.hold_time), m.bc_t, m.bc_v)
    ctl, res, args, sums = team
    if sums.shape[0] > 0:
        if ctl[ON] != 0:
            args[0], args[1], args[2], args[3], args[4], args[5] = amp, dt, dt_avg, alpha, c1, c2
            _run_job(m, d, team, MOTION, block_items(sums.shape[0]))
        else:
            _move_blocks(m.X, m.bc_ptr, m.bc_dofs, m.bc_vals, amp, d.mass, d.f_ext, d.f_int, dt,
                         dt_avg, alpha, c1, c2, d.x, d.v, d.v_old, d.dx_prev, d.react, sums)
        pv, pbc, w_ext_new, ke, wbc = (_block_total(sums, 0), _block_total(sums, 1),
                                       _block_total(sums, 2), _block_total(sums, 3),
                                       _block_total(sums, 4))
    elif ctl[ON] != 0:
        args[0], args[1], args[2], args[3], args[4], args[5] = amp, dt, dt_avg, alpha, c1, c2
        _run_job(m, d, team, MOTION, 2)  # the two halves of _move_part
        pv = pbc = w_ext_new = ke = wbc = 0.0
        for k in range(2):
            pv += res[k, 0]
            pbc += res[k, 1]
            w_ext_new += res[k, 2]
            ke += res[k, 3]
            wbc += res[k, 4]
    else:
        pv, pbc, w_ext_new, ke, wbc = _move_serial(
            m.X, m.bc_ptr, m.bc_dofs, m.bc_vals, amp, d.mass, d.f_ext, d.f_int, dt, dt_avg,
            alpha, c1, c2, d.x, d.v, d.v_old, d.dx_prev, d.react)
    d.en[EN_EXT] += 0.5 * (w_ext_old + w_ext_new)
    d.en[EN_EXT] += wbc
    for b in range(d.body_wrench.shape[0]):
        for k in range(6):
            d.body_impulse[b, k] += d.body_wrench[b, k] * dt
    d.en[EN_KIN] = ke
    d.en[EN_DAMP] += (alpha * pv + pbc) * dt_avg
    d.en[EN_HG] = e_hg
    d.clock[CK_T] = t + dt
    d.clock[CK_DT] = dt
    d.clock[CK_STEPS] += 1
    return ke


@njit(cache=True)
def _steps(m, d, c, team):
    """The step loop of :func:`advance` (its results), the parallel phases as the team's jobs
    when team's jobs are on."""
    steps = 0
    out = np.zeros(6)  # assemble_beside_contact's results
    sums = team[3]  # the blocks' sums of blocked nodal passes (no rows: serial passes)
    # the contact beside a serial assembly, where the model has contact to run
    beside = sums.shape[0] == 0 and (m.contact_nodes.shape[0] > 0 or d.cpt_elem.shape[0] > 0)
    stiffening = stiffening_bound(m.prony_g)  # 1 without a Prony series
    while d.clock[CK_T] < c.t_end * (1.0 - 1e-12) - 1e-15 and (
            c.land or d.clock[CK_T] + d.clock[CK_DT] <= c.t_end * (1.0 + 1e-12)):
        if steps >= c.max_steps:
            return MAX_STEPS, steps
        dt_prev = d.clock[CK_DT]
        dt_elem, n_inv, first_inv, e_hg = forces(m, d, dt_prev, team)
        if n_inv > 0:
            return INVERTED, first_inv
        n_deleted = failure(m, d)
        t = d.clock[CK_T]
        keep_damage(d, c.global_every, n_deleted)  # the contact may damage the cut elements
        num, den, w_ext_old, hit, rigid, n_runs = assemble_and_contact(
            m, d, min(t, c.hold_time), t, out, beside, team)
        add_contact_forces(m, d, rigid, n_runs)
        lam_inc = num / den if den > 0.0 else 0.0
        lam_e = 4.0 / (dt_elem * dt_elem)  # the element bound's frequency^2 (0: no element)
        lam_hat = global_estimate(m, d, c.global_every, lam_e, stiffening, n_deleted, lam_inc,
                                  team)
        lam_c, lam_new = hold_contact(d, hit, lam_e)
        dt_crit, dt = stable_step(d, c, dt_elem, lam_e, lam_hat, lam_c, lam_new, t)
        if c.dt_fixed > dt_crit:
            return DT_ABOVE_STABLE, steps
        ke = motion(m, d, c, t, dt, dt_prev, num, den, w_ext_old, e_hg, team)
        steps += 1
        if team[0][FAULT] != 0:
            return RAISED, steps
        if not (math.isfinite(ke) and math.isfinite(dt_crit)):
            return NONFINITE, steps
    return OK, steps


@njit(cache=True)
def _lead(m, d, c, team):
    """The leader's part of the team's region: the step loop, then the helper is told to stop
    (also when a kernel raised: status RAISED)."""
    try:
        status, info = _steps(m, d, c, team)
    except Exception:  # noqa: BLE001 - the helper must be stopped whatever happened
        status, info = RAISED, 0
    atomic_store(team[0], STOP, 1)
    return status, info


@njit(cache=True)
def _help(m, d, team):
    """The helper's part: the items it claims of each job, until the leader stops. An item
    that raises marks the team's FAULT (the leader then stops) and counts as done."""
    ctl = team[0]
    last = 0
    while True:
        w = next_job(ctl, last)
        if w < 0:
            return
        last = w >> 32
        kind = (w >> 16) & 255
        while True:
            i = claim(ctl, last, False)
            if i < 0:
                break
            try:
                _team_item(m, d, team, kind, i)
            except Exception:  # noqa: BLE001 - the leader must not wait for it
                ctl[FAULT] = 1
            finish(ctl)


@njit(cache=True, parallel=True)
def _team_region(m, d, c, team, out):
    """One parallel region for a whole advance call: the first thread to arrive leads, the
    other helps (:mod:`team`). out (2,) int64: advance's (status, info)."""
    for k in prange(2):
        if atomic_add(team[0], ROLE, 1) == 0:
            status, info = _lead(m, d, c, team)
            out[0], out[1] = status, info
        else:
            _help(m, d, team)


@njit(cache=True)
def uses_team(m, d, threads):
    """Whether :func:`advance` on threads runs as a team (see there)."""
    return threads > 1 and m.dndx.shape[1] == 1


@njit(cache=True, nogil=True)  # the node's executor runs while a worker steps
def advance(m, d, c, threads):
    """Advance the state d (:class:`bundles.State`) of model m (:class:`bundles.ModelArrays`)
    to time c.t_end (s) or c.max_steps steps (c: :class:`bundles.Controls`).

    c.dt_fixed > 0 asks for a fixed step, which must stay below the stable one; otherwise
    dt = min(dt_max, safety * dt_crit). Returns (status, info): status OK, INVERTED (info =
    element), DT_ABOVE_STABLE, NONFINITE, MAX_STEPS or RAISED. Loads and prescribed
    displacements are evaluated at min(t, hold_time): a quasi-static solve holds them while
    the clock runs on. d.body_impulse (nb, 6) accumulates body_wrench * dt (N s, N m s): the
    wrench's time integral, from which a caller takes the mean wrench over an interval (what a
    sampled load cell reads).

    threads: numba's threads for the call (numba.get_num_threads(), which a cached function
    cannot ask). On more than one, a model of one-point elements runs the call in one
    parallel region, a team of two threads (:mod:`team`); others open a region per parallel
    phase. Both give the same bits.
    """
    team = new_team(node_blocks(d.mass.shape[0]))
    if uses_team(m, d, threads):
        team[0][ON] = 1
        out = np.zeros(2, np.int64)
        _team_region(m, d, c, team, out)
        return out[0], out[1]
    return _steps(m, d, c, team)
