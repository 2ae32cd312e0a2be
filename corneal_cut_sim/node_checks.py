"""Pose gate of the cutting node: ROS-free checks of incoming keratome poses.

The node turns each geometry_msgs/PoseStamped into a :class:`PoseSample` and asks a
:class:`PoseGate` whether it may reach the solver. Everything here is plain Python + numpy, so
it is tested without ``rclpy.init``. Times are integer nanoseconds of the ROS clock in the
message stamp; model time (s) counts from the first accepted pose after a reset.
"""
import math
from dataclasses import dataclass

import numpy as np

from corneal_cut_sim.errors import InputError
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.scenario.keratome import quaternion_to_matrix

#: every reason a pose can be refused, in the order diagnostics list them
REASONS = (
    "non_finite",            # NaN or Inf in position or orientation
    "bad_stamp",             # nanosec outside [0, 1e9)
    "non_unit_quaternion",   # |q| off 1 by more than the tolerance
    "wrong_frame",           # header.frame_id is not the node's frame_id
    "stamp_not_increasing",  # stamp equal to or before the last accepted pose's
    "too_fast",              # implied blade speed above max_blade_speed
    "rotation_too_fast",     # implied angular speed above max_angular_speed
    "inside_tissue",         # first pose after a reset puts the blade inside the tissue
    "queue_full",            # the FIFO in front of the solver was full
    "reset",                 # queued, then discarded by a ~/reset call
    "deactivated",           # queued, then discarded by the managed node's deactivate
    "solver_error",          # the solver refused or blew up (the model is reset then)
)


class PoseRejected(InputError):
    """A pose refused by the gate: ``reason`` is one of :data:`REASONS`, str() says why."""

    def __init__(self, reason, message):
        assert reason in REASONS, reason
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class PoseSample:
    """One pose as received. stamp_ns: header stamp (int ns); position (3,) m; quaternion (4,)
    (x, y, z, w); received_ns: monotonic receive time (int ns), for latency only."""

    stamp_ns: int
    frame_id: str
    position: np.ndarray
    quaternion: np.ndarray
    received_ns: int = 0


@dataclass(frozen=True)
class AcceptedPose:
    """A pose the solver may take. t_s: model time (s) since the first pose after a reset;
    tip (3,) m; rotation (3, 3) blade frame in the eye frame; first: place, do not step."""

    sample: PoseSample
    t_s: float
    tip: np.ndarray
    rotation: np.ndarray
    first: bool


def stamp_to_ns(sec, nanosec):
    """builtin_interfaces/Time fields -> int ns. Raises PoseRejected('bad_stamp')."""
    if not 0 <= int(nanosec) < 1_000_000_000:
        raise PoseRejected("bad_stamp", f"stamp nanosec {nanosec} is outside [0, 1e9)")
    return int(sec) * 1_000_000_000 + int(nanosec)


def rotation_angle(r_a, r_b):
    """Angle (rad) of the rotation taking r_a (3, 3) to r_b (3, 3)."""
    c = 0.5 * (float(np.vdot(r_a, r_b)) - 1.0)  # trace(r_a^T r_b)
    return math.acos(min(1.0, max(-1.0, c)))


