"""The local model the FE publishes after each update, and the stiffness estimate it carries.

A :class:`LocalModel` answers a pose at once: F = F0 + K (x - x0), the moment held. K (3, 3),
N/m, is dF/dx of the tissue's force on the blade with respect to the blade-tip position.

How K is obtained (:class:`SecantStiffness`): a ridge-regularised least-squares secant over the
last ``window`` FE updates, from the (position, force) pairs the FE produces anyway; it costs a
3x3 solve per update and no FE work. A finite-difference probe on a state snapshot would cost
one extra FE advance per direction per update (the FE is the bottleneck) and, once the blade
cuts, would probe an irreversible state (damage, cut points), so its tangent is not the one
the hand feels. A direction the blade has not moved along in the window (less than
``motion_floor_m``) gets no stiffness: the force is held along it. K is symmetrised and its
eigenvalues clipped to [-``max_stiffness_n_m``, 0]: the tissue pushes back on a blade that
presses in (dF/dx negative semi-definite, a passive spring); a softening slope (the force
falling as the blade advances, at the puncture) is held flat instead of extrapolated, so an
extrapolation is bounded and never feeds energy in.
"""
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from corneal_cut_sim.fe.eig3 import eigh3
from corneal_cut_sim.fe.mat3 import adjugate3

#: FE updates the secant fits over
SECANT_WINDOW = 8
#: a motion below this (m) in the window leaves its direction unidentified (force held)
MOTION_FLOOR_M = 1e-6


@dataclass(frozen=True)
class LocalModel:
    """wrench (6,): force N and moment N m about the tip, the FE's mean over its last update;
    position (3,) m: the tip position that wrench belongs to (the midpoint of the update's
    straight motion, where a mean over the interval is exact to first order); stiffness (3, 3)
    N/m: dF/dx; stamp_ns: stamp of the pose the FE stepped to; wall_s: monotonic time (s) it
    was published; version: counts the updates since the start (0: after the first pose)."""

    wrench: np.ndarray
    position: np.ndarray
    stiffness: np.ndarray
    stamp_ns: int
    wall_s: float
    version: int

    def evaluate(self, x):
        """Wrench (6,) at tip position x (3,) m: F0 + K (x - x0), moment held."""
        w = self.wrench.copy()
        w[:3] += self.stiffness @ (np.asarray(x, float) - self.position)
        return w


def bounded_stiffness(k, max_stiffness_n_m):
    """Symmetric part of dF/dx k (3, 3) with its eigenvalues clipped to [-max, 0] (N/m)."""
    out = np.empty((3, 3))
    _bound_into(np.ascontiguousarray(k, dtype=float), float(max_stiffness_n_m), out)
    return out


@njit(cache=True, nogil=True)
def _bound_into(k, k_max, out):
    """out (3, 3) <- the symmetric part of k (3, 3) with its eigenvalues clipped to
    [-k_max, 0] (fe.eig3's Jacobi solve)."""
    a01, a02, a12 = 0.5 * (k[0, 1] + k[1, 0]), 0.5 * (k[0, 2] + k[2, 0]), 0.5 * (k[1, 2] + k[2, 1])
    w0, w1, w2, v00, v10, v20, v01, v11, v21, v02, v12, v22 = eigh3(
        k[0, 0], a01, a02, k[1, 1], a12, k[2, 2])
    w0, w1, w2 = min(max(w0, -k_max), 0.0), min(max(w1, -k_max), 0.0), min(max(w2, -k_max), 0.0)
    v = ((v00, v01, v02), (v10, v11, v12), (v20, v21, v22))   # rows i, columns the vectors
    for i in range(3):
        for j in range(3):
            out[i, j] = w0 * v[i][0] * v[j][0] + w1 * v[i][1] * v[j][1] + w2 * v[i][2] * v[j][2]


