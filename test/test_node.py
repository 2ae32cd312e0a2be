"""The cutting node (mode exact) over real DDS, in-process: one node and one tester node per module, spun by
an executor thread; the session is reset before each test. Simulated time stays tiny (poses
0.2 ms apart): the realtime preset runs at a small fraction of real time on this machine.

An exception in the executor thread (any callback) or in the node's solver worker fails the
running test at its next wait, with that exception, instead of showing up as a timeout."""
import math
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from deps import require

rclpy = require("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from corneal_cut_sim.fe.errors import InstabilityError  # noqa: E402
from corneal_cut_sim.fe.kernels import CK_DTCRIT  # noqa: E402
from corneal_cut_sim.node import PARAMETERS, POSE_TOPIC, CuttingNode  # noqa: E402
from corneal_cut_sim.node_checks import REASONS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
S2 = math.sqrt(0.5)
Q_DOWN = (0.0, S2, 0.0, S2)      # blade +x pointing down (-z): rotation +90 deg about y
Z_ABOVE = 0.69e-3 + 1.0e-3       # tip 1 mm above the apex (outside the tissue), m
DT_NS = 200_000                  # 0.2 ms between poses
V = 1e-3                         # 1 mm/s downwards
#: a device base frame known to the module's node by parameter: origin (10, 0, 2) mm in the
#: eye frame, axes turned +90 deg about z
BASE_FRAME = "PSM1_base"
BASE_TO_EYE = (0.01, 0.0, 0.002, 0.0, 0.0, S2, S2)
WAIT_S = 90.0                    # generous: the machine is shared and the FE is slow
HOLD_S = 10 * WAIT_S             # the longest a held solver step waits for its release


def pose_msg(stamp_ns, z=Z_ABOVE, q=Q_DOWN, frame="eye", x=0.0):
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    m.pose.position.x, m.pose.position.z = float(x), float(z)
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
     m.pose.orientation.w) = (float(v) for v in q)
    return m


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


class ThreadError(AssertionError):
    """An exception raised in the executor thread or the node's worker during a test."""


#: (thread, exception) raised in a background thread of the harness and not yet reported
THREAD_ERRORS = []


def raise_thread_errors():
    """Fail with the first exception a background thread raised (and forget them all)."""
    if THREAD_ERRORS:
        (where, exc), rest = THREAD_ERRORS[0], len(THREAD_ERRORS) - 1
        THREAD_ERRORS.clear()
        raise ThreadError(f"exception in the {where} thread: {exc!r}"
                          + (f" (and {rest} more)" if rest else "")) from exc


