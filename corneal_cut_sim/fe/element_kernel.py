"""The element kernel: internal forces, energies, von Mises stress, damage and the critical step
of every live element (shapes as in :mod:`kernels`).

One-point elements (nq == 1, with Flanagan-Belytschko hourglass control) run vectorised: blocks
of ``lanes.LANES`` consecutive elements, each stage a short loop over the block's lanes that LLVM
widens into SIMD code. Node data are gathered into a block-local structure-of-arrays scratch
on the stack (deformation gradient, hourglass modes, the warm-start frame: scalar loads, which
beat SIMD gathers on this hardware), C is rotated into that frame, the Jacobi sweeps run on
the whole block until every lane has converged, the material
(:func:`material.principal_response`, branch-free with the polynomial exp and log of
:mod:`lanes`) and the forces follow lane by lane, and the block's results are scattered back
to the element arrays. A block's results depend on its elements only, so any thread partition
gives the same bits. Full integration (nq == 8) runs element by element through
:func:`material.hencky_stress`, the same material.
"""
import math

import numpy as np
from numba import carray, njit, prange

from corneal_cut_sim.fe.eig3 import MAX_SWEEPS, converged, rotated, sweep
from corneal_cut_sim.fe.lanes import FASTMATH, LANES, scalar_index, stack_f64, stack_i64
from corneal_cut_sim.fe.material import P_FAIL, hencky_stress, principal_response, \
    right_cauchy_green

# rows of the block scratch (rows, LANES)
_F = 0        # 9: deformation gradient, row-major
_Q = 9        # 12: hourglass modes q_mi = sum_a gamma_ma u_ai, (m, i) row-major
_WOLD = 21    # work of the old forces on the current velocities
_B = 22       # 6: C in the frame V: b00, b11, b22, b01, b02, b12
_V = 28       # 9: the frame V, columns (v00, v10, v20, v01, v11, v21, v02, v12, v22)
_OK = 37      # 1.0 where the element is live and det F > 0
_DET = 38     # det F
_P = 39       # 9: first Piola-Kirchhoff stress times the quadrature weight, row-major
_EN = 48      # stored energy W V
_SVM = 49     # von Mises Cauchy stress (undamaged)
_GT = 50      # tangent shear modulus
_MW = 51      # P-wave modulus
_EVM = 52     # von Mises Hencky strain
_LAM = 53     # smallest principal stretch, at most 1
_KEEP = 54    # 1 - damage
_FE = 55      # 24: element forces (a, i) row-major
_ALIVE = 79   # 1.0 where the element is live
_WQ = 80      # quadrature weight times det J
_HG = 81      # hourglass stiffness over the tangent shear modulus
_RHO = 82     # density
_H = 83       # stable-step length
_DMG = 84     # damage before this step
_EPS0 = 85    # failure onset strain (< 0: none)
_EHG = 86     # hourglass energy
_DT = 87      # critical step
_NROWS = 88
# frames[e, 0] (row-major) in the order of the _V rows (columns of V)
_FRAME_ORDER = (0, 3, 6, 1, 4, 7, 2, 5, 8)
_NSCRATCH = _NROWS * LANES


@njit(cache=True, inline="always")
def _damage(e, svm, emax, fail_stress, eps_f, eps0, dmg):
    """Failure (Eq. 4) of element e at the undamaged von Mises stress svm (Pa) and von Mises
    strain emax: onset (eps0[e]) at svm >= fail_stress, then the damage dmg[e] (never
    decreasing) of linear softening over eps_f[e]. Returns 1 - dmg[e]."""
    if eps0[e] < 0.0 and svm >= fail_stress:
        eps0[e] = emax
    if eps0[e] >= 0.0:
        d = 1.0
        if eps_f[e] > 0.0 and emax - eps0[e] < eps_f[e]:
            # linear softening of the equivalent stress: A (1 - (eps - eps0) / eps_f)
            target = fail_stress * (1.0 - (emax - eps0[e]) / eps_f[e])
            d = 1.0 - target / svm if svm > target else 0.0
        dmg[e] = max(dmg[e], d)
    return 1.0 - dmg[e]