class PoseGate:
    """Stateful pose checks, in the order of :data:`REASONS`.

    frame_id: required header.frame_id; max_speed_m_s: largest blade-tip speed (m/s);
    max_angular_speed_rad_s: largest rotation rate (rad/s); quaternion_tol: allowed | |q| - 1 |;
    max_time_gap_s: the model advances at most this much between two accepted poses (a longer
    pause in the input is skipped, see :attr:`skipped_s`). Speeds are checked over the model
    interval, so the solver never sees a faster blade.

    :meth:`check` does not change the state; call :meth:`commit` once the solver took the pose.
    """

    def __init__(self, frame_id="eye", max_speed_m_s=0.01, max_angular_speed_rad_s=2.0,
                 quaternion_tol=1e-4, max_time_gap_s=0.1):
        for name, v in (("max_speed_m_s", max_speed_m_s),
                        ("max_angular_speed_rad_s", max_angular_speed_rad_s),
                        ("quaternion_tol", quaternion_tol), ("max_time_gap_s", max_time_gap_s)):
            if not (math.isfinite(v) and v > 0):
                raise FEInputError(f"pose gate {name} must be positive and finite, got {v!r}")
        self.frame_id = frame_id
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_angular_speed_rad_s = float(max_angular_speed_rad_s)
        self.quaternion_tol = float(quaternion_tol)
        self.max_time_gap_s = float(max_time_gap_s)
        self.reset()

    def reset(self):
        """Forget the last pose: the next valid one is placed as the first."""
        self.last = None          # AcceptedPose or None
        self.skipped_s = 0.0      # input time not simulated because of max_time_gap_s (s)

    def check_static(self, sample):
        """The checks that need no history (finite, unit quaternion, frame): rotation (3, 3).
        Raises PoseRejected naming the problem."""
        p = np.asarray(sample.position, float)
        q = np.asarray(sample.quaternion, float)
        if p.shape != (3,) or q.shape != (4,):
            raise PoseRejected("non_finite", "pose must have a position (3,) and quaternion (4,)")
        if not all(map(math.isfinite, p.tolist() + q.tolist())):
            raise PoseRejected("non_finite", f"NaN or Inf in pose: position {p.tolist()}, "
                                             f"orientation {q.tolist()}")
        try:
            rot = quaternion_to_matrix(q, tol=self.quaternion_tol)
        except FEInputError as exc:
            raise PoseRejected("non_unit_quaternion",
                               f"{exc} (tolerance {self.quaternion_tol:g})") from None
        if sample.frame_id != self.frame_id:
            raise PoseRejected("wrong_frame", f"pose frame_id {sample.frame_id!r} is not "
                                              f"{self.frame_id!r}")
        return rot

    def check(self, sample):
        """AcceptedPose for a valid sample; raises PoseRejected naming the problem."""
        rot = self.check_static(sample)
        p = np.asarray(sample.position, float)
        last = self.last
        if last is None:
            return AcceptedPose(sample, 0.0, p.copy(), rot, True)
        gap_ns = sample.stamp_ns - last.sample.stamp_ns
        if gap_ns <= 0:
            raise PoseRejected("stamp_not_increasing",
                               f"stamp {sample.stamp_ns * 1e-9:.9f} s is not after the last "
                               f"accepted {last.sample.stamp_ns * 1e-9:.9f} s "
                               f"({'repeated' if gap_ns == 0 else 'backwards'})")
        dt = min(gap_ns * 1e-9, self.max_time_gap_s)
        jump = math.dist(p.tolist(), last.tip.tolist())
        speed = jump / dt
        if speed > self.max_speed_m_s:
            raise PoseRejected("too_fast", f"jump of {jump * 1e3:.4g} mm "
                                           f"in {dt * 1e3:.4g} ms is {speed * 1e3:.4g} mm/s, above "
                                           f"the maximum {self.max_speed_m_s * 1e3:.4g} mm/s")
        omega = rotation_angle(last.rotation, rot) / dt
        if omega > self.max_angular_speed_rad_s:
            raise PoseRejected("rotation_too_fast",
                               f"rotation of {rotation_angle(last.rotation, rot):.4g} rad in "
                               f"{dt * 1e3:.4g} ms is {omega:.4g} rad/s, above the maximum "
                               f"{self.max_angular_speed_rad_s:.4g} rad/s")
        return AcceptedPose(sample, last.t_s + dt, p.copy(), rot, False)

    def commit(self, accepted):
        """Record a pose the solver took (the reference for the next checks)."""
        if self.last is not None:
            gap = (accepted.sample.stamp_ns - self.last.sample.stamp_ns) * 1e-9
            self.skipped_s += max(0.0, gap - (accepted.t_s - self.last.t_s))
        self.last = accepted


def wrench_about(wrench, tip, reference="frame_origin"):
    """Wrench (6,) [F N, M N m about the tip] -> moment about the frame origin (REP-103
    convention of WrenchStamped: M_o = M_tip + tip x F) or unchanged for 'blade_tip'."""
    w = np.asarray(wrench, float).copy()
    if reference == "frame_origin":
        w[3:] += np.cross(np.asarray(tip, float), w[:3])
    elif reference != "blade_tip":
        raise FEInputError(f"wrench reference must be 'frame_origin' or 'blade_tip', "
                           f"got {reference!r}")
    return w


class LatencyWindow:
    """Receive-to-publish latencies (s) of the poses since the last :meth:`take`."""

    def __init__(self):
        self._values = []

    def add(self, seconds):
        self._values.append(float(seconds))

    def take(self):
        """(count, p50 s, p99 s, max s) and clear; NaNs when empty."""
        v, self._values = self._values, []
        if not v:
            return 0, math.nan, math.nan, math.nan
        a = np.asarray(v)
        return len(a), float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())
