"""The element kernel: internal forces, energies, von Mises stress, damage and the critical step
of every live element (shapes as in :mod:`kernels`).

One-point elements (nq == 1, with Flanagan-Belytschko hourglass control) run vectorised: blocks
of ``lanes.LANES`` consecutive elements, each stage a short loop over the block's lanes that LLVM
widens into SIMD code (node loops inside it written out: LLVM widens innermost loops only). The
elements' constants come by blocks, lane by lane (:func:`block_constants`, the model's
``elem_blocks``): dN/dX, and hx_m = h_m . X from which the hourglass vectors follow. The node
displacements and the warm-start frame are gathered into a block-local structure-of-arrays
scratch on the stack (scalar loads, which beat SIMD gathers on this hardware); F = I + grad u,
the hourglass modes and C rotated into the frame follow lane by lane, the Jacobi sweeps run on
the whole block until every lane has converged, then the material
(:func:`material.principal_response`, branch-free with the polynomial exp and log of
:mod:`lanes`) and the forces, and the block's results are scattered back to the element arrays
with the work of the old and new forces. The blocks run as ``_RUNS`` runs in parallel, each run
one call (numba counts the references of a call's arrays: atomics shared by the threads). A
block's results depend on its elements only and the runs' hourglass energies add in run order,
so any thread partition gives the same bits. No fast-math flags; the multiply-adds are explicit
FMAs (see :mod:`lanes`). Full
integration (nq == 8) runs element by element through :func:`material.hencky_stress`, the same
material.
"""
import math

import numba
import numpy as np
from numba import carray, njit, prange

from corneal_cut_sim.fe.eig3 import MAX_SWEEPS, converged, rotated, sweep
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import HOURGLASS_BASE, deformation_gradient
from corneal_cut_sim.fe.lanes import LANES, dot3, fma, row_f64, scalar_index, stack_f64
from corneal_cut_sim.fe.material import P_FAIL, hencky_stress, principal_response, \
    right_cauchy_green

# A cached function compiled against a cached parallel kernel (the stepper's advance) lacks
# numba's hook that starts the threading layer when it is loaded: started here, a process that
# loads it first would otherwise call a null scheduler.
numba.get_num_threads()

# rows of the block constants (n_blocks, _NK, LANES), see block_constants
_KG = 0       # 24: dN_a/dX_j at 3 a + j
_KC = 24      # 12: hx_mj = sum_a h_ma X_aj at 3 m + j (h the hourglass base vectors)
_KW = 36      # quadrature weight times det J
_KHG = 37     # hourglass stiffness over the tangent shear modulus
_KHS = 38     # stable-step length times sqrt(density)
_NK = 39
# rows of the block scratch (rows, LANES)
_U = 0        # 24: node displacements u_ai = x_ai - X_ai at 3 a + i
_V = 24       # 9: the frame V (row-major, as frames[e, 0]), columns the principal directions
_F = 33       # 9: deformation gradient, row-major
_Q = 42       # 12: hourglass modes q_mi = sum_a gamma_ma u_ai at 3 m + i
_B = 54       # 6: C in the frame V: b00, b11, b22, b01, b02, b12
_OK = 60      # 1.0 where the element is live and det F > 0
_DET = 61     # det F
_P = 62       # 9: first Piola-Kirchhoff stress times the quadrature weight, row-major
_EN = 71      # stored energy W V
_SVM = 72     # von Mises Cauchy stress (undamaged)
_GT = 73      # tangent shear modulus
_MW = 74      # P-wave modulus
_EVM = 75     # von Mises Hencky strain
_WMIN = 76    # smallest eigenvalue of C
_KEEP = 77    # 1 - damage
_FE = 78      # 24: element forces at 3 a + i
_ALIVE = 102  # 1.0 where the element is live
_DMG = 103    # damage before this step
_EPS0 = 104   # failure onset strain (< 0: none)
_EHG = 105    # hourglass energy
_DT = 106     # critical step
_NROWS = 107
_NSCRATCH = _NROWS * LANES
#: the hourglass base vectors h_ma by node: (h_0a, h_1a, h_2a, h_3a) for a = 0..7
_HB = tuple(tuple(float(v) for v in col) for col in HOURGLASS_BASE.T)