@njit(cache=True, inline="always")
def _critical_step(mmax, lmin, rho, h):
    """Critical step (s) of an element of length h (m), density rho, P-wave modulus mmax (Pa),
    smallest stretch lmin."""
    return h * lmin / math.sqrt(max(mmax, 1e-300) / rho)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _block(e0, X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, params, eps_f, fail_stress,
           x, v, dt_prev, alive, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0):
    """The one-point elements e0 .. e0 + LANES - 1 (those below ne). Returns (dt_min,
    inverted, first inverted, hourglass energy) of the block."""
    ne = conn.shape[0]
    s = carray(stack_f64(_NSCRATCH), (_NROWS, LANES))
    idx = carray(stack_i64(LANES), (LANES,))
    for l in range(LANES):  # lanes past the end repeat the last element; nothing is stored
        idx[l] = min(e0 + l, ne - 1)
    # gather, element by element (scalar loads beat SIMD gathers here): F = sum_a x_a dN_a/dX,
    # hourglass modes of u = x - X, work of the old forces, the warm-start frame
    for l in range(LANES):
        e = scalar_index(idx[l])
        f00 = f01 = f02 = f10 = f11 = f12 = f20 = f21 = f22 = 0.0
        q00 = q01 = q02 = q10 = q11 = q12 = q20 = q21 = q22 = q30 = q31 = q32 = 0.0
        wold = 0.0
        for a in range(8):
            n = conn[e, a]
            x0, x1, x2 = x[n, 0], x[n, 1], x[n, 2]
            g0, g1, g2 = dndx[e, 0, a, 0], dndx[e, 0, a, 1], dndx[e, 0, a, 2]
            f00 += x0 * g0
            f01 += x0 * g1
            f02 += x0 * g2
            f10 += x1 * g0
            f11 += x1 * g1
            f12 += x1 * g2
            f20 += x2 * g0
            f21 += x2 * g1
            f22 += x2 * g2
            u0, u1, u2 = x0 - X[n, 0], x1 - X[n, 1], x2 - X[n, 2]
            h0, h1, h2, h3 = gamma[e, 0, a], gamma[e, 1, a], gamma[e, 2, a], gamma[e, 3, a]
            q00 += h0 * u0
            q01 += h0 * u1
            q02 += h0 * u2
            q10 += h1 * u0
            q11 += h1 * u1
            q12 += h1 * u2
            q20 += h2 * u0
            q21 += h2 * u1
            q22 += h2 * u2
            q30 += h3 * u0
            q31 += h3 * u1
            q32 += h3 * u2
            wold += fe[e, a, 0] * v[n, 0] + fe[e, a, 1] * v[n, 1] + fe[e, a, 2] * v[n, 2]
        s[_F, l], s[_F + 1, l], s[_F + 2, l] = f00, f01, f02
        s[_F + 3, l], s[_F + 4, l], s[_F + 5, l] = f10, f11, f12
        s[_F + 6, l], s[_F + 7, l], s[_F + 8, l] = f20, f21, f22
        s[_Q, l], s[_Q + 1, l], s[_Q + 2, l] = q00, q01, q02
        s[_Q + 3, l], s[_Q + 4, l], s[_Q + 5, l] = q10, q11, q12
        s[_Q + 6, l], s[_Q + 7, l], s[_Q + 8, l] = q20, q21, q22
        s[_Q + 9, l], s[_Q + 10, l], s[_Q + 11, l] = q30, q31, q32
        s[_WOLD, l] = wold
        for k in range(9):
            s[_V + k, l] = frames[e, 0, _FRAME_ORDER[k]]
        s[_ALIVE, l] = 1.0 if alive[e] != 0 else 0.0
        s[_WQ, l] = wdet[e, 0]
        s[_HG, l] = hg_scale[e]
        s[_RHO, l] = rho_e[e]
        s[_H, l] = char_len[e]
        s[_DMG, l] = dmg[e]
        s[_EPS0, l] = eps0[e]
    # C, rotated into the warm-start frame (identity C where the element is dead or inverted)
    for l in range(LANES):
        det, c00, c11, c22, c01, c02, c12 = right_cauchy_green(
            s[_F, l], s[_F + 1, l], s[_F + 2, l], s[_F + 3, l], s[_F + 4, l], s[_F + 5, l],
            s[_F + 6, l], s[_F + 7, l], s[_F + 8, l])
        ok = (det > 0.0) & (s[_ALIVE, l] != 0.0)
        s[_OK, l] = 1.0 if ok else 0.0
        s[_DET, l] = det if ok else 1.0
        c00 = c00 if ok else 1.0
        c11 = c11 if ok else 1.0
        c22 = c22 if ok else 1.0
        c01 = c01 if ok else 0.0
        c02 = c02 if ok else 0.0
        c12 = c12 if ok else 0.0
        v00, v10, v20 = s[_V, l], s[_V + 1, l], s[_V + 2, l]
        v01, v11, v21 = s[_V + 3, l], s[_V + 4, l], s[_V + 5, l]
        v02, v12, v22 = s[_V + 6, l], s[_V + 7, l], s[_V + 8, l]
        b00, b11, b22, b01, b02, b12 = rotated(c00, c01, c02, c11, c12, c22, v00, v10, v20, v01,
                                               v11, v21, v02, v12, v22)
        s[_B, l], s[_B + 1, l], s[_B + 2, l] = b00, b11, b22
        s[_B + 3, l], s[_B + 4, l], s[_B + 5, l] = b01, b02, b12
    # Jacobi sweeps on the whole block until every lane has converged
    for _ in range(MAX_SWEEPS):
        n_conv = 0
        for l in range(LANES):
            n_conv += converged(s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_B + 3, l],
                                s[_B + 4, l], s[_B + 5, l])
        if n_conv == LANES:
            break
        for l in range(LANES):
            (s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_B + 3, l], s[_B + 4, l], s[_B + 5, l],
             s[_V, l], s[_V + 1, l], s[_V + 2, l], s[_V + 3, l], s[_V + 4, l], s[_V + 5, l],
             s[_V + 6, l], s[_V + 7, l], s[_V + 8, l]) = sweep(
                s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_B + 3, l], s[_B + 4, l], s[_B + 5, l],
                s[_V, l], s[_V + 1, l], s[_V + 2, l], s[_V + 3, l], s[_V + 4, l], s[_V + 5, l],
                s[_V + 6, l], s[_V + 7, l], s[_V + 8, l])
    # the material, and P = F S times the weight
    for l in range(LANES):
        ok = s[_OK, l]
        S00, S11, S22, S01, S02, S12, w, svq, gt, mw, lam, evq = principal_response(
            s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_V, l], s[_V + 1, l], s[_V + 2, l],
            s[_V + 3, l], s[_V + 4, l], s[_V + 5, l], s[_V + 6, l], s[_V + 7, l],
            s[_V + 8, l], s[_DET, l], params)
        wq = s[_WQ, l] * ok
        f00, f01, f02 = s[_F, l], s[_F + 1, l], s[_F + 2, l]
        f10, f11, f12 = s[_F + 3, l], s[_F + 4, l], s[_F + 5, l]
        f20, f21, f22 = s[_F + 6, l], s[_F + 7, l], s[_F + 8, l]
        s[_P + 0, l] = (f00 * S00 + f01 * S01 + f02 * S02) * wq
        s[_P + 1, l] = (f00 * S01 + f01 * S11 + f02 * S12) * wq
        s[_P + 2, l] = (f00 * S02 + f01 * S12 + f02 * S22) * wq
        s[_P + 3, l] = (f10 * S00 + f11 * S01 + f12 * S02) * wq
        s[_P + 4, l] = (f10 * S01 + f11 * S11 + f12 * S12) * wq
        s[_P + 5, l] = (f10 * S02 + f11 * S12 + f12 * S22) * wq
        s[_P + 6, l] = (f20 * S00 + f21 * S01 + f22 * S02) * wq
        s[_P + 7, l] = (f20 * S01 + f21 * S11 + f22 * S12) * wq
        s[_P + 8, l] = (f20 * S02 + f21 * S12 + f22 * S22) * wq
        s[_EN, l] = w * wq
        s[_SVM, l] = svq * ok
        s[_GT, l] = gt * ok
        s[_MW, l] = mw * ok
        s[_EVM, l] = evq * ok
        s[_LAM, l] = min(lam * ok, 1.0)
    # failure and damage: 1 - damage, element by element only where a lane is inverted, has
    # failed or reaches the failure stress
    n_hard = 0
    for l in range(LANES):
        live = s[_ALIVE, l] != 0.0
        s[_KEEP, l] = (1.0 - s[_DMG, l]) if live else 0.0
        n_hard += ((s[_EPS0, l] >= 0.0) | (s[_SVM, l] >= fail_stress)
                   | ((s[_OK, l] == 0.0) & live))
    n_inv = 0
    first_inv = ne
    if n_hard > 0:
        for l in range(LANES):
            e = e0 + l
            if e < ne and alive[e] != 0:
                if s[_OK, l] == 0.0:
                    n_inv += 1
                    first_inv = min(first_inv, e)
                s[_KEEP, l] = _damage(e, s[_SVM, l], s[_EVM, l], fail_stress, eps_f, eps0, dmg)
    # the damage applied: hourglass and stored energy, stress, the critical step
    for l in range(LANES):
        keep = s[_KEEP, l]
        q2 = 0.0
        for r in range(12):
            q2 += s[_Q + r, l] * s[_Q + r, l]
        ehg = 0.5 * s[_HG, l] * s[_GT, l] * q2
        s[_EHG, l] = ehg
        s[_EN, l] = (s[_EN, l] + ehg) * keep
        s[_SVM, l] = s[_SVM, l] * keep
        s[_DT, l] = _critical_step(s[_MW, l] * keep, s[_LAM, l], s[_RHO, l], s[_H, l])
    # forces: fe_a = (P dN_a/dX + k sum_m gamma_ma q_m) (1 - damage), k = hg_scale G_tangent
    for a in range(8):
        for l in range(LANES):
            e = idx[l]
            keep = s[_KEEP, l]
            k = s[_HG, l] * s[_GT, l]
            g0, g1, g2 = dndx[e, 0, a, 0], dndx[e, 0, a, 1], dndx[e, 0, a, 2]
            h0, h1, h2, h3 = gamma[e, 0, a], gamma[e, 1, a], gamma[e, 2, a], gamma[e, 3, a]
            for i in range(3):
                hq = (h0 * s[_Q + i, l] + h1 * s[_Q + 3 + i, l] + h2 * s[_Q + 6 + i, l]
                      + h3 * s[_Q + 9 + i, l])
                s[_FE + 3 * a + i, l] = keep * (s[_P + 3 * i, l] * g0 + s[_P + 3 * i + 1, l] * g1
                                                + s[_P + 3 * i + 2, l] * g2 + k * hq)
    # scatter back: forces, frames, energies, stress, the critical step
    dt_min = np.inf
    e_hg = 0.0
    for l in range(LANES):
        e = e0 + l
        if e >= ne:
            break
        if alive[e] == 0:
            dt_e[e] = np.inf
            continue
        if s[_OK, l] != 0.0:
            frames[e, 0, 0], frames[e, 0, 3], frames[e, 0, 6] = s[_V, l], s[_V + 1, l], s[_V + 2, l]
            frames[e, 0, 1], frames[e, 0, 4], frames[e, 0, 7] = (s[_V + 3, l], s[_V + 4, l],
                                                                 s[_V + 5, l])
            frames[e, 0, 2], frames[e, 0, 5], frames[e, 0, 8] = (s[_V + 6, l], s[_V + 7, l],
                                                                 s[_V + 8, l])
        work_new = 0.0
        for a in range(8):
            n = conn[e, a]
            f0, f1, f2 = s[_FE + 3 * a, l], s[_FE + 3 * a + 1, l], s[_FE + 3 * a + 2, l]
            fe[e, a, 0] = f0
            fe[e, a, 1] = f1
            fe[e, a, 2] = f2
            work_new += f0 * v[n, 0] + f1 * v[n, 1] + f2 * v[n, 2]
        e_hg += s[_EHG, l]
        e_int[e] += 0.5 * dt_prev * (s[_WOLD, l] + work_new)
        e_strain[e] = s[_EN, l]
        sig_vm[e] = s[_SVM, l]
        dt_e[e] = s[_DT, l]
        dt_min = min(dt_min, s[_DT, l])
    return dt_min, n_inv, first_inv, e_hg


