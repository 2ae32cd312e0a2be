"""Central-difference time stepper (numba). One call advances the state to t_end.

Per step n:  f_int^n (element kernel) -> deletion (Eq. 4) -> gather -> f_ext^n (pressure,
nodal loads, rigid-body contact with friction) -> dt^{n+1/2} from the current tangent stiffness -> velocity update with
mass-proportional damping alpha (fixed, or adaptive dynamic relaxation by Underwood's Rayleigh
quotient) -> prescribed dofs -> energies -> x^{n+1} = x^n + dt v^{n+1/2}.
"""
import math

import numpy as np
from numba import njit, prange

from corneal_cut_sim.fe.kernels import (CK_ALPHA, CK_DT, CK_DTCRIT, CK_STEPS, CK_T,
                                        DT_ABOVE_STABLE, EN_DAMP, EN_EXT, EN_HG, EN_KIN, INVERTED,
                                        MAX_STEPS, NONFINITE, OK, add_embedded_contact,
                                        add_follower_pressure, add_rigid_contact, check_breach,
                                        delete_failed,
                                        element_forces,
                                        gather_nodal, interp)


@njit(parallel=True, cache=True)
def _update_velocity(mass, f_ext, f_int, v, v_old, dt_avg, alpha):
    """v <- ((1 - alpha dt/2) v + dt a) / (1 + alpha dt/2); nodes with zero mass stay at rest.

    Keeps v^{n-1/2} in v_old. Returns the damping power sum alpha m v_mid^2 (W).
    """
    c1 = 1.0 - 0.5 * alpha * dt_avg
    c2 = 1.0 / (1.0 + 0.5 * alpha * dt_avg)
    pdamp = 0.0
    for n in prange(mass.shape[0]):
        m = mass[n]
        for i in range(3):
            vo = v[n, i]
            v_old[n, i] = vo
            if m > 0.0:
                vn = (c1 * vo + dt_avg * (f_ext[n, i] - f_int[n, i]) / m) * c2
            else:
                vn = 0.0
            v[n, i] = vn
            vm = 0.5 * (vo + vn)
            pdamp += alpha * m * vm * vm
    return pdamp


@njit(parallel=True, cache=True)
def _kinetic(mass, v, v_old):
    """Kinetic energy (J) at step n, from v^n = (v^{n-1/2} + v^{n+1/2}) / 2."""
    ke = 0.0
    for n in prange(mass.shape[0]):
        m = mass[n]
        for i in range(3):
            vm = 0.5 * (v[n, i] + v_old[n, i])
            ke += 0.5 * m * vm * vm
    return ke


@njit(parallel=True, cache=True)
def _dot(a, b):
    """sum(a * b) of two (nn, 3) arrays."""
    s = 0.0
    for n in prange(a.shape[0]):
        s += a[n, 0] * b[n, 0] + a[n, 1] * b[n, 1] + a[n, 2] * b[n, 2]
    return s


@njit(parallel=True, cache=True)
def _move(x, v, dt, dx_prev):
    """x <- x + dt v, keeping the increment in dx_prev (nn, 3)."""
    for n in prange(x.shape[0]):
        for i in range(3):
            d = dt * v[n, i]
            dx_prev[n, i] = d
            x[n, i] += d


@njit(parallel=True, cache=True)
def _rayleigh(mass, f_int, f_int_prev, dx_prev):
    """Rayleigh quotient terms (dx . df_int, dx . M dx) of the last increment."""
    num = 0.0
    den = 0.0
    for n in prange(mass.shape[0]):
        for i in range(3):
            d = dx_prev[n, i]
            num += d * (f_int[n, i] - f_int_prev[n, i])
            den += mass[n] * d * d
    return num, den


@njit(parallel=True, cache=True)
def _external_nodal(f_nodal, lam, f_int, f_int_prev, f_ext):
    """f_ext <- lam f_nodal; f_int_prev <- f_int."""
    for n in prange(f_ext.shape[0]):
        for i in range(3):
            f_ext[n, i] = f_nodal[n, i] * lam
            f_int_prev[n, i] = f_int[n, i]


