"""Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations, on scalars.

Allocation-free so that it can run inside the element loop of the force kernel. The kernel
warm-starts it from the element's eigenvectors of the previous step: C rotated into that frame
is diagonal to O(strain increment), so one or two sweeps of near-identity rotations usually
converge. The rotations are branch-free: the vectorised kernel runs the same sweep on a block of
lanes until every lane has converged.
"""
import math

from numba import njit

from corneal_cut_sim.fe.lanes import dot3, fma


#: sweeps at most (a warm start converges in 1-2, a cold one in 4-6)
MAX_SWEEPS = 12


@njit(cache=True, inline="always", error_model="numpy")
def rotate(app, aqq, apq, arp, arq, vp0, vp1, vp2, vq0, vq1, vq2):
    """One Jacobi rotation zeroing a_pq; r is the third index. Returns the updated entries.

    Branch-free (vectorisable across lanes), two square roots and one division: with
    d = a_qq - a_pp, rho = sqrt(d^2 + 4 a_pq^2) and D = |d| + rho, the tangent of the angle is
    t = 2 a_pq sgn(d) / D (the smaller root of t^2 + 2 theta t - 1 = 0, theta = d / (2 a_pq));
    as D^2 + 4 a_pq^2 = 2 rho D, z = 1 / sqrt(2 rho D) gives c = D z, s = 2 a_pq sgn(d) z and
    t = 2 rho z s. No rotation (t = 0) where |a_pq| is below 1e-100 of the diagonal (entries
    that small are zero to the precision).
    """
    d = aqq - app
    rho = math.sqrt(fma(d, d, 4.0 * apq * apq))
    big = abs(d) + rho
    rot = abs(apq) > 1e-100 * (abs(app) + abs(aqq))
    z = 1.0 / math.sqrt(2.0 * rho * big if rot else 1.0)
    c = big * z if rot else 1.0
    s = (2.0 * apq if d >= 0.0 else -2.0 * apq) * z
    s = s if rot else 0.0
    t = 2.0 * rho * z * s
    ns = -s
    return (fma(-t, apq, app), fma(t, apq, aqq), 0.0, fma(c, arp, ns * arq), fma(s, arp, c * arq),
            fma(c, vp0, ns * vq0), fma(c, vp1, ns * vq1), fma(c, vp2, ns * vq2),
            fma(s, vp0, c * vq0), fma(s, vp1, c * vq1), fma(s, vp2, c * vq2))


@njit(cache=True, inline="always", error_model="numpy")
def sweep(b00, b11, b22, b01, b02, b12, v00, v10, v20, v01, v11, v21, v02, v12, v22):
    """One cyclic Jacobi sweep, pairs (0, 1), (0, 2), (1, 2), on B = V^T A V and V."""
    b00, b11, b01, b02, b12, v00, v10, v20, v01, v11, v21 = rotate(
        b00, b11, b01, b02, b12, v00, v10, v20, v01, v11, v21)
    b00, b22, b02, b01, b12, v00, v10, v20, v02, v12, v22 = rotate(
        b00, b22, b02, b01, b12, v00, v10, v20, v02, v12, v22)
    b11, b22, b12, b01, b02, v01, v11, v21, v02, v12, v22 = rotate(
        b11, b22, b12, b01, b02, v01, v11, v21, v02, v12, v22)
    return b00, b11, b22, b01, b02, b12, v00, v10, v20, v01, v11, v21, v02, v12, v22


@njit(cache=True, inline="always")
def converged(b00, b11, b22, b01, b02, b12):
    """The off-diagonal of B is negligible: |off|^2 <= 1e-26 |diag|^2."""
    return b01 * b01 + b02 * b02 + b12 * b12 <= 1e-26 * (b00 * b00 + b11 * b11 + b22 * b22)


@njit(cache=True, inline="always")
def rotated(a00, a01, a02, a11, a12, a22, v00, v10, v20, v01, v11, v21, v02, v12, v22):
    """B = V^T A V of a symmetric A and a 3x3 V (columns v.k); returns (b00, b11, b22, b01,
    b02, b12)."""
    m00 = dot3(a00, a01, a02, v00, v10, v20)
    m10 = dot3(a01, a11, a12, v00, v10, v20)
    m20 = dot3(a02, a12, a22, v00, v10, v20)
    m01 = dot3(a00, a01, a02, v01, v11, v21)
    m11 = dot3(a01, a11, a12, v01, v11, v21)
    m21 = dot3(a02, a12, a22, v01, v11, v21)
    m02 = dot3(a00, a01, a02, v02, v12, v22)
    m12 = dot3(a01, a11, a12, v02, v12, v22)
    m22 = dot3(a02, a12, a22, v02, v12, v22)
    return (dot3(v00, v10, v20, m00, m10, m20), dot3(v01, v11, v21, m01, m11, m21),
            dot3(v02, v12, v22, m02, m12, m22), dot3(v00, v10, v20, m01, m11, m21),
            dot3(v00, v10, v20, m02, m12, m22), dot3(v01, v11, v21, m02, m12, m22))


@njit(cache=True)
def eigh3(a00, a01, a02, a11, a12, a22, v00=1.0, v10=0.0, v20=0.0, v01=0.0, v11=1.0, v21=0.0,
          v02=0.0, v12=0.0, v22=1.0):
    """Eigenvalues (w0, w1, w2) and eigenvectors of a symmetric 3x3 matrix A.

    Optional v.. is an orthonormal initial guess V (column k = v0k, v1k, v2k); the rotations are
    applied to V^T A V. Returns (w0, w1, w2, v00, v10, v20, v01, v11, v21, v02, v12, v22) where
    (v0k, v1k, v2k) is the unit eigenvector of wk. Eigenvalues are not sorted.
    """
    b00, b11, b22, b01, b02, b12 = rotated(a00, a01, a02, a11, a12, a22, v00, v10, v20, v01,
                                           v11, v21, v02, v12, v22)
    for _ in range(MAX_SWEEPS):
        if converged(b00, b11, b22, b01, b02, b12):
            break
        b00, b11, b22, b01, b02, b12, v00, v10, v20, v01, v11, v21, v02, v12, v22 = sweep(
            b00, b11, b22, b01, b02, b12, v00, v10, v20, v01, v11, v21, v02, v12, v22)
    return b00, b11, b22, v00, v10, v20, v01, v11, v21, v02, v12, v22