@njit(parallel=True, cache=True)
def _forces_one_point(X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, params, eps_f,
                      fail_stress, x, v, dt_prev, alive, fe, frames, e_int, e_strain, sig_vm,
                      dt_e, dmg, eps0):
    """nq == 1: the blocks of LANES elements in parallel."""
    ne = conn.shape[0]
    dt_min = np.inf
    n_inv = 0
    first_inv = ne
    e_hg = 0.0
    for b in prange((ne + LANES - 1) // LANES):
        dtb, nib, fib, ehb = _block(b * LANES, X, conn, dndx, wdet, gamma, hg_scale, char_len,
                                    rho_e, params, eps_f, fail_stress, x, v, dt_prev, alive, fe,
                                    frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0)
        dt_min = min(dt_min, dtb)
        n_inv += nib
        first_inv = min(first_inv, fib)
        e_hg += ehb
    return dt_min, n_inv, first_inv, e_hg


@njit(parallel=True, cache=True)
def _forces_full(conn, dndx, wdet, char_len, rho_e, eps_f, fail_stress,
                 x, v, dt_prev, alive, params, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg,
                 eps0):
    """nq > 1 (no hourglass control): element by element."""
    ne = conn.shape[0]
    nq = dndx.shape[1]
    dt_min = np.inf
    n_inv = 0
    first_inv = ne
    for e in prange(ne):
        if alive[e] == 0:
            dt_e[e] = np.inf
            continue
        work_old = 0.0
        for a in range(8):
            n = conn[e, a]
            work_old += fe[e, a, 0] * v[n, 0] + fe[e, a, 1] * v[n, 1] + fe[e, a, 2] * v[n, 2]
            fe[e, a, 0] = 0.0
            fe[e, a, 1] = 0.0
            fe[e, a, 2] = 0.0
        energy = 0.0
        svm = 0.0
        mmax = 0.0
        emax = 0.0
        lmin = 1.0
        bad = False
        for q in range(nq):
            f00 = f01 = f02 = f10 = f11 = f12 = f20 = f21 = f22 = 0.0
            for a in range(8):
                n = conn[e, a]
                g0, g1, g2 = dndx[e, q, a, 0], dndx[e, q, a, 1], dndx[e, q, a, 2]
                x0, x1, x2 = x[n, 0], x[n, 1], x[n, 2]
                f00 += x0 * g0
                f01 += x0 * g1
                f02 += x0 * g2
                f10 += x1 * g0
                f11 += x1 * g1
                f12 += x1 * g2
                f20 += x2 * g0
                f21 += x2 * g1
                f22 += x2 * g2
            s00, s11, s22, s01, s02, s12, w, svq, gt, mw, det, lam, evq = hencky_stress(
                f00, f01, f02, f10, f11, f12, f20, f21, f22, params, frames[e, q])
            if det <= 0.0:
                bad = True
            wq = wdet[e, q]
            energy += w * wq
            svm = max(svm, svq)
            mmax = max(mmax, mw)
            emax = max(emax, evq)
            lmin = min(lmin, lam)
            # P = F S, then fe_a = wq * P dN_a/dX
            p00 = (f00 * s00 + f01 * s01 + f02 * s02) * wq
            p01 = (f00 * s01 + f01 * s11 + f02 * s12) * wq
            p02 = (f00 * s02 + f01 * s12 + f02 * s22) * wq
            p10 = (f10 * s00 + f11 * s01 + f12 * s02) * wq
            p11 = (f10 * s01 + f11 * s11 + f12 * s12) * wq
            p12 = (f10 * s02 + f11 * s12 + f12 * s22) * wq
            p20 = (f20 * s00 + f21 * s01 + f22 * s02) * wq
            p21 = (f20 * s01 + f21 * s11 + f22 * s12) * wq
            p22 = (f20 * s02 + f21 * s12 + f22 * s22) * wq
            for a in range(8):
                g0, g1, g2 = dndx[e, q, a, 0], dndx[e, q, a, 1], dndx[e, q, a, 2]
                fe[e, a, 0] += p00 * g0 + p01 * g1 + p02 * g2
                fe[e, a, 1] += p10 * g0 + p11 * g1 + p12 * g2
                fe[e, a, 2] += p20 * g0 + p21 * g1 + p22 * g2
        if bad:
            n_inv += 1
            first_inv = min(first_inv, e)
        keep = _damage(e, svm, emax, fail_stress, eps_f, eps0, dmg)
        work_new = 0.0
        for a in range(8):
            n = conn[e, a]
            for i in range(3):
                fe[e, a, i] *= keep
            work_new += fe[e, a, 0] * v[n, 0] + fe[e, a, 1] * v[n, 1] + fe[e, a, 2] * v[n, 2]
        e_int[e] += 0.5 * dt_prev * (work_old + work_new)
        e_strain[e] = energy * keep
        sig_vm[e] = svm * keep
        dte = _critical_step(mmax * keep, lmin, rho_e[e], char_len[e])
        dt_e[e] = dte
        dt_min = min(dt_min, dte)
    return dt_min, n_inv, first_inv, 0.0


@njit(cache=True)
def element_forces(X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, params, eps_f,
                   elem_failure,
                   x, v, dt_prev, alive,
                   fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0):
    """Internal force of every live element into fe; energies, von Mises stress, stable step.

    Updates e_int (ne,) by the trapezoidal work of the element forces over the last step
    (displacement v * dt_prev), e_strain (ne,) to the stored energy W V + hourglass energy,
    sig_vm (ne,) to the largest von Mises Cauchy stress over quadrature points and dt_e (ne,) to
    the element's critical step. frames (ne, nq, 9) holds the principal directions of C of the
    last evaluation, the eigen-solver's warm start (identity initially). Failure (only if
    elem_failure, else the elements never fail): once the undamaged von Mises stress reaches
    A = params[P_FAIL], the onset strain goes to eps0 (ne,) (< 0: no onset yet) and the
    damage dmg (ne,), never decreasing, is set so that the equivalent
    stress softens linearly, (1 - dmg) sig_vm = A (1 - (eps_vm - eps0) / eps_f), reaching 1 at
    eps0 + eps_f (dissipation A eps_f / 2 per unit volume); forces, stored energy, sig_vm and
    the stable-step modulus are scaled by (1 - dmg). eps_f[e] = 0 gives dmg = 1 at onset.
    With one quadrature point (nq == 1), Flanagan-Belytschko hourglass forces of stiffness
    hg_scale times the tangent shear modulus act on the displacement x - X.
    Returns (dt_min, n_inverted, first_inverted, hourglass energy).
    """
    fail_stress = params[P_FAIL] if elem_failure else np.inf
    if dndx.shape[1] == 1:
        return _forces_one_point(X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, params,
                                 eps_f, fail_stress, x, v, dt_prev, alive, fe, frames, e_int,
                                 e_strain, sig_vm, dt_e, dmg, eps0)
    return _forces_full(conn, dndx, wdet, char_len, rho_e, eps_f, fail_stress, x, v, dt_prev,
                        alive, params, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0)
