"""Frames of the cutting node, ROS-free: static transforms, poses into the node's frame, the
wrench in the blade-tip frame.

A :class:`Transform` from frame A to frame B maps a point's A coordinates to its B coordinates,
p_B = R p_A + t: it is the pose of A in B, what tf2's ``lookup_transform(B, A)`` returns and
what the parameter ``frames.<A>.to_eye`` carries as 7 numbers: translation x, y, z (m) and the
unit quaternion qx, qy, qz, qw of R. Quaternions are (x, y, z, w), Hamilton products, as in
geometry_msgs. Orientations are composed as quaternions, so a pose's | |q| - 1 | is kept for
the pose gate's check.
"""
from dataclasses import dataclass

import numpy as np

from corneal_cut_sim.errors import InputError
from corneal_cut_sim.scenario.keratome import quaternion_to_matrix

#: the identity as the 7 numbers of a transform parameter
IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
#: | |q| - 1 | accepted in a transform parameter (it is normalised then)
PARAMETER_QUATERNION_TOL = 1e-6
#: the pattern of the per-frame parameters, ``<name>`` the frame id
FRAME_PARAMETER = "frames.{}.to_eye"


def quaternion_multiply(a, b):
    """Hamilton product a b of quaternions (x, y, z, w) (4,): rotation b, then a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


@dataclass(frozen=True)
class Transform:
    """Frame A to frame B: translation (3,) m (A's origin in B), quaternion (4,) (x, y, z, w),
    unit, A's axes in B."""

    translation: np.ndarray
    quaternion: np.ndarray

    @classmethod
    def from_values(cls, values, name="transform"):
        """From 7 numbers x, y, z, qx, qy, qz, qw; InputError naming ``name`` if they are not 7
        finite numbers with a unit quaternion (within :data:`PARAMETER_QUATERNION_TOL`)."""
        try:
            v = np.asarray([float(x) for x in values])
        except (TypeError, ValueError):
            raise InputError(f"{name} must be 7 numbers x y z qx qy qz qw, got {values!r}") \
                from None
        if v.shape != (7,) or not np.all(np.isfinite(v)):
            raise InputError(f"{name} must be 7 finite numbers x y z (m) qx qy qz qw, got "
                             f"{v.tolist()}")
        norm = float(np.linalg.norm(v[3:]))
        if abs(norm - 1.0) > PARAMETER_QUATERNION_TOL:
            raise InputError(f"{name}: quaternion (qx, qy, qz, qw) = {v[3:].tolist()} is not "
                             f"unit (|q| = {norm:.9g})")
        return cls(v[:3].copy(), v[3:] / norm)

    def values(self):
        """The 7 numbers (tuple of float) of :meth:`from_values`."""
        return tuple(float(x) for x in (*self.translation, *self.quaternion))

    @property
    def rotation(self):
        """R (3, 3): A's axes as columns in B."""
        return quaternion_to_matrix(self.quaternion)

    def inverse(self):
        """B to A."""
        q = np.array([-self.quaternion[0], -self.quaternion[1], -self.quaternion[2],
                      self.quaternion[3]])
        return Transform(-(quaternion_to_matrix(q) @ self.translation), q)

    def __matmul__(self, other):
        """self (B to C) @ other (A to B) = A to C."""
        return Transform(self.rotation @ other.translation + self.translation,
                         quaternion_multiply(self.quaternion, other.quaternion))

    def apply_pose(self, position, quaternion):
        """A pose (position (3,) m, quaternion (4,)) in A -> the same pose in B. The
        quaternion's norm is kept (not normalised)."""
        p = np.asarray(position, float)
        return (self.rotation @ p + self.translation,
                quaternion_multiply(self.quaternion, np.asarray(quaternion, float)))


class FrameTable:
    """Static transforms into one target frame. ``to_target``: {frame id: Transform from that
    frame to ``target``}; the target itself is always known (the identity)."""

    def __init__(self, target, to_target=None):
        self.target = target
        self.to_target = dict(to_target or {})
        self.to_target[target] = Transform.from_values(IDENTITY)

    @classmethod
    def from_parameters(cls, target, values):
        """From {frame id: 7 numbers} (the ``frames.<id>.to_eye`` parameters)."""
        return cls(target, {name: Transform.from_values(v, FRAME_PARAMETER.format(name))
                            for name, v in values.items()})

    def lookup(self, frame_id):
        """The Transform from ``frame_id`` to the target, None if unknown."""
        return self.to_target.get(frame_id)

    def __contains__(self, frame_id):
        return frame_id in self.to_target


def frame_parameter_names(names):
    """{frame id: parameter name} of the ``frames.<id>.to_eye`` parameters among ``names``."""
    head, tail = FRAME_PARAMETER.split("{}")
    return {n[len(head):-len(tail)]: n for n in names
            if n.startswith(head) and n.endswith(tail) and len(n) > len(head) + len(tail)}


def wrench_in_tip_frame(wrench, rotation):
    """Wrench (6,) [F N, M N m about the blade tip], both in the eye frame -> the same wrench in
    the blade-tip frame (its axes the columns of rotation (3, 3)): R^T F, R^T M. The moment
    stays about the tip, which is that frame's origin (REP-103 for a wrench in that frame)."""
    w = np.asarray(wrench, float)
    r = np.asarray(rotation, float)
    return np.concatenate([r.T @ w[:3], r.T @ w[3:]])