def block_constants(X, conn, dndx, gamma, wdet, hg_scale, char_len, rho_e):
    """The one-point elements' constants as the vectorised kernel reads them: (n_blocks, _NK,
    LANES), block b holding elements b LANES .. b LANES + LANES - 1 lane by lane (lanes past
    the last element repeat it). Rows: dN/dX (ne, 1, 8, 3) at 3 a + j; hx_mj = sum_a h_ma X_aj
    at 3 m + j, h the hourglass base vectors (4, 8) (X (nn, 3) the reference nodes, conn
    (ne, 8)), from which the kernel forms the hourglass vectors gamma (ne, 4, 8) = (h - hx
    dN/dX^T) / 8 (checked here); wdet (ne, 1); hg_scale (ne,); char_len sqrt(rho_e) (ne,)
    (m sqrt(kg/m^3))."""
    ne = dndx.shape[0]
    nb = -(-ne // LANES)
    idx = np.minimum(np.arange(nb * LANES), max(ne - 1, 0))
    k = np.zeros((nb * LANES, _NK))
    if ne:
        g = dndx[:, 0]
        hx = np.einsum("ma,eaj->emj", HOURGLASS_BASE, X[conn])
        if dndx.shape[1] == 1:
            rebuilt = 0.125 * (HOURGLASS_BASE[None] - np.einsum("emj,eaj->ema", hx, g))
            if not np.allclose(rebuilt, gamma, rtol=0.0, atol=1e-12 * np.abs(gamma).max()):
                raise FEInputError("gamma must be the hourglass vectors of hex8.hourglass_vectors")
        k[:, _KG:_KG + 24] = g[idx].reshape(-1, 24)
        k[:, _KC:_KC + 12] = hx[idx].reshape(-1, 12)
        k[:, _KW] = wdet[idx, 0]
        k[:, _KHG] = hg_scale[idx]
        k[:, _KHS] = char_len[idx] * np.sqrt(rho_e[idx])
    return np.ascontiguousarray(k.reshape(nb, LANES, _NK).transpose(0, 2, 1))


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


@njit(cache=True, inline="always", error_model="numpy")
def _critical_step(mw, wmin, hs):
    """Critical step (s) of an element of P-wave modulus mw (Pa), smallest eigenvalue wmin of
    C and hs = length (m) times sqrt(density): h min(1, sqrt(wmin)) / sqrt(mw / rho)."""
    return hs * math.sqrt(min(wmin, 1.0) / max(mw, 1e-300))


_ZERO9 = (0.0,) * 9
_ZERO12 = (0.0,) * 12


@njit(cache=True, inline="always")
def _node_sums(a, l, s, kb, hb, d, hu):
    """Node a's terms, in lane l of the block scratch s and constants kb (hb its hourglass base
    values h_ma), of the displacement gradient d (9,) (sum_a u_ai dN_a/dX_j, row-major) and
    of the sums hu (12,) (sum_a h_ma u_ai at 3 m + i), added to d and hu."""
    u0, u1, u2 = s[_U + 3 * a, l], s[_U + 3 * a + 1, l], s[_U + 3 * a + 2, l]
    g0, g1, g2 = kb[_KG + 3 * a, l], kb[_KG + 3 * a + 1, l], kb[_KG + 3 * a + 2, l]
    h0, h1, h2, h3 = hb
    return ((fma(u0, g0, d[0]), fma(u0, g1, d[1]), fma(u0, g2, d[2]), fma(u1, g0, d[3]),
             fma(u1, g1, d[4]), fma(u1, g2, d[5]), fma(u2, g0, d[6]), fma(u2, g1, d[7]),
             fma(u2, g2, d[8])),
            (hu[0] + h0 * u0, hu[1] + h0 * u1, hu[2] + h0 * u2, hu[3] + h1 * u0,
             hu[4] + h1 * u1, hu[5] + h1 * u2, hu[6] + h2 * u0, hu[7] + h2 * u1,
             hu[8] + h2 * u2, hu[9] + h3 * u0, hu[10] + h3 * u1, hu[11] + h3 * u2))


@njit(cache=True, inline="always")
def _node_force(a, l, s, kb, hb, p, r):
    """The force on node a, sum_j p_ij dN_a/dX_j + sum_m h_ma r_mi, into lane l of the block
    scratch s (kb the block constants, hb node a's hourglass base values, p (9,) row-major,
    r (12,) at 3 m + i)."""
    g0, g1, g2 = kb[_KG + 3 * a, l], kb[_KG + 3 * a + 1, l], kb[_KG + 3 * a + 2, l]
    h0, h1, h2, h3 = hb
    s[_FE + 3 * a, l] = fma(p[0], g0, fma(p[1], g1, fma(
        p[2], g2, h0 * r[0] + h1 * r[3] + h2 * r[6] + h3 * r[9])))
    s[_FE + 3 * a + 1, l] = fma(p[3], g0, fma(p[4], g1, fma(
        p[5], g2, h0 * r[1] + h1 * r[4] + h2 * r[7] + h3 * r[10])))
    s[_FE + 3 * a + 2, l] = fma(p[6], g0, fma(p[7], g1, fma(
        p[8], g2, h0 * r[2] + h1 * r[5] + h2 * r[8] + h3 * r[11])))


@njit(cache=True, error_model="numpy")
def _blocks(b0, b1, X, conn, blocks, params, eps_f, fail_stress, x, v, dt_prev, alive, fe,
            frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0):
    """The one-point elements of blocks b0 .. b1 - 1 of LANES elements (those below ne), one
    block after the other in one scratch s (_NROWS, LANES); the block loop is written out in
    one function, as numba counts references of the arrays passed to any call (atomics each
    time). Returns (dt_min, inverted, first inverted, hourglass energy) of the blocks."""
    ne = conn.shape[0]
    s = carray(stack_f64(_NSCRATCH), (_NROWS, LANES))
    dt_min = np.inf
    n_inv = 0
    first_inv = ne
    e_hg = 0.0
    for b in range(b0, b1):
        e0 = b * LANES
        kb = carray(row_f64(blocks, b), (_NK, LANES))
        # gather, element by element (scalar loads beat SIMD gathers here): node displacements,
        # the warm-start frame, the state; lanes past the end repeat the last
        # element, nothing is stored for them
        for l in range(LANES):
            e = np.uint64(scalar_index(min(e0 + l, ne - 1)))  # unsigned: no negative-index fix-ups
            for a in range(8):
                n = np.uint64(conn[e, a])
                for i in range(3):
                    s[_U + 3 * a + i, l] = x[n, i] - X[n, i]
            for k in range(9):
                s[_V + k, l] = frames[e, 0, k]
            s[_ALIVE, l] = 1.0 if alive[e] != 0 else 0.0
            s[_DMG, l] = dmg[e]
            s[_EPS0, l] = eps0[e]
        # F = I + sum_a u_a dN_a/dX; the hourglass modes q_m = sum_a gamma_ma u_a =
        # (sum_a h_ma u_a - grad u hx_m) / 8; C rotated into the warm-start frame (identity C where
        # the element is dead or inverted)
        for l in range(LANES):
            # the node loop written out (node by node: LLVM widens the lane loop only if it has no
            # inner loop left)
            d, hu = _node_sums(0, l, s, kb, _HB[0], _ZERO9, _ZERO12)
            d, hu = _node_sums(1, l, s, kb, _HB[1], d, hu)
            d, hu = _node_sums(2, l, s, kb, _HB[2], d, hu)
            d, hu = _node_sums(3, l, s, kb, _HB[3], d, hu)
            d, hu = _node_sums(4, l, s, kb, _HB[4], d, hu)
            d, hu = _node_sums(5, l, s, kb, _HB[5], d, hu)
            d, hu = _node_sums(6, l, s, kb, _HB[6], d, hu)
            d, hu = _node_sums(7, l, s, kb, _HB[7], d, hu)
            d00, d01, d02, d10, d11, d12, d20, d21, d22 = d
            f00, f01, f02 = 1.0 + d00, d01, d02
            f10, f11, f12 = d10, 1.0 + d11, d12
            f20, f21, f22 = d20, d21, 1.0 + d22
            for m in range(4):
                c0, c1, c2 = kb[_KC + 3 * m, l], kb[_KC + 3 * m + 1, l], kb[_KC + 3 * m + 2, l]
                s[_Q + 3 * m, l] = 0.125 * (hu[3 * m] - dot3(d00, d01, d02, c0, c1, c2))
                s[_Q + 3 * m + 1, l] = 0.125 * (hu[3 * m + 1] - dot3(d10, d11, d12, c0, c1, c2))
                s[_Q + 3 * m + 2, l] = 0.125 * (hu[3 * m + 2] - dot3(d20, d21, d22, c0, c1, c2))
            s[_F, l], s[_F + 1, l], s[_F + 2, l] = f00, f01, f02
            s[_F + 3, l], s[_F + 4, l], s[_F + 5, l] = f10, f11, f12
            s[_F + 6, l], s[_F + 7, l], s[_F + 8, l] = f20, f21, f22
            det, c00, c11, c22, c01, c02, c12 = right_cauchy_green(f00, f01, f02, f10, f11, f12,
                                                                   f20, f21, f22)
            ok = (det > 0.0) & (s[_ALIVE, l] != 0.0)
            s[_OK, l] = 1.0 if ok else 0.0
            s[_DET, l] = det if ok else 1.0
            c00 = c00 if ok else 1.0
            c11 = c11 if ok else 1.0
            c22 = c22 if ok else 1.0
            c01 = c01 if ok else 0.0
            c02 = c02 if ok else 0.0
            c12 = c12 if ok else 0.0
            b00, b11, b22, b01, b02, b12 = rotated(
                c00, c01, c02, c11, c12, c22, s[_V, l], s[_V + 3, l], s[_V + 6, l], s[_V + 1, l],
                s[_V + 4, l], s[_V + 7, l], s[_V + 2, l], s[_V + 5, l], s[_V + 8, l])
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
                 s[_V, l], s[_V + 3, l], s[_V + 6, l], s[_V + 1, l], s[_V + 4, l], s[_V + 7, l],
                 s[_V + 2, l], s[_V + 5, l], s[_V + 8, l]) = sweep(
                    s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_B + 3, l], s[_B + 4, l], s[_B + 5, l],
                    s[_V, l], s[_V + 3, l], s[_V + 6, l], s[_V + 1, l], s[_V + 4, l], s[_V + 7, l],
                    s[_V + 2, l], s[_V + 5, l], s[_V + 8, l])
        # the material, and P = F S times the weight
        for l in range(LANES):
            ok = s[_OK, l]
            S00, S11, S22, S01, S02, S12, w, svq, gt, mw, wmin, evq = principal_response(
                s[_B, l], s[_B + 1, l], s[_B + 2, l], s[_V, l], s[_V + 3, l], s[_V + 6, l],
                s[_V + 1, l], s[_V + 4, l], s[_V + 7, l], s[_V + 2, l], s[_V + 5, l],
                s[_V + 8, l], s[_DET, l], params)
            wq = kb[_KW, l] * ok
            f00, f01, f02 = s[_F, l], s[_F + 1, l], s[_F + 2, l]
            f10, f11, f12 = s[_F + 3, l], s[_F + 4, l], s[_F + 5, l]
            f20, f21, f22 = s[_F + 6, l], s[_F + 7, l], s[_F + 8, l]
            s[_P + 0, l] = dot3(f00, f01, f02, S00, S01, S02) * wq
            s[_P + 1, l] = dot3(f00, f01, f02, S01, S11, S12) * wq
            s[_P + 2, l] = dot3(f00, f01, f02, S02, S12, S22) * wq
            s[_P + 3, l] = dot3(f10, f11, f12, S00, S01, S02) * wq
            s[_P + 4, l] = dot3(f10, f11, f12, S01, S11, S12) * wq
            s[_P + 5, l] = dot3(f10, f11, f12, S02, S12, S22) * wq
            s[_P + 6, l] = dot3(f20, f21, f22, S00, S01, S02) * wq
            s[_P + 7, l] = dot3(f20, f21, f22, S01, S11, S12) * wq
            s[_P + 8, l] = dot3(f20, f21, f22, S02, S12, S22) * wq
            s[_EN, l] = w * wq
            s[_SVM, l] = svq * ok
            s[_GT, l] = gt * ok
            s[_MW, l] = mw * ok
            s[_EVM, l] = evq * ok
            s[_WMIN, l] = wmin * ok
        # failure and damage: 1 - damage, element by element only where a lane is inverted, has
        # failed or reaches the failure stress
        n_hard = 0
        for l in range(LANES):
            live = s[_ALIVE, l] != 0.0
            s[_KEEP, l] = (1.0 - s[_DMG, l]) if live else 0.0
            n_hard += ((s[_EPS0, l] >= 0.0) | (s[_SVM, l] >= fail_stress)
                       | ((s[_OK, l] == 0.0) & live))
        nib = 0
        fib = ne
        if n_hard > 0:
            for l in range(LANES):
                e = e0 + l
                if e < ne and alive[e] != 0:
                    if s[_OK, l] == 0.0:
                        nib += 1
                        fib = min(fib, e)
                    s[_KEEP, l] = _damage(e, s[_SVM, l], s[_EVM, l], fail_stress, eps_f, eps0, dmg)
        # the damage applied: hourglass and stored energy, stress, the critical step, and the
        # forces fe_a = (1 - damage) (P dN_a/dX + k sum_m gamma_ma q_m), k = hg_scale G_tangent,
        # gamma_ma = (h_ma - hx_m . dN_a/dX) / 8:
        # fe_ai = sum_j (keep P_ij - kk/8 sum_m q_mi hx_mj) dN_a/dX_j + kk/8 sum_m h_ma q_mi
        for l in range(LANES):
            keep = s[_KEEP, l]
            q2 = 0.0
            for r in range(12):
                q2 = fma(s[_Q + r, l], s[_Q + r, l], q2)
            k = kb[_KHG, l] * s[_GT, l]
            ehg = 0.5 * k * q2
            s[_EHG, l] = ehg
            s[_EN, l] = (s[_EN, l] + ehg) * keep
            s[_SVM, l] = s[_SVM, l] * keep
            s[_DT, l] = _critical_step(s[_MW, l] * keep, s[_WMIN, l], kb[_KHS, l])
            k8 = 0.125 * k * keep
            a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
            for m in range(4):
                c0, c1, c2 = kb[_KC + 3 * m, l], kb[_KC + 3 * m + 1, l], kb[_KC + 3 * m + 2, l]
                q0, q1, q2 = s[_Q + 3 * m, l], s[_Q + 3 * m + 1, l], s[_Q + 3 * m + 2, l]
                a00, a01, a02 = fma(q0, c0, a00), fma(q0, c1, a01), fma(q0, c2, a02)
                a10, a11, a12 = fma(q1, c0, a10), fma(q1, c1, a11), fma(q1, c2, a12)
                a20, a21, a22 = fma(q2, c0, a20), fma(q2, c1, a21), fma(q2, c2, a22)
            nk8 = -k8
            p = (fma(nk8, a00, keep * s[_P, l]), fma(nk8, a01, keep * s[_P + 1, l]),
                 fma(nk8, a02, keep * s[_P + 2, l]), fma(nk8, a10, keep * s[_P + 3, l]),
                 fma(nk8, a11, keep * s[_P + 4, l]), fma(nk8, a12, keep * s[_P + 5, l]),
                 fma(nk8, a20, keep * s[_P + 6, l]), fma(nk8, a21, keep * s[_P + 7, l]),
                 fma(nk8, a22, keep * s[_P + 8, l]))
            r = (k8 * s[_Q, l], k8 * s[_Q + 1, l], k8 * s[_Q + 2, l], k8 * s[_Q + 3, l],
                 k8 * s[_Q + 4, l], k8 * s[_Q + 5, l], k8 * s[_Q + 6, l], k8 * s[_Q + 7, l],
                 k8 * s[_Q + 8, l], k8 * s[_Q + 9, l], k8 * s[_Q + 10, l], k8 * s[_Q + 11, l])
            _node_force(0, l, s, kb, _HB[0], p, r)
            _node_force(1, l, s, kb, _HB[1], p, r)
            _node_force(2, l, s, kb, _HB[2], p, r)
            _node_force(3, l, s, kb, _HB[3], p, r)
            _node_force(4, l, s, kb, _HB[4], p, r)
            _node_force(5, l, s, kb, _HB[5], p, r)
            _node_force(6, l, s, kb, _HB[6], p, r)
            _node_force(7, l, s, kb, _HB[7], p, r)
        # scatter back: forces (and the trapezoidal work of the old and new ones), frames,
        # energies, stress, the critical step
        dtb = np.inf
        ehb = 0.0
        for l in range(LANES):
            if e0 + l >= ne:
                break
            e = np.uint64(e0 + l)
            if alive[e] == 0:
                dt_e[e] = np.inf
                continue
            if s[_OK, l] != 0.0:
                for k in range(9):
                    frames[e, 0, k] = s[_V + k, l]
            w0 = w1 = w2 = 0.0  # three sums: a chain of 24 dependent adds would be the bottleneck
            for a in range(8):
                n = np.uint64(conn[e, a])
                f0, f1, f2 = s[_FE + 3 * a, l], s[_FE + 3 * a + 1, l], s[_FE + 3 * a + 2, l]
                w0 = fma(fe[e, a, 0] + f0, v[n, 0], w0)
                w1 = fma(fe[e, a, 1] + f1, v[n, 1], w1)
                w2 = fma(fe[e, a, 2] + f2, v[n, 2], w2)
                fe[e, a, 0], fe[e, a, 1], fe[e, a, 2] = f0, f1, f2
            work = w0 + w1 + w2
            ehb += s[_EHG, l]
            e_int[e] += 0.5 * dt_prev * work
            e_strain[e] = s[_EN, l]
            sig_vm[e] = s[_SVM, l]
            dt_e[e] = s[_DT, l]
            dtb = min(dtb, s[_DT, l])
        dt_min = min(dt_min, dtb)
        n_inv += nib
        first_inv = min(first_inv, fib)
        e_hg += ehb
    return dt_min, n_inv, first_inv, e_hg


