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
import collections
from dataclasses import dataclass

import numpy as np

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
    k = 0.5 * (np.asarray(k, float) + np.asarray(k, float).T)
    lam, vec = np.linalg.eigh(k)
    return (vec * np.clip(lam, -max_stiffness_n_m, 0.0)) @ vec.T


class SecantStiffness:
    """K (3, 3) N/m from the last ``window`` (position (3,) m, force (3,) N) pairs: minimises
    sum |dF_i - K dx_i|^2 + lambda |K|^2 over the differences to the newest pair, lambda =
    ``motion_floor_m``^2 (directions moved less than that get K -> 0), then
    :func:`bounded_stiffness`. A pair closer than ``motion_floor_m`` to the newest one kept
    adds nothing (the blade held still says nothing of the stiffness): K stays as it was, so a
    pause of the hand does not forget the tissue's stiffness."""

    def __init__(self, max_stiffness_n_m, window=SECANT_WINDOW, motion_floor_m=MOTION_FLOOR_M):
        self.max_stiffness_n_m = float(max_stiffness_n_m)
        self.motion_floor_m = float(motion_floor_m)
        self.ridge = self.motion_floor_m ** 2
        self._pairs = collections.deque(maxlen=int(window))
        self._k = np.zeros((3, 3))

    def reset(self):
        self._pairs.clear()
        self._k = np.zeros((3, 3))

    def update(self, x, f):
        """Add a pair; returns the new K (3, 3)."""
        x = np.asarray(x, float)
        if self._pairs and np.linalg.norm(x - self._pairs[-1][0]) < self.motion_floor_m:
            return self._k.copy()
        self._pairs.append((x.copy(), np.asarray(f, float).copy()))
        if len(self._pairs) < 2:
            return self._k.copy()
        xs = np.array([p[0] for p in self._pairs])
        fs = np.array([p[1] for p in self._pairs])
        dx, df = xs[:-1] - xs[-1], fs[:-1] - fs[-1]          # (n, 3)
        kt = np.linalg.solve(dx.T @ dx + self.ridge * np.eye(3), dx.T @ df)  # K^T
        self._k = bounded_stiffness(kt.T, self.max_stiffness_n_m)
        return self._k.copy()