@njit(cache=True, nogil=True)
def secant_add(xs, fs, n, x, f, motion_floor, ridge, k_max, k):
    """Add the pair (x (3,) m, f (3,) N) to the window xs, fs (w, 3), whose first n rows hold
    the pairs oldest first, and refit k (3, 3) N/m; returns the new n. A pair within
    motion_floor (m) of the newest leaves everything as it was. The fit: K minimising
    sum |dF_i - K dx_i|^2 + ridge |K|^2 over the differences to the newest pair (K^T =
    (dX^T dX + ridge I)^-1 dX^T dF), then :func:`_bound_into`; k untouched below 2 pairs."""
    w = xs.shape[0]
    if n > 0:
        d0, d1, d2 = x[0] - xs[n - 1, 0], x[1] - xs[n - 1, 1], x[2] - xs[n - 1, 2]
        if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < motion_floor:
            return n
    if n == w:                       # the window is full: the oldest pair leaves
        for i in range(w - 1):
            for c in range(3):
                xs[i, c], fs[i, c] = xs[i + 1, c], fs[i + 1, c]
        n = w - 1
    for c in range(3):
        xs[n, c], fs[n, c] = x[c], f[c]
    n += 1
    if n < 2:
        return n
    a = np.zeros((3, 3))              # dX^T dX + ridge I (symmetric positive definite)
    b = np.zeros((3, 3))              # dX^T dF
    for i in range(n - 1):
        for r in range(3):
            dxr = xs[i, r] - xs[n - 1, r]
            for c in range(3):
                a[r, c] += dxr * (xs[i, c] - xs[n - 1, c])
                b[r, c] += dxr * (fs[i, c] - fs[n - 1, c])
    for r in range(3):
        a[r, r] += ridge
    adj = adjugate3(a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2], a[2, 0], a[2, 1],
                    a[2, 2])           # A^-1 = adj(A) / det(A)
    kk = np.empty((3, 3))             # K = (A^-1 B)^T = B^T A^-1 (A symmetric)
    for r in range(3):
        for j in range(3):
            kk[r, j] = (b[0, r] * adj[j] + b[1, r] * adj[3 + j] + b[2, r] * adj[6 + j]) / adj[9]
    _bound_into(kk, k_max, k)
    return n


class SecantStiffness:
    """K (3, 3) N/m from the last ``window`` (position (3,) m, force (3,) N) pairs: minimises
    sum |dF_i - K dx_i|^2 + lambda |K|^2 over the differences to the newest pair, lambda =
    ``motion_floor_m``^2 (directions moved less than that get K -> 0), then
    :func:`bounded_stiffness`. A pair closer than ``motion_floor_m`` to the newest one kept,
    or from an update that moved the blade less than that, adds nothing (the blade held still
    says nothing of the stiffness): K stays as it was, so a pause of the hand does not forget
    the tissue's stiffness."""

    def __init__(self, max_stiffness_n_m, window=SECANT_WINDOW, motion_floor_m=MOTION_FLOOR_M):
        self.max_stiffness_n_m = float(max_stiffness_n_m)
        self.motion_floor_m = float(motion_floor_m)
        self.ridge = self.motion_floor_m ** 2
        self._xs, self._fs = np.zeros((int(window), 3)), np.zeros((int(window), 3))
        self._n = 0
        self._k = np.zeros((3, 3))
        # compile or load the kernel now, not at the first update of a live run
        secant_add(np.zeros((2, 3)), np.zeros((2, 3)), 0, np.zeros(3), np.zeros(3), 1.0, 1.0,
                   1.0, np.zeros((3, 3)))

    def reset(self):
        self._n = 0
        self._k = np.zeros((3, 3))

    def update(self, x, f, moved_m=math.inf):
        """Add a pair; returns the new K (3, 3) (:func:`secant_add`, one compiled call).
        moved_m: how far (m) the blade moved in the update the pair comes from; an update
        that moved it less than ``motion_floor_m`` adds nothing (its force changed with time,
        not with the position: the blade stopping after a move, whose pair sits at the move's
        midpoint, would otherwise pair that change with half the move)."""
        if moved_m < self.motion_floor_m:
            return self._k.copy()
        self._n = secant_add(self._xs, self._fs, self._n, np.asarray(x, float),
                             np.asarray(f, float), self.motion_floor_m, self.ridge,
                             self.max_stiffness_n_m, self._k)
        return self._k.copy()