#: the one-point elements run as this many runs of consecutive blocks, the parallel partition:
#: more runs than threads (an even split over 2), few enough that the reference counting of
#: each call of _blocks (atomics the threads share) costs nothing
_RUNS = 16


@njit(cache=True)
def one_point_runs(ne):
    """The runs (>= 1) the one-point elements of a model of ne elements are split into."""
    return max(min(_RUNS, (ne + LANES - 1) // LANES), 1)


@njit(cache=True)
def one_point_run(r, nr, X, conn, blocks, params, eps_f, fail_stress, x, v, dt_prev, alive, fe,
                  frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0):
    """Run r of nr (one_point_runs): its consecutive blocks, serially. Returns (dt_min,
    inverted, first inverted, hourglass energy) of the run."""
    nb = (conn.shape[0] + LANES - 1) // LANES
    return _blocks(r * nb // nr, (r + 1) * nb // nr, X, conn, blocks, params, eps_f, fail_stress,
                   x, v, dt_prev, alive, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0)


@njit(cache=True)
def failure_stress(params, elem_failure):
    """The stress A (Pa) at which an element's damage starts, inf if elem_failure is off."""
    return params[P_FAIL] if elem_failure else np.inf


@njit(parallel=True, cache=True)
def _forces_one_point(X, conn, blocks, params, eps_f, fail_stress, x, v, dt_prev, alive, fe,
                      frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0):
    """nq == 1: the blocks of LANES elements, in one_point_runs runs in parallel. The runs'
    hourglass energies are added in run order after the parallel loop (a reduction in it
    would add them in an order that depends on the threads); the other results are exact in
    any order (min, integer sums)."""
    ne = conn.shape[0]
    nr = one_point_runs(ne)
    ehg_runs = carray(stack_f64(_RUNS), (_RUNS,))
    dt_min = np.inf
    n_inv = 0
    first_inv = ne
    for r in prange(nr):
        dtb, nib, fib, ehb = one_point_run(r, nr, X, conn, blocks, params, eps_f, fail_stress,
                                           x, v, dt_prev, alive, fe, frames, e_int, e_strain,
                                           sig_vm, dt_e, dmg, eps0)
        ehg_runs[r] = ehb
        dt_min = min(dt_min, dtb)
        n_inv += nib
        first_inv = min(first_inv, fib)
    e_hg = 0.0
    for r in range(nr):
        e_hg += ehg_runs[r]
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
        wmin = 1.0
        bad = False
        for q in range(nq):
            f00, f01, f02, f10, f11, f12, f20, f21, f22 = deformation_gradient(x, conn, dndx, e,
                                                                               q)
            s00, s11, s22, s01, s02, s12, w, svq, gt, mw, det, wq_min, evq = hencky_stress(
                f00, f01, f02, f10, f11, f12, f20, f21, f22, params, frames[e, q])
            if det <= 0.0:
                bad = True
            wq = wdet[e, q]
            energy += w * wq
            svm = max(svm, svq)
            mmax = max(mmax, mw)
            emax = max(emax, evq)
            wmin = min(wmin, wq_min)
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
        dte = _critical_step(mmax * keep, wmin, char_len[e] * math.sqrt(rho_e[e]))
        dt_e[e] = dte
        dt_min = min(dt_min, dte)
    return dt_min, n_inv, first_inv, 0.0


@njit(cache=True)
def element_forces(X, conn, dndx, wdet, gamma, hg_scale, char_len, rho_e, params, eps_f,
                   blocks, elem_failure,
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
    hg_scale times the tangent shear modulus act on the displacement x - X; those elements
    read their constants from blocks (:func:`block_constants` of dndx, gamma, wdet, hg_scale,
    char_len and rho_e). Returns (dt_min, n_inverted, first_inverted, hourglass energy).
    """
    fail_stress = failure_stress(params, elem_failure)
    if dndx.shape[1] == 1:
        return _forces_one_point(X, conn, blocks, params, eps_f, fail_stress, x, v, dt_prev,
                                 alive, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0)
    return _forces_full(conn, dndx, wdet, char_len, rho_e, eps_f, fail_stress, x, v, dt_prev,
                        alive, params, fe, frames, e_int, e_strain, sig_vm, dt_e, dmg, eps0)
