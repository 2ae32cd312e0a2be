"""Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations, on scalars.

Allocation-free so that it can run inside the element loop of the force kernel.
"""
import math

from numba import njit


@njit(cache=True, inline="always")
def _rotate(app, aqq, apq, arp, arq, vp0, vp1, vp2, vq0, vq1, vq2):
    """One Jacobi rotation zeroing a_pq; r is the third index. Returns the updated entries."""
    if apq == 0.0:
        return app, aqq, apq, arp, arq, vp0, vp1, vp2, vq0, vq1, vq2
    theta = (aqq - app) / (2.0 * apq)
    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    c = 1.0 / math.sqrt(t * t + 1.0)
    s = t * c
    return (app - t * apq, aqq + t * apq, 0.0, c * arp - s * arq, s * arp + c * arq,
            c * vp0 - s * vq0, c * vp1 - s * vq1, c * vp2 - s * vq2,
            s * vp0 + c * vq0, s * vp1 + c * vq1, s * vp2 + c * vq2)


@njit(cache=True)
def eigh3(a00, a01, a02, a11, a12, a22):
    """Eigenvalues (w0, w1, w2) and eigenvectors of a symmetric 3x3 matrix.

    Returns (w0, w1, w2, v00, v10, v20, v01, v11, v21, v02, v12, v22) where (v0k, v1k, v2k) is the
    unit eigenvector of wk. Eigenvalues are not sorted.
    """
    v00, v10, v20 = 1.0, 0.0, 0.0
    v01, v11, v21 = 0.0, 1.0, 0.0
    v02, v12, v22 = 0.0, 0.0, 1.0
    for _ in range(12):
        off = a01 * a01 + a02 * a02 + a12 * a12
        scale = a00 * a00 + a11 * a11 + a22 * a22
        if off <= 1e-26 * scale:
            break
        # pair (0, 1), r = 2
        a00, a11, a01, a02, a12, v00, v10, v20, v01, v11, v21 = _rotate(
            a00, a11, a01, a02, a12, v00, v10, v20, v01, v11, v21)
        # pair (0, 2), r = 1
        a00, a22, a02, a01, a12, v00, v10, v20, v02, v12, v22 = _rotate(
            a00, a22, a02, a01, a12, v00, v10, v20, v02, v12, v22)
        # pair (1, 2), r = 0
        a11, a22, a12, a01, a02, v01, v11, v21, v02, v12, v22 = _rotate(
            a11, a22, a12, a01, a02, v01, v11, v21, v02, v12, v22)
    return a00, a11, a22, v00, v10, v20, v01, v11, v21, v02, v12, v22
