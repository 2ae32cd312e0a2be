"""3x3 matrices on scalars, allocation-free (for kernels): the adjugate and determinant."""
from numba import njit


@njit(cache=True, inline="always")
def adjugate3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """(c00, c01, c02, c10, c11, c12, c20, c21, c22, det) of A given row-major: C = adj(A),
    so A^-1 = C / det."""
    c00 = a11 * a22 - a12 * a21
    c01 = a02 * a21 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c10 = a12 * a20 - a10 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a02 * a10 - a00 * a12
    c20 = a10 * a21 - a11 * a20
    c21 = a01 * a20 - a00 * a21
    c22 = a00 * a11 - a01 * a10
    return c00, c01, c02, c10, c11, c12, c20, c21, c22, a00 * c00 + a01 * c10 + a02 * c20
