"""Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations, on scalars.

Allocation-free so that it can run inside the element loop of the force kernel. The kernel
warm-starts it from the element's eigenvectors of the previous step: C rotated into that frame
is diagonal to O(strain increment), so one sweep of near-identity rotations usually converges.
"""
import math

from numba import njit


@njit(cache=True, inline="always")
def _rotate(app, aqq, apq, arp, arq, vp0, vp1, vp2, vq0, vq1, vq2):
    """One Jacobi rotation zeroing a_pq; r is the third index. Returns the updated entries."""
    if apq == 0.0:
        return app, aqq, apq, arp, arq, vp0, vp1, vp2, vq0, vq1, vq2
    theta = (aqq - app) / (2.0 * apq)
    ath = abs(theta)
    if ath > 1e4:  # small angle: series of 1 / (|theta| + sqrt(theta^2 + 1)), no sqrt needed
        t = 0.5 / ath * (1.0 - 0.25 / (theta * theta))
        c = 1.0 - 0.5 * t * t
    else:
        t = 1.0 / (ath + math.sqrt(theta * theta + 1.0))
        c = 1.0 / math.sqrt(t * t + 1.0)
    if theta < 0.0:
        t = -t
    s = t * c
    return (app - t * apq, aqq + t * apq, 0.0, c * arp - s * arq, s * arp + c * arq,
            c * vp0 - s * vq0, c * vp1 - s * vq1, c * vp2 - s * vq2,
            s * vp0 + c * vq0, s * vp1 + c * vq1, s * vp2 + c * vq2)


@njit(cache=True)
def eigh3(a00, a01, a02, a11, a12, a22, v00=1.0, v10=0.0, v20=0.0, v01=0.0, v11=1.0, v21=0.0,
          v02=0.0, v12=0.0, v22=1.0):
    """Eigenvalues (w0, w1, w2) and eigenvectors of a symmetric 3x3 matrix A.

    Optional v.. is an orthonormal initial guess V (column k = v0k, v1k, v2k); the rotations are
    applied to V^T A V. Returns (w0, w1, w2, v00, v10, v20, v01, v11, v21, v02, v12, v22) where
    (v0k, v1k, v2k) is the unit eigenvector of wk. Eigenvalues are not sorted.
    """
    # B = V^T A V, with AV first
    m00 = a00 * v00 + a01 * v10 + a02 * v20
    m10 = a01 * v00 + a11 * v10 + a12 * v20
    m20 = a02 * v00 + a12 * v10 + a22 * v20
    m01 = a00 * v01 + a01 * v11 + a02 * v21
    m11 = a01 * v01 + a11 * v11 + a12 * v21
    m21 = a02 * v01 + a12 * v11 + a22 * v21
    m02 = a00 * v02 + a01 * v12 + a02 * v22
    m12 = a01 * v02 + a11 * v12 + a12 * v22
    m22 = a02 * v02 + a12 * v12 + a22 * v22
    b00 = v00 * m00 + v10 * m10 + v20 * m20
    b11 = v01 * m01 + v11 * m11 + v21 * m21
    b22 = v02 * m02 + v12 * m12 + v22 * m22
    b01 = v00 * m01 + v10 * m11 + v20 * m21
    b02 = v00 * m02 + v10 * m12 + v20 * m22
    b12 = v01 * m02 + v11 * m12 + v21 * m22
    for _ in range(12):
        off = b01 * b01 + b02 * b02 + b12 * b12
        if off <= 1e-26 * (b00 * b00 + b11 * b11 + b22 * b22):
            break
        # pair (0, 1), r = 2
        b00, b11, b01, b02, b12, v00, v10, v20, v01, v11, v21 = _rotate(
            b00, b11, b01, b02, b12, v00, v10, v20, v01, v11, v21)
        # pair (0, 2), r = 1
        b00, b22, b02, b01, b12, v00, v10, v20, v02, v12, v22 = _rotate(
            b00, b22, b02, b01, b12, v00, v10, v20, v02, v12, v22)
        # pair (1, 2), r = 0
        b11, b22, b12, b01, b02, v01, v11, v21, v02, v12, v22 = _rotate(
            b11, b22, b12, b01, b02, v01, v11, v21, v02, v12, v22)
    return b00, b11, b22, v00, v10, v20, v01, v11, v21, v02, v12, v22