def wait_for(pred, timeout=WAIT_S, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        raise_thread_errors()
        if pred():
            return
        time.sleep(0.005)
    raise_thread_errors()
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Spy:
    """Records every pose the session gets; can override the returned wrench, raise, or hold
    the solver: with ``hold`` an unset threading.Event, a step waits for it to be set (the
    worker is then busy and poses queue up); ``held`` is set while a step waits."""

    def __init__(self, session):
        self.calls, self.returned = [], []
        self.override = self.raise_next = self.hold = None
        self.held = threading.Event()
        adv, place = session.advance_to_pose, session.place_blade

        def advance_to_pose(t, tip, rotation):
            self.calls.append(("advance", t, np.array(tip, float), np.array(rotation, float)))
            if self.hold is not None:
                self.held.set()
                # as long as the test may take to queue its poses (one round trip each, slow
                # on a loaded machine); a test that fails first releases it at teardown
                released = self.hold.wait(HOLD_S)
                self.held.clear()
                assert released, "the test never released the held solver step"
            if self.raise_next is not None:
                exc, self.raise_next = self.raise_next, None
                raise exc
            w = adv(t, tip, rotation)
            self.returned.append(w)
            return self.override if self.override is not None else w

        def place_blade(tip, rotation):
            self.calls.append(("place", 0.0, np.array(tip, float), np.array(rotation, float)))
            return place(tip, rotation)

        session.advance_to_pose, session.place_blade = advance_to_pose, place_blade


class Harness:
    def __init__(self):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = CuttingNode(context=self.ctx, parameter_overrides=[
            Parameter("diagnostics_rate_hz", value=20.0), Parameter("marker_rate_hz", value=20.0),
            Parameter("queue_capacity", value=30), Parameter("mode", value="exact"),
            Parameter(f"frames.{BASE_FRAME}.to_eye", value=list(BASE_TO_EYE))])
        self.spy = Spy(self.node.session)
        self.closing = False
        process = self.node._process

        def process_or_record(sample):  # the worker survives, the test fails at its next wait
            try:
                process(sample)
            except BaseException as exc:
                THREAD_ERRORS.append(("solver worker", exc))
        self.node._process = process_or_record
        t = self.tester = rclpy.create_node("node_tester", context=self.ctx)
        self.lock = threading.Lock()
        self.wrenches, self.markers, self.diags = [], [], []

        def keep(store):
            def cb(msg):
                with self.lock:
                    store.append((time.perf_counter(), msg))
            return cb

        t.create_subscription(WrenchStamped, "/keratome/tissue_cf", keep(self.wrenches), 1000)
        t.create_subscription(MarkerArray, "/cornea/markers", keep(self.markers), 100)
        t.create_subscription(DiagnosticArray, "/diagnostics", keep(self.diags), 100)
        self.pub = t.create_publisher(PoseStamped, POSE_TOPIC, 1000)   # reliable
        self.pub_be = t.create_publisher(PoseStamped, POSE_TOPIC, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.clock_pub = t.create_publisher(Clock, "/clock", 10)
        self.reset_client = t.create_client(Trigger, "/cutting_node/reset")
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(t)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        wait_for(lambda: self.pub.get_subscription_count() >= 1
                 and self.pub_be.get_subscription_count() >= 1
                 and t.count_publishers("/keratome/tissue_cf") >= 1
                 and self.reset_client.service_is_ready(), 30, "discovery")
        self.next_stamp = 1_000_000_000_000  # 1000 s

    def _spin(self):
        """Spin until close(); a callback's exception is recorded (the test waiting fails with
        it) and spinning goes on, so later tests still have a working node."""
        while not self.closing:
            try:
                self.ex.spin()
            except BaseException as exc:
                if self.closing:  # shutdown while spinning
                    return
                THREAD_ERRORS.append(("executor", exc))
            else:
                return

    def fresh(self):
        """Reset the node and forget what was received: the next pose is a first pose."""
        self.node.reset()
        self.node._log_state.clear()
        self.spy.calls.clear()
        self.spy.returned.clear()
        self.spy.override = self.spy.raise_next = self.spy.hold = None
        raise_thread_errors()
        with self.lock:
            self.wrenches.clear()
            self.markers.clear()
            self.diags.clear()
        self.base_rejected = dict(self.node.rejected)
        self.base_accepted = self.node.accepted
        self.base_received = self.node.received

    def stamps(self, n):
        """n fresh increasing stamps (ns), DT_NS apart."""
        out = [self.next_stamp + k * DT_NS for k in range(n)]
        self.next_stamp += n * DT_NS + 1_000_000_000
        return out

    def publish(self, msgs):
        """Publish the pose messages in order on the reliable publisher."""
        for m in msgs:
            self.pub.publish(m)

    def rejected(self, reason):
        return self.node.rejected[reason] - self.base_rejected[reason]

    def wait_wrenches(self, n, timeout=WAIT_S):
        wait_for(lambda: len(self.wrenches) >= n, timeout, f"{n} wrenches")
        time.sleep(0.05)
        with self.lock:
            return [m for _, m in self.wrenches]

    def close(self):
        self.closing = True
        self.ex.shutdown()
        self.node.destroy_node()
        self.tester.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def h():
    harness = Harness()
    yield harness
    harness.close()


@pytest.fixture
def fresh(h):
    h.fresh()
    yield h
    if h.spy.hold is not None:  # a test that failed while the solver was held releases it
        h.spy.hold.set()
    raise_thread_errors()  # one a test did not wait for fails it at teardown


def valid_sequence(h, n, z0=Z_ABOVE):
    """n valid poses moving down at 1 mm/s from z0: (stamps, messages)."""
    st = h.stamps(n)
    return st, [pose_msg(s, z0 - V * (s - st[0]) * 1e-9) for s in st]


def assert_solver_saw_only_valid_poses(h):
    for kind, t, tip, rot in h.spy.calls:
        assert np.all(np.isfinite(tip)) and np.all(np.isfinite(rot)) and math.isfinite(t), kind
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-6)


# -- the contract -----------------------------------------------------------------------------
def test_one_wrench_per_pose_same_stamp_and_frame(fresh):
    h = fresh
    st, msgs = valid_sequence(h, 6)
    sent = []
    for k, m in enumerate(msgs):  # both QoS kinds of publisher reach the node
        (h.pub if k % 2 == 0 else h.pub_be).publish(m)
        sent.append(time.perf_counter())
        time.sleep(0.002)
    got = h.wait_wrenches(6)
    assert [stamp_ns(w.header) for w in got] == st
    assert {w.header.frame_id for w in got} == {"eye"}
    with h.lock:
        lat = [t - sent[k] for k, (t, _) in enumerate(h.wrenches)]
    print(f"pose -> wrench latency (s, includes queueing): {np.round(lat, 4).tolist()}")
    kinds = [c[0] for c in h.spy.calls]
    assert kinds == ["place"] + ["advance"] * 5
    np.testing.assert_allclose([c[1] for c in h.spy.calls[1:]],
                               [(s - st[0]) * 1e-9 for s in st[1:]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(h.spy.calls[-1][2], [0, 0, msgs[-1].pose.position.z])
    assert h.node.accepted - h.base_accepted == 6
    assert sum(h.rejected(r) for r in REASONS) == 0


def test_rerun_recording_of_the_node(fresh, tmp_path):
    """rerun_path on: the worker logs every accepted pose (scalars) and meshes at the marker
    rate; finished on shutdown (close_recording, called by destroy_node). The module node's
    recorder is switched on here as the parameter would at start-up."""
    require("rerun")
    from corneal_cut_sim.recording import read_rrd
    h = fresh
    path = tmp_path / "node.rrd"
    h.node.p["rerun_path"] = str(path)
    try:
        h.node.recorder, h.node._rec_t0_ns = h.node._make_recorder(), None
        st, msgs = valid_sequence(h, 5)
        h.publish(msgs)
        got = h.wait_wrenches(5)
        assert h.node.close_recording() is None
    finally:
        h.node.p["rerun_path"], h.node.recorder = "", None
    rrd = read_rrd(path)
    for ent in ("eye/surface", "eye/blade", "eye/iop", "force/simulated", "wrench/force",
                "wrench/torque", "cut/deleted_elements"):
        assert ent in rrd, ent
    f = rrd["force/simulated"]
    assert len(f["sim_time_s"]) == len(got) == 5
    np.testing.assert_allclose(f["sim_time_s"], [(s - st[0]) * 1e-9 for s in st], atol=1e-12)
    assert np.all(np.diff(f["sim_time_s"]) > 0)
    # the published force is the tissue's on the blade; the recording's torque is about the tip
    wf = np.array(rrd["wrench/force"]["Scalars:scalars"])
    np.testing.assert_allclose(wf, [[w.wrench.force.x, w.wrench.force.y, w.wrench.force.z]
                                    for w in got], rtol=1e-9, atol=1e-15)
    assert len(rrd["eye/surface"]["sim_time_s"]) >= 1


def test_rerun_missing_refuses_the_parameter(h, monkeypatch):
    from corneal_cut_sim import recording
    from corneal_cut_sim.errors import InputError

    def missing():
        raise recording.RerunUnavailable("rerun recording needs rerun-sdk >= 0.41")
    monkeypatch.setattr(recording, "import_rerun", missing)
    monkeypatch.setitem(h.node.p, "rerun_path", "x.rrd")
    with pytest.raises(InputError, match="rerun_path.*rerun-sdk"):
        h.node._make_recorder()


def test_torque_is_about_the_frame_origin(fresh):
    """The session's wrench about the tip, F = (0.1, -0.2, 0.3) N, M_tip = (1e-4, 2e-4, -3e-4)
    N m, with the tip at r = (1 mm, 0, 1.6898 mm) (the second pose: 1.69 mm less 0.2 ms at
    1 mm/s). About the frame origin M = M_tip + r x F, by hand:
    r x F = (r_y F_z - r_z F_y, r_z F_x - r_x F_z, r_x F_y - r_y F_x)
          = (0 - 1.6898e-3 (-0.2), 1.6898e-3 (0.1) - 1e-3 (0.3), 1e-3 (-0.2) - 0)
          = (3.3796e-4, -1.3102e-4, -2e-4) N m."""
    h = fresh
    st = h.stamps(2)
    msgs = [pose_msg(s, Z_ABOVE - V * (s - st[0]) * 1e-9, x=1e-3) for s in st]
    assert msgs[1].pose.position.z == pytest.approx(1.6898e-3, abs=1e-15)
    h.spy.override = np.array([0.1, -0.2, 0.3, 1e-4, 2e-4, -3e-4])
    h.publish(msgs)
    w = h.wait_wrenches(2)[1].wrench
    np.testing.assert_allclose(h.spy.calls[-1][2], [1e-3, 0.0, 1.6898e-3], atol=1e-15)
    got = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
    expect = [0.1, -0.2, 0.3, 1e-4 + 3.3796e-4, 2e-4 - 1.3102e-4, -3e-4 - 2e-4]
    np.testing.assert_allclose(got, expect, rtol=1e-9, atol=1e-15)


def test_pose_in_a_configured_frame_is_transformed_and_answered(fresh):
    """Blade tip down in PSM1_base at (0, 0, z - 2 mm): in the eye frame the tip is at
    (10, 0, z) mm (the base's origin plus its z axis, which is the eye's), the blade frame
    turned by Rz(90 deg): by hand R_eye = Rz90 R_base."""
    h = fresh
    st = h.stamps(3)
    z = [Z_ABOVE - V * k * DT_NS * 1e-9 for k in range(3)]
    h.publish([pose_msg(s, zk - 0.002, frame=BASE_FRAME) for s, zk in zip(st, z)])
    got = h.wait_wrenches(3)
    assert [stamp_ns(w.header) for w in got] == st and {w.header.frame_id for w in got} == {"eye"}
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    r_base = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # Q_DOWN
    for (kind, _, tip, rot), zk in zip(h.spy.calls, z):
        np.testing.assert_allclose(tip, [0.01, 0.0, zk], atol=1e-15)
        np.testing.assert_allclose(rot, rz90 @ r_base, atol=1e-12)
    assert h.rejected("wrong_frame") == 0


def test_pose_in_an_unknown_frame_is_rejected_naming_the_parameter(fresh, capfd):
    h = fresh
    st = h.stamps(2)
    h.publish([pose_msg(st[0], frame="base"), pose_msg(st[1])])
    got = h.wait_wrenches(1)
    assert [stamp_ns(w.header) for w in got] == [st[1]]
    assert h.rejected("wrong_frame") == 1 and len(h.spy.calls) == 1
    assert "frames.base.to_eye" in capfd.readouterr().err


class FakeTfBuffer:
    """tf2_ros.Buffer's lookup_transform for one frame (tf2_ros is not in the pip wheels):
    ``camera`` 5 mm along x of the eye frame, unrotated; any other frame raises as tf2 does."""

    def __init__(self):
        self.calls = []

    def lookup_transform(self, target, source, time, timeout):
        from geometry_msgs.msg import TransformStamped
        self.calls.append((target, source, time.nanoseconds, timeout.nanoseconds))
        if source != "camera":
            raise LookupError(f"{source} does not exist")  # tf2's LookupException
        t = TransformStamped()
        t.transform.translation.x = 0.005
        t.transform.rotation.w = 1.0
        return t


def test_tf2_path_looks_up_the_pose_frame_at_its_stamp(fresh):
    h = fresh
    buf = FakeTfBuffer()
    h.node._tf_buffer = buf
    try:
        st = h.stamps(3)
        h.publish([pose_msg(st[0], frame="camera"), pose_msg(st[1], frame="nowhere"),
                   pose_msg(st[2], Z_ABOVE - V * 2 * DT_NS * 1e-9, frame="camera")])
        got = h.wait_wrenches(2)
    finally:
        h.node._tf_buffer = None
    assert [stamp_ns(w.header) for w in got] == [st[0], st[2]]
    assert [c[1:3] for c in buf.calls] == [("camera", st[0]), ("nowhere", st[1]),
                                           ("camera", st[2])]
    assert {c[0] for c in buf.calls} == {"eye"}
    assert buf.calls[0][3] == int(h.node.p["tf_timeout_s"] * 1e9)
    np.testing.assert_allclose(h.spy.calls[0][2], [0.005, 0.0, Z_ABOVE], atol=1e-15)
    assert h.rejected("wrong_frame") == 1


def test_wrench_in_the_tip_frame(fresh):
    """wrench_frame tip_frame_id: tip down, the eye-frame force (0.1, -0.2, 0.3) N and moment
    about the tip (1e-4, 2e-4, -3e-4) N m read R^T F = (-0.3, -0.2, 0.1) N and
    R^T M = (3e-4, 2e-4, 1e-4) N m in keratome_tip (x_blade = -z_eye, y = y, z_blade = x_eye),
    whatever the tip's position."""
    h = fresh
    h.spy.override = np.array([0.1, -0.2, 0.3, 1e-4, 2e-4, -3e-4])
    h.node.wrench_frame_id = h.node.p["tip_frame_id"]
    try:
        st, msgs = valid_sequence(h, 2)
        h.publish(msgs)
        got = h.wait_wrenches(2)
    finally:
        h.node.wrench_frame_id = h.node.frame_id
    w = got[1].wrench
    assert got[1].header.frame_id == "keratome_tip"
    np.testing.assert_allclose([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y,
                                w.torque.z], [-0.3, -0.2, 0.1, 3e-4, 2e-4, 1e-4], atol=1e-15)


# -- bad input: for each, no wrench, counted, logged, solver untouched, node still serves ------
BAD = {
    "nan_position": (lambda s: pose_msg(s, z=math.nan), "non_finite"),
    "inf_orientation": (lambda s: pose_msg(s, q=(0.0, math.inf, 0.0, 1.0)), "non_finite"),
    "non_unit_quaternion": (lambda s: pose_msg(s, q=(0.0, 0.9, 0.0, 0.9)), "non_unit_quaternion"),
    "wrong_frame": (lambda s: pose_msg(s, frame="unknown_base"), "wrong_frame"),
    "too_fast": (lambda s: pose_msg(s, z=Z_ABOVE - 1e-3), "too_fast"),  # 1 mm in 0.2 ms
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_pose_is_rejected_and_node_keeps_serving(fresh, case, capfd):
    h = fresh
    make, reason = BAD[case]
    st = h.stamps(3)
    h.pub.publish(pose_msg(st[0]))
    h.pub.publish(make(st[1]))
    h.pub.publish(pose_msg(st[2], Z_ABOVE - V * 2 * DT_NS * 1e-9))
    got = h.wait_wrenches(2)
    assert [stamp_ns(w.header) for w in got] == [st[0], st[2]]
    assert h.rejected(reason) == 1
    assert sum(h.rejected(r) for r in REASONS) == 1
    assert len(h.spy.calls) == 2
    assert_solver_saw_only_valid_poses(h)
    err = capfd.readouterr().err
    assert re.search(rf"rejected pose at stamp [\d.]+ s \[{reason}\]", err), err[-2000:]


def test_stamps_backwards_or_repeated_are_rejected(fresh):
    h = fresh
    st = h.stamps(3)
    h.pub.publish(pose_msg(st[1]))
    h.pub.publish(pose_msg(st[1]))          # repeat
    h.pub.publish(pose_msg(st[0]))          # backwards
    h.pub.publish(pose_msg(st[2]))
    got = h.wait_wrenches(2)
    assert [stamp_ns(w.header) for w in got] == [st[1], st[2]]
    assert h.rejected("stamp_not_increasing") == 2
    assert [c[0] for c in h.spy.calls] == ["place", "advance"]


def test_first_pose_inside_the_tissue_is_rejected(fresh):
    h = fresh
    st = h.stamps(2)
    assert h.node.session.blade_inside(np.array([0.0, 0.0, 0.3e-3]),
                                       np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float))
    h.pub.publish(pose_msg(st[0], z=0.3e-3))  # the tip inside the cornea at the apex
    h.pub.publish(pose_msg(st[1]))            # then a valid first pose
    got = h.wait_wrenches(1)
    assert [stamp_ns(w.header) for w in got] == [st[1]]
    assert h.rejected("inside_tissue") == 1
    assert [c[0] for c in h.spy.calls] == ["place"]


def test_burst_at_10_khz_every_pose_answered_or_counted(fresh):
    h = fresh
    n = 150
    st = [h.next_stamp + k * 100_000 for k in range(n)]  # 0.1 ms apart
    h.next_stamp = st[-1] + 1_000_000_000
    for s in st:
        h.pub.publish(pose_msg(s, Z_ABOVE - V * (s - st[0]) * 1e-9))
    node = h.node
    seen = []  # (received, closed) samples; done when the node's books close and stay closed

    def drained():
        received = node.received - h.base_received
        closed = (node.accepted - h.base_accepted) + sum(h.rejected(r) for r in REASONS) \
            == received and not node._queue
        seen.append((time.monotonic(), received, closed))
        recent = [x for x in seen if x[0] > seen[-1][0] - 0.5]
        return received == n and closed or (closed and seen[-1][0] - seen[0][0] > 5.0
                                             and len({x[1] for x in recent}) == 1)
    wait_for(drained, what="burst drained")
    received = node.received - h.base_received
    if received < n:  # best-effort transport may lose poses before the node sees them
        print(f"warning: DDS delivered {received} of {n} burst poses to the node")
    assert received > n // 2
    accepted = node.accepted - h.base_accepted
    got = h.wait_wrenches(accepted)
    stamps = [stamp_ns(w.header) for w in got]
    assert len(got) == accepted
    assert stamps == sorted(set(stamps)) and set(stamps) <= set(st)
    assert h.rejected("queue_full") == received - accepted  # some or none: machine speed
    print(f"burst of {n} poses at 10 kHz: {accepted} answered, {received - accepted} rejected "
          "queue_full")
    assert_solver_saw_only_valid_poses(h)


def test_queue_full_while_the_solver_is_busy(fresh):
    """The solver held in a step: the queue_capacity poses behind it wait, the next ones are
    rejected queue_full; released, every queued pose is answered in order. Poses are sent one
    at a time, each once the node has received the last, so nothing depends on speed."""
    h = fresh
    cap = h.node.p["queue_capacity"]
    extra = 3
    st, msgs = valid_sequence(h, 2 + cap + extra)
    h.spy.hold = threading.Event()
    h.pub.publish(msgs[0])              # the first pose: placed, not held
    h.wait_wrenches(1)
    h.pub.publish(msgs[1])              # the worker takes it and is held in the step
    wait_for(h.spy.held.is_set, what="the solver held in a step")
    for k, m in enumerate(msgs[2:]):
        h.pub.publish(m)
        wait_for(lambda: h.node.received - h.base_received == 3 + k, what=f"pose {k + 2} received")
    assert len(h.node._queue) == cap
    assert h.rejected("queue_full") == extra
    assert sum(h.rejected(r) for r in REASONS) == extra
    h.spy.hold.set()
    got = h.wait_wrenches(2 + cap)
    assert [stamp_ns(w.header) for w in got] == st[:2 + cap]
    assert h.node.accepted - h.base_accepted == 2 + cap


def test_exception_in_a_callback_fails_the_waiting_test(fresh):
    """A callback that raises in the executor thread, or a solver step that raises something
    the node does not handle, fails the test waiting with that exception (not a timeout), and
    the harness keeps serving."""
    h = fresh

    def boom():
        timer.cancel()
        raise RuntimeError("callback boom")
    timer = h.tester.create_timer(0.01, boom)
    try:
        with pytest.raises(ThreadError, match="executor.*callback boom"):
            wait_for(lambda: False, what="nothing")
    finally:
        h.tester.destroy_timer(timer)
    st, msgs = valid_sequence(h, 3)
    h.spy.raise_next = RuntimeError("worker boom")
    h.publish(msgs[:2])
    with pytest.raises(ThreadError, match="solver worker.*worker boom"):
        h.wait_wrenches(2)
    h.pub.publish(msgs[2])
    assert stamp_ns(h.wait_wrenches(2)[-1].header) == st[2]   # both threads still serve


def test_publisher_of_wrong_type_on_pose_topic(fresh):
    h = fresh
    ctx = Context()
    rclpy.init(context=ctx)
    other = rclpy.create_node("wrong_type_talker", context=ctx)
    try:
        pub = other.create_publisher(String, POSE_TOPIC, 10)
        for _ in range(5):
            pub.publish(String(data="not a pose"))
        wait_for(lambda: h.node.foreign_publishers >= 1, 30, "foreign publisher counted")
        st, msgs = valid_sequence(h, 2)
        h.publish(msgs)
        assert [stamp_ns(w.header) for w in h.wait_wrenches(2)] == st
        wait_for(lambda: any(kv.key == "foreign_type_publishers" and kv.value != "0"
                             for _, d in list(h.diags) for kv in d.status[0].values), 30,
                 "diagnostics reporting the foreign publisher")
    finally:
        other.destroy_node()
        rclpy.shutdown(context=ctx)


def test_solver_failure_is_counted_and_model_reset(fresh):
    h = fresh
    st, msgs = valid_sequence(h, 3)
    h.spy.raise_next = InstabilityError("test blow-up")
    h.pub.publish(msgs[0])
    h.pub.publish(msgs[1])   # raises in the solver: rejected, model reset (queue discarded)
    wait_for(lambda: h.rejected("solver_error") == 1, what="the solver failure")
    h.pub.publish(msgs[2])   # so this one is placed as a first pose
    got = h.wait_wrenches(2)
    assert [stamp_ns(w.header) for w in got] == [st[0], st[2]]
    assert h.rejected("solver_error") == 1
    assert [c[0] for c in h.spy.calls] == ["place", "advance", "place"]
    assert "test blow-up" in h.node.diagnostics()["last_error"]
    wait_for(lambda: any(m.markers[0].action == Marker.DELETEALL for _, m in list(h.markers)),
             10, "DELETEALL after the failure")
    wait_for(lambda: any(d.status[3].level == DiagnosticStatus.ERROR
                         and "test blow-up" in d.status[3].message for _, d in list(h.diags)),
             10, "the solver status at ERROR")
    h.node.reset()  # ~/reset acknowledges the failure
    assert h.node.last_error == ""
    n = len(h.diags)
    wait_for(lambda: len(h.diags) > n + 1, 10, "a report after the reset")
    assert h.diags[-1][1].status[3].level == DiagnosticStatus.OK


# -- reset, markers, diagnostics, clock ---------------------------------------------------------
def test_reset_service(fresh):
    h = fresh
    st, msgs = valid_sequence(h, 2)
    h.publish(msgs)
    h.wait_wrenches(2)
    fut = h.reset_client.call_async(Trigger.Request())
    wait_for(fut.done, 30, "reset response")
    assert fut.result().success and "restored" in fut.result().message
    assert h.node.session.time == 0.0
    wait_for(lambda: any(m.markers[0].action == Marker.DELETEALL for _, m in list(h.markers)),
             10, "DELETEALL")
    # after the reset a pose far from the last one is a first pose, not a too-fast jump
    s = h.stamps(1)[0]
    h.pub.publish(pose_msg(s, z=Z_ABOVE + 2e-3, x=1e-3))
    assert stamp_ns(h.wait_wrenches(3)[2].header) == s
    assert h.spy.calls[-1][0] == "place"


def test_markers(fresh):
    h = fresh
    st, msgs = valid_sequence(h, 2)
    h.publish(msgs)
    h.wait_wrenches(2)

    def latest():
        for _, arr in reversed(list(h.markers)):
            if arr.markers and arr.markers[0].action == Marker.ADD \
                    and stamp_ns(arr.markers[0].header) == st[-1]:
                return arr
    wait_for(lambda: latest() is not None, 10, "markers of the last pose")
    arr = latest()
    assert [(m.ns, m.id, m.type) for m in arr.markers] == [
        ("cornea_surface", 0, Marker.TRIANGLE_LIST), ("cornea_cut", 0, Marker.TRIANGLE_LIST),
        ("keratome", 0, Marker.TRIANGLE_LIST)]
    surf, cut, blade = arr.markers
    assert {m.header.frame_id for m in arr.markers} == {"eye"}
    assert len(surf.points) > 1000 and len(surf.points) % 3 == 0
    assert len(surf.colors) == len(surf.points) and len(cut.points) == 0
    z = np.array([p.z for p in blade.points])
    assert z.min() == pytest.approx(msgs[-1].pose.position.z, abs=1e-9)  # the tip is lowest
    xyz = np.array([[p.x, p.y, p.z] for p in surf.points])
    assert np.all(np.isfinite(xyz)) and xyz[:, 2].max() == pytest.approx(0.69e-3, rel=0.05)


def test_diagnostics(fresh):
    h = fresh
    st, msgs = valid_sequence(h, 3)
    h.pub.publish(pose_msg(st[0], frame="unknown_base"))
    h.publish(msgs)
    h.wait_wrenches(3)

    def values():
        for _, d in reversed(list(h.diags)):
            v = {kv.key: kv.value for st in d.status for kv in st.values}
            if v.get("rejected.wrong_frame") not in (None, str(h.base_rejected["wrong_frame"])) \
                    and v.get("poses_accepted") == str(h.base_accepted + 3) \
                    and float(v["model_time_s"]) > 0:
                return d, v
    wait_for(lambda: values() is not None, 10, "diagnostics with the rejection")
    arr, v = values()
    names = [st.name for st in arr.status]
    assert names == [f"cutting_node: {n}" for n in ("input", "input rate", "input stamps",
                                                    "solver", "output")]
    assert {st.hardware_id for st in arr.status} == {"corneal_cut_sim"}
    # the rejection set WARN in the report of its window (or a later one in which the last
    # poses came), the solver is fine
    assert any(d.status[0].level == DiagnosticStatus.WARN and "wrong_frame: 1" in
               d.status[0].message for _, d in list(h.diags))
    assert arr.status[3].level == DiagnosticStatus.OK
    for key in ("real_time_factor", "solver_step_s", "kinetic_to_internal_energy",
                "deleted_elements", "queue_length", "latency_p99_s", "model_time_s"):
        assert key in v, key
    assert all(f"rejected.{r}" in v for r in REASONS)
    # full stable steps, not cut to the pose interval: the model is within a step of the pose
    step = float(v["solver_step_s"])
    full = h.node.session.solver.safety * h.node.session.solver.clock[CK_DTCRIT]
    assert 0 < step <= full * (1 + 1e-9)
    assert 0 <= 2 * DT_NS * 1e-9 - float(v["model_time_s"]) < step
    assert int(v["deleted_elements"]) == 0
    rtf = float(h.node.diagnostics()["real_time_factor_total"])
    print(f"solver real-time factor (simulated s per wall s stepping): {rtf:.4g}")


def test_use_sim_time_is_honoured(fresh):
    h = fresh
    node = h.node
    node.set_parameters([Parameter("use_sim_time", value=True)])
    try:
        t_clock = [42.5]
        stop = threading.Event()

        def tick():
            while not stop.is_set():
                c = Clock()
                c.clock.sec, c.clock.nanosec = int(t_clock[0]), int(t_clock[0] % 1 * 1e9)
                h.clock_pub.publish(c)
                t_clock[0] += 0.05
                time.sleep(0.02)
        th = threading.Thread(target=tick, daemon=True)
        th.start()
        try:
            wait_for(lambda: 42e9 < node.get_clock().now().nanoseconds < 1e12, 20,
                     "node clock on /clock")
            wait_for(lambda: any(40 <= d.header.stamp.sec < 1000 for _, d in list(h.diags)), 20,
                     "diagnostics stamped with sim time")
        finally:
            stop.set()
            th.join()
    finally:
        node.set_parameters([Parameter("use_sim_time", value=False)])
    assert node.get_clock().now().nanoseconds > 1e15  # back on the wall clock


# -- parameters ---------------------------------------------------------------------------------
def test_parameters_declared_with_descriptions_and_ranges(h):
    node = h.node
    descs = node.describe_parameters(list(PARAMETERS))
    for d in descs:
        default = PARAMETERS[d.name][0]
        assert d.description, d.name
        if isinstance(default, bool):
            assert d.additional_constraints, d.name
        elif isinstance(default, float):
            assert d.floating_point_range, d.name
        elif isinstance(default, int):
            assert d.integer_range, d.name
        else:
            assert d.additional_constraints or d.name == "frame_id", d.name
    assert not node.set_parameters([Parameter("iop_mmhg", value=18.0)])[0].successful
    assert not node.set_parameters([Parameter("max_blade_speed_mm_s", value=-1.0)])[0].successful
    assert node.set_parameters([Parameter("max_blade_speed_mm_s", value=0.5)])[0].successful
    try:
        assert node.gate.max_speed_m_s == pytest.approx(0.5e-3)
    finally:
        node.set_parameters([Parameter("max_blade_speed_mm_s", value=10.0)])
    assert node.gate.max_speed_m_s == pytest.approx(10e-3)


def test_parameter_file_is_loaded(h):
    ctx = Context()
    rclpy.init(context=ctx, args=["cutting_node", "--ros-args", "--params-file",
                                  str(ROOT / "config" / "cutting_node.yaml"),
                                  "-p", "max_blade_speed_mm_s:=3.0",
                                  "-r", f"{POSE_TOPIC}:=/unused/measured_cp"])
    try:
        node = CuttingNode("cutting_node_params", context=ctx, session=h.node.session)
        try:
            assert node.p["mesh"] == "realtime" and node.p["iop_mmhg"] == 15.0
            assert node.gate.max_speed_m_s == pytest.approx(3e-3)
        finally:
            node.destroy_node()
        from rclpy.exceptions import InvalidParameterValueException
        with pytest.raises(InvalidParameterValueException, match="iop_mmhg"):
            CuttingNode("cutting_node_bad", context=ctx, session=h.node.session,
                        parameter_overrides=[Parameter("iop_mmhg", value=100.0)])
    finally:
        rclpy.shutdown(context=ctx)


def test_frame_parameter_from_a_parameter_file(h, tmp_path):
    """frames.<name>.to_eye is declared for each name the parameter file gives (and read-only);
    a malformed one refuses the start, naming it."""
    path = tmp_path / "frames.yaml"
    path.write_text("/**:\n  ros__parameters:\n    mode: exact\n"
                    "    frames.base.to_eye: [0.001, 0.002, 0.003, 0.0, 0.0, 0.0, 1.0]\n"
                    "    frames.bad.to_eye: [0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]\n")
    ctx = Context()
    rclpy.init(context=ctx, args=["cutting_node", "--ros-args", "--params-file", str(path),
                                  "-r", f"{POSE_TOPIC}:=/unused/measured_cp"])
    try:
        from corneal_cut_sim.errors import InputError
        with pytest.raises(InputError, match=r"frames\.bad\.to_eye.*not unit"):
            CuttingNode("cutting_node_frames_bad", context=ctx, session=h.node.session)
        node = CuttingNode("cutting_node_frames", context=ctx, session=h.node.session,
                           parameter_overrides=[Parameter("frames.bad.to_eye",
                                                          value=[0.0] * 6 + [1.0])])
        try:
            np.testing.assert_allclose(node.frames.lookup("base").translation,
                                       [0.001, 0.002, 0.003])
            assert node.describe_parameters(["frames.base.to_eye"])[0].read_only
            assert sorted(node.frames.to_target) == ["bad", "base", "eye", "world"]
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


# -- msg_docs/ against the running node ---------------------------------------------------------
STANDARD = {"/rosout", "/parameter_events", "/clock", "/tf", "/tf_static"}  # tf: with tf2_msgs
PARAM_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters",
                  "list_parameters", "set_parameters", "set_parameters_atomically",
                  "get_type_description")


def read_msg_docs():
    docs = {}
    for path in sorted((ROOT / "msg_docs").glob("*.md")):
        if path.name == "README.md":
            continue
        text = path.read_text()
        name = re.match(r"# `([^`]+)`", text)
        assert name, f"{path.name}: first line must be # `NAME`"
        rows = dict(re.findall(r"^\| (\w+) \| (.+?) \|$", text, re.M))
        for key in ("kind", "type", "frame", "units", "rate"):
            assert rows.get(key), f"{path.name}: row {key!r} missing"
        assert "QoS" in text, path.name
        qos = re.search(r"^\| QoS \| (.+?) \|$", text, re.M)
        docs[name.group(1)] = dict(rows, qos=qos.group(1) if qos else "", file=path.name)
    return docs


def test_msg_docs_match_the_node(h):
    node, tester = h.node, h.tester
    docs = read_msg_docs()
    index = (ROOT / "msg_docs" / "README.md").read_text()
    name, ns = node.get_name(), node.get_namespace()
    resolve = {n: (f"{ns.rstrip('/')}/{name}/{n[2:]}" if n.startswith("~/") else n) for n in docs}
    actual = {
        "publisher": {n: t for n, t in node.get_publisher_names_and_types_by_node(name, ns)},
        "subscription": {n: t for n, t in node.get_subscriber_names_and_types_by_node(name, ns)},
        "service": {n: t for n, t in node.get_service_names_and_types_by_node(name, ns)},
    }
    actual["publisher"] = {n: t for n, t in actual["publisher"].items() if n not in STANDARD}
    actual["subscription"] = {n: t for n, t in actual["subscription"].items()
                              if n not in STANDARD}
    actual["service"] = {n: t for n, t in actual["service"].items()
                         if not n.endswith(PARAM_SERVICES)}
    for kind in actual:
        documented = {resolve[n]: d["type"].strip("`") for n, d in docs.items()
                      if d["kind"] == kind}
        assert documented == {n: t[0] for n, t in actual[kind].items()}, kind
    for n, d in docs.items():
        if d["kind"] not in ("publisher", "subscription"):
            continue
        assert d["file"] in index and f"`{n}`" in index, f"{d['file']} not in the index"
        infos = (tester.get_publishers_info_by_topic(n) if d["kind"] == "publisher"
                 else tester.get_subscriptions_info_by_topic(n))
        mine = [i for i in infos if i.node_name == name]
        assert len(mine) == 1, n
        handles = node.publishers if d["kind"] == "publisher" else node.subscriptions
        q = next(x for x in handles if x.topic_name == n).qos_profile  # the graph has no depth
        assert q.reliability == mine[0].qos_profile.reliability, n
        words = d["qos"].lower()
        want = ReliabilityPolicy.BEST_EFFORT if "best effort" in words \
            else ReliabilityPolicy.RELIABLE
        assert q.reliability == want, n
        depth = re.search(r"keep last (\d+)", words)
        assert depth and int(depth.group(1)) == q.depth, n


# -- the console entry points -------------------------------------------------------------------
def test_cli_node_refuses_bad_parameter():
    r = subprocess.run([sys.executable, "-m", "corneal_cut_sim", "node", "--ros-args",
                        "-p", "iop_mmhg:=100.0", "-r", "__node:=cutting_node_cli"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "iop_mmhg" in r.stderr


def test_node_process_with_remapping_to_a_haptic_master(h):
    """The README command: the node as its own process, its pose and wrench remapped to a
    dVRK arm's CRTK topics (the wrench to the device's servo_cf), the poses in the arm's base
    frame given on the command line."""
    cmd = [sys.executable, "-m", "corneal_cut_sim", "node", "--ros-args",
           "--params-file", str(ROOT / "config" / "cutting_node.yaml"),
           "-r", "__node:=cutting_node_proc", "-r", f"{POSE_TOPIC}:=/PSM1/measured_cp",
           "-r", "/keratome/tissue_cf:=/PSM1/servo_cf", "-p", "marker_rate_hz:=0.0",
           "-p", f"frames.{BASE_FRAME}.to_eye:=[{', '.join(map(repr, BASE_TO_EYE))}]"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = []
    sub = h.tester.create_subscription(WrenchStamped, "/PSM1/servo_cf", got.append, 100)
    pub = h.tester.create_publisher(PoseStamped, "/PSM1/measured_cp", 100)
    try:
        wait_for(lambda: pub.get_subscription_count() >= 1
                 and h.tester.count_publishers("/PSM1/servo_cf") >= 1
                 or proc.poll() is not None, 120, "the node process")
        assert proc.poll() is None, proc.stdout.read()
        # the subscription is best effort: a pose sent while the match is still forming may be
        # lost, so poses go on (10 ms apart in stamp and wall time) until three are answered
        sent, t0, z = [], h.stamps(1)[0], Z_ABOVE

        def answered():
            sent.append(t0 + len(sent) * 10_000_000)
            pub.publish(pose_msg(sent[-1], z - 0.002 - V * (sent[-1] - t0) * 1e-9,
                                 frame=BASE_FRAME))  # the arm's base frame, as in the README
            time.sleep(0.01)
            return len(got) >= 3 or proc.poll() is not None
        wait_for(answered, WAIT_S, "wrenches on /PSM1/servo_cf")
        assert proc.poll() is None, proc.stdout.read()
        stamps = [stamp_ns(w.header) for w in got]
        assert set(stamps) <= set(sent) and stamps == sorted(stamps)
        assert {w.header.frame_id for w in got} == {"eye"}
        h.next_stamp = sent[-1] + 1_000_000_000
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        h.tester.destroy_subscription(sub)
        h.tester.destroy_publisher(pub)


def test_launch_file_names_the_console_script():
    text = (ROOT / "launch" / "cutting_node.launch.py").read_text()
    assert "executable='cutting_node'" in text and "cutting_node.yaml" in text
    assert re.search(r"['\"]cutting_node\s*=\s*corneal_cut_sim\.node:main['\"]",
                     (ROOT / "setup.py").read_text())
    pytest.importorskip("launch_ros")
    import importlib.util
    spec = importlib.util.spec_from_file_location("launch_file",
                                                  ROOT / "launch" / "cutting_node.launch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.generate_launch_description() is not None


def test_tf_broadcasts_through_a_stand_in_tf2_msgs(fresh, monkeypatch):
    """tf2_msgs is not in the pip wheels: with a record-only stand-in of its TFMessage and of
    the publishers, the node sends the static world -> eye once (the eye_pose_in_world pose)
    and eye -> keratome_tip at each accepted pose, with the pose's stamp and tip."""
    import types

    from corneal_cut_sim import frames
    h = fresh

    class TFMessage:
        def __init__(self, transforms):
            self.transforms = transforms

    msg_mod, pkg = types.ModuleType("tf2_msgs.msg"), types.ModuleType("tf2_msgs")
    msg_mod.TFMessage, pkg.msg = TFMessage, msg_mod
    monkeypatch.setitem(sys.modules, "tf2_msgs", pkg)
    monkeypatch.setitem(sys.modules, "tf2_msgs.msg", msg_mod)
    sent = {}

    class Recorder:
        def __init__(self, topic):
            self.msgs = sent.setdefault(topic, [])

        def publish(self, m):
            self.msgs.append(m)

    monkeypatch.setattr(h.node, "create_publisher", lambda typ, topic, *a, **kw: Recorder(topic))
    monkeypatch.setattr(h.node, "eye_in_world", frames.Transform(
        np.array([0.01, -0.02, 0.03]), np.array([0.0, 0.0, S2, S2])))
    _, tf_pub = h.node._open_tf()
    (static,) = sent["/tf_static"]
    (t,) = static.transforms
    assert (t.header.frame_id, t.child_frame_id) == ("world", "eye")
    tr, ro = t.transform.translation, t.transform.rotation
    assert (tr.x, tr.y, tr.z) == (0.01, -0.02, 0.03)
    np.testing.assert_allclose([ro.x, ro.y, ro.z, ro.w], [0.0, 0.0, S2, S2], atol=1e-15)
    h.node._tf_pub = tf_pub
    try:
        st, msgs = valid_sequence(h, 3)
        h.publish(msgs)
        h.wait_wrenches(3)
    finally:
        h.node._tf_pub = None
    tips = [m.transforms[0] for m in sent["/tf"]]
    assert [stamp_ns(t.header) for t in tips] == st
    assert {(t.header.frame_id, t.child_frame_id) for t in tips} == {("eye", "keratome_tip")}
    for t, m in zip(tips, msgs):
        assert t.transform.translation.z == pytest.approx(m.pose.position.z, abs=1e-15)
        np.testing.assert_allclose([t.transform.rotation.y, t.transform.rotation.w], [S2, S2],
                                   atol=1e-12)
