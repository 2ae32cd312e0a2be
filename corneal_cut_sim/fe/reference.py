"""Slow NumPy reference of the element internal force, written from the formulas, not the kernel.

Used by the tests to check :func:`kernels.element_forces` to 1e-10 relative.
"""
import numpy as np


def pk2_reference(F, material):
    """PK2 stress (3, 3) in Pa and energy density (J/m^3) of the material at F (3, 3)."""
    a, b, r = material.a_pa, material.b, material.r
    k0 = material.bulk_modulus
    C = F.T @ F
    w, N = np.linalg.eigh(C)
    h = 0.5 * np.log(w)
    th = h.sum()
    d = h - th / 3.0
    evm = np.sqrt(2.0 / 3.0 * d @ d)
    x = b * r * evm
    wd = a / (b * r) * (np.expm1(x) - x)
    kcur = k0 * np.cosh(x)
    energy = wd + 0.5 * kcur * th ** 2
    # dW/d evm / evm
    if evm > 1e-12:
        dw = (a * np.expm1(x) + 0.5 * k0 * b * r * np.sinh(x) * th ** 2) / evm
    else:
        dw = a * b * r + 0.5 * k0 * (b * r) ** 2 * th ** 2
    tau = 2.0 / 3.0 * dw * d + kcur * th
    S = (N * (tau / w)) @ N.T
    return S, energy


def element_forces_reference(x, X, conn, dndx, wdet, gamma, hg_scale, material):
    """Internal forces (ne, 8, 3) in N, same conventions as the numba kernel."""
    ne, nq = dndx.shape[:2]
    out = np.zeros((ne, 8, 3))
    g0 = material.a_pa * material.b * material.r / 3.0
    for e in range(ne):
        xe, ue = x[conn[e]], x[conn[e]] - X[conn[e]]
        gmax = 0.0
        for q in range(nq):
            F = xe.T @ dndx[e, q]  # F_iJ = sum_a x_ai dN_a/dX_J
            S, _ = pk2_reference(F, material)
            out[e] += wdet[e, q] * dndx[e, q] @ (F @ S).T
            C = F.T @ F
            h = 0.5 * np.log(np.linalg.eigvalsh(C))
            d = h - h.mean()
            evm = np.sqrt(2.0 / 3.0 * d @ d)
            gmax = max(gmax, g0 * np.exp(material.b * material.r * evm))
        if nq == 1:
            qv = gamma[e] @ ue  # (4, 3)
            out[e] += hg_scale[e] * gmax * gamma[e].T @ qv
    return out