@njit(cache=True, nogil=True)  # the node's executor runs while a worker steps
def advance(X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, elem_mass, node_ptr,
            node_elem, node_local, facets, facet_elem, facet_p, f_nodal, load_t, load_v,
            bc_dofs, bc_vals, bc_t, bc_v, contact_nodes, body_ptr, plane_p, plane_n, body_v,
            body_ref, k_pen, mu, v_eps, cpt_elem, cpt_n, cpt_cap, cpt_law, cpt_k, cpt_node_k,
            cpt_per_elem, plane_cuts, breach_centres, centroid, volume, breach_radius, params,
            fail_stress,
            damping, adaptive_dr, dt_max, dt_fixed, safety,
            x, v, v_old, mass, alive, node_nalive, fe, f_int, f_int_prev, dx_prev, f_ext, react,
            e_int, e_strain, sig_vm, dt_e, frames, eps_f, dmg, eps0, cpt_cut, cpt_gmax,
            elem_ncut, body_wrench, body_impulse, en, clock,
            t_end, max_steps, hold_time):
    """Advance the state to time t_end (s) or max_steps steps.

    Model arrays are read-only; state arrays (x .. clock) are updated in place. dt_fixed > 0 asks
    for a fixed step, which must stay below the stable one; otherwise
    dt = min(dt_max, safety * dt_crit). Returns (status, info): status OK, INVERTED (info = element),
    DT_ABOVE_STABLE, NONFINITE or MAX_STEPS. Loads and prescribed displacements are evaluated
    at min(t, hold_time): a quasi-static solve holds them while the clock runs on.
    body_impulse (nb, 6) accumulates body_wrench * dt (N s, N m s): the wrench's time integral,
    from which a caller takes the mean wrench over an interval (what a sampled load cell reads).
    """
    nb = bc_dofs.shape[0]
    steps = 0
    # with embedded points the points carry the failure criterion (cut at the edges)
    bulk_fail = np.inf if cpt_elem.shape[0] > 0 else fail_stress
    while clock[CK_T] < t_end * (1.0 - 1e-12) - 1e-15:
        if steps >= max_steps:
            return MAX_STEPS, steps
        dt_prev = clock[CK_DT]
        dt_crit, n_inv, first_inv, e_hg = element_forces(
            x, X, v, dt_prev, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, alive, params,
            fe, e_int, e_strain, sig_vm, dt_e, frames, bulk_fail, eps_f, dmg, eps0)
        if n_inv > 0:
            return INVERTED, first_inv
        delete_failed(v, conn, elem_mass, dmg, alive, node_nalive, mass, fe, e_int, en)
        t = clock[CK_T]
        lam = interp(min(t, hold_time), load_t, load_v)
        w_ext_old = _dot(f_ext, dx_prev)
        _external_nodal(f_nodal, lam, f_int, f_int_prev, f_ext)
        gather_nodal(fe, node_ptr, node_elem, node_local, f_int)
        add_follower_pressure(x, facets, facet_elem, facet_p, lam, alive, f_ext)
        dt_contact = add_rigid_contact(x, v, mass, t, contact_nodes, body_ptr, plane_p, plane_n,
                                       body_v, body_ref, k_pen, mu, v_eps, f_ext, body_wrench)
        if cpt_elem.shape[0] > 0:
            check_breach(sig_vm, breach_centres, centroid, volume, breach_radius, fail_stress,
                         clock)
            dt_contact = min(dt_contact, add_embedded_contact(
                x, v, mass, t, conn, alive, dmg, cpt_elem, cpt_n, cpt_cap, cpt_law, cpt_k,
                cpt_node_k, cpt_per_elem, body_ptr, plane_p, plane_n, plane_cuts,
                body_v, body_ref, mu, v_eps, cpt_cut, cpt_gmax, elem_ncut, clock, f_ext,
                body_wrench))
        if dt_contact < np.inf:  # springs in series with the elements: add the frequencies
            dt_crit = 1.0 / math.sqrt(1.0 / dt_crit ** 2 + 1.0 / dt_contact ** 2)
        # trapezoidal external work over the last step, like the element work in e_int
        en[EN_EXT] += 0.5 * (w_ext_old + _dot(f_ext, dx_prev))
        # time step
        clock[CK_DTCRIT] = dt_crit
        if dt_fixed > 0.0:
            if dt_fixed > dt_crit:
                return DT_ABOVE_STABLE, steps
            dt = dt_fixed
        else:
            dt = min(dt_max, safety * dt_crit)
        if t + dt > t_end:
            dt = max(t_end - t, 1e-3 * dt)
        dt_avg = dt if dt_prev == 0.0 else 0.5 * (dt + dt_prev)
        for b in range(body_wrench.shape[0]):
            for c in range(6):
                body_impulse[b, c] += body_wrench[b, c] * dt
        # damping: fixed alpha, or adaptive dynamic relaxation (Underwood)
        alpha = damping
        if adaptive_dr:
            num, den = _rayleigh(mass, f_int, f_int_prev, dx_prev)
            if den > 0.0 and num > 0.0:
                alpha = min(2.0 * math.sqrt(num / den), 1.9 / dt)
            else:
                alpha = clock[CK_ALPHA]
        clock[CK_ALPHA] = alpha
        pdamp = _update_velocity(mass, f_ext, f_int, v, v_old, dt_avg, alpha)
        # prescribed dofs: velocity that lands exactly on the target at t + dt; reaction force
        amp = interp(min(t + dt, hold_time), bc_t, bc_v)
        for j in range(nb):
            k = bc_dofs[j] // 3
            i = bc_dofs[j] % 3
            vn = (X[k, i] + bc_vals[j] * amp - x[k, i]) / dt
            vo = v_old[k, i]
            vfree = v[k, i]
            v[k, i] = vn
            m = mass[k]
            r = m * (vn - vo) / dt_avg + alpha * m * 0.5 * (vn + vo) - (f_ext[k, i] - f_int[k, i])
            en[EN_EXT] += 0.5 * (react[j] + r) * dx_prev[k, i]
            react[j] = r
            pdamp += 0.25 * alpha * m * ((vn + vo) ** 2 - (vfree + vo) ** 2)
        ke = _kinetic(mass, v, v_old)
        en[EN_KIN] = ke
        en[EN_DAMP] += pdamp * dt_avg
        en[EN_HG] = e_hg
        _move(x, v, dt, dx_prev)
        clock[CK_T] = t + dt
        clock[CK_DT] = dt
        clock[CK_STEPS] += 1
        steps += 1
        if not (math.isfinite(ke) and math.isfinite(dt_crit)):
            return NONFINITE, steps
    return OK, steps
