"""The cutting node in mode teleop over real DDS, in-process, on the half model (a session
passed in): every pose answered at once at 1 kHz, the answer is the local model's formula, the
FE's state equals an exact run of the poses it stepped, stale input fades to zero, a solver
fault gives zero and FAULT, the clamp and the rate limit hold. No timing assertions."""
import math
import threading
import time

import numpy as np
import pytest

from deps import require

rclpy = require("rclpy")

from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from corneal_cut_sim.config import build_config  # noqa: E402
from corneal_cut_sim.fe.errors import InstabilityError  # noqa: E402
from corneal_cut_sim.haptic.local_model import LocalModel  # noqa: E402
from corneal_cut_sim.node import POSE_TOPIC, CuttingNode  # noqa: E402
from corneal_cut_sim.node_checks import wrench_about  # noqa: E402
from corneal_cut_sim.scenario.session import CuttingSession  # noqa: E402
from node_helpers import wait_for  # noqa: E402

S2 = math.sqrt(0.5)
Q_DOWN = (0.0, S2, 0.0, S2)     # blade +x pointing down (-z)
Z0 = 0.69e-3 + 0.2e-3           # tip 0.2 mm above the apex, m
V = 0.5e-3                      # 0.5 mm/s down: 0.3 mm into the tissue in 1 s
DT_NS = 1_000_000               # 1 kHz
#: FE state after teleop vs the exact run of the stepped poses: node positions (m). The same
#: session, the same (time, pose) sequence, one numba thread: expected bit-identical.
STATE_TOL_M = 1e-12


def pose_msg(stamp, z, x=0.0):
    m = PoseStamped()
    m.header.frame_id = "eye"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
    m.pose.position.x, m.pose.position.z = float(x), float(z)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = Q_DOWN
    return m


def stamp_of(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Harness:
    def __init__(self):
        self.session = CuttingSession(build_config(overrides={"half": True}))
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = CuttingNode("cutting_node_teleop", context=self.ctx, session=self.session,
                                parameter_overrides=[
                                    Parameter("mode", value="teleop"),
                                    Parameter("marker_rate_hz", value=0.0),
                                    Parameter("diagnostics_rate_hz", value=20.0),
                                    Parameter("stale_timeout_s", value=0.05),
                                    Parameter("output_ramp_s", value=0.05),
                                    Parameter("max_force_step_n", value=100.0)])
        self.answers = []   # (acc, wrench about the tip, model) per answered pose
        answer = self.node.teleop.answer

        def recorded(sample):
            out = answer(sample)
            self.answers.append(out)
            return out
        self.node.teleop.answer = recorded
        self.node.teleop.worker.history = []   # keep the stepped poses (FEWorker keep_history)
        t = self.tester = rclpy.create_node("teleop_tester", context=self.ctx)
        self.lock = threading.Lock()
        self.wrenches = []
        t.create_subscription(WrenchStamped, "/keratome/tissue_cf", self._keep, 5000)
        self.pub = t.create_publisher(PoseStamped, POSE_TOPIC, 1000)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(t)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        wait_for(lambda: self.pub.get_subscription_count() >= 1
                 and t.count_publishers("/keratome/tissue_cf") >= 1, "discovery", 30)
        self.next_stamp = 1_000_000_000_000

    def _keep(self, msg):
        with self.lock:
            self.wrenches.append(msg)

    def fresh(self):
        self.node.reset()
        time.sleep(0.1)   # any fade of the reset is over
        with self.lock:
            self.wrenches.clear()
        self.answers.clear()

    def stream(self, n, z0=Z0, v=V, rate_hz=1000.0):
        """n poses at rate_hz of wall time, stamped DT_NS apart, moving down at v: stamps."""
        st = [self.next_stamp + k * DT_NS for k in range(n)]
        self.next_stamp += n * DT_NS + 1_000_000_000
        t0 = time.perf_counter()
        for k, s in enumerate(st):
            while time.perf_counter() < t0 + k / rate_hz:
                time.sleep(0.0002)
            self.pub.publish(pose_msg(s, z0 - v * k * DT_NS * 1e-9))
        return st

    def received(self, stamps):
        """The wrenches with these stamps, once all have arrived, in arrival order."""
        want = set(stamps)
        wait_for(lambda: len([w for w in list(self.wrenches) if stamp_of(w) in want])
                 >= len(want), f"{len(want)} wrenches")
        with self.lock:
            return [w for w in self.wrenches if stamp_of(w) in want]

    def idle(self):
        """Wait until the FE worker has stepped the newest pose."""
        w = self.node.teleop.worker
        wait_for(lambda: w.model is not None and self.answers
                 and w.model.stamp_ns == self.answers[-1][0].sample.stamp_ns,
                 "the FE worker to reach the last pose")

    def close(self):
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


@pytest.fixture(scope="module")
def inserted(h):
    """A 1 s insertion at 1 kHz (0.3 mm into the tissue): stamps, wrenches received, answers,
    the FE's stepped poses and its final node positions."""
    h.fresh()
    # a loaded machine may hold the stream back longer than the 0.05 s stale timeout: that
    # fade is tested on its own below, not here
    h.node.set_parameters([Parameter("stale_timeout_s", value=1.0)])
    st = h.stream(1000)
    got = h.received(st)
    h.node.set_parameters([Parameter("stale_timeout_s", value=0.05)])
    h.idle()
    with h.node._model_lock:
        history = list(h.node.teleop.worker.history)
        x = h.session.solver.x.copy()
    return st, got, list(h.answers), history, x


def f_of(msg):
    f = msg.wrench.force
    return np.array([f.x, f.y, f.z])


def test_one_wrench_per_pose_at_1_khz_same_stamps(inserted):
    st, got, answers, history, _ = inserted
    assert [stamp_of(w) for w in got] == st           # every pose, in order, its own stamp
    assert all(w.header.frame_id == "eye" for w in got)
    assert len(answers) == 1000
    assert 2 <= len(history) <= 1000                  # latest pose wins: at most each once
    assert history[0][3] and not any(hh[3] for hh in history[1:])


def test_answer_is_the_local_model_formula(inserted):
    st, got, answers, *_ = inserted
    n_model = 0
    for (acc, w_tip, model), msg in zip(answers, got):
        expected = np.zeros(6) if model is None else model.evaluate(acc.tip)
        np.testing.assert_allclose(w_tip, expected, rtol=0, atol=1e-15)
        w = wrench_about(expected, acc.tip)            # the published moment: frame origin
        np.testing.assert_allclose(f_of(msg), w[:3], rtol=0, atol=1e-15)
        n_model += model is not None
    assert n_model > 900


def test_answer_in_contact_is_the_local_model_formula(h, inserted):
    """Poses held 2 um above the last one for 0.1 s, answered from the models in contact
    (nonzero F0 and K) once the fade-in after the stale pause (0.05 s) is over."""
    h.idle()
    model = h.node.teleop.worker.model
    assert model.wrench[2] > 1e-3 and model.stiffness[2, 2] < 0.0   # pushes back
    n0 = len(h.answers)
    last = h.answers[-1][0].tip
    st = h.stream(100, z0=last[2] + 2e-6, v=0.0)
    h.received(st)
    late = h.answers[n0 + 70:]
    for acc, w_tip, m in late:
        np.testing.assert_allclose(w_tip[:3], m.wrench[:3] + m.stiffness
                                   @ (acc.tip - m.position), rtol=1e-12, atol=1e-15)
    assert any(m.wrench[2] > 1e-3 and m.stiffness[2, 2] < 0.0 for _, _, m in late)
    h.idle()


def test_fe_state_equals_an_exact_run_of_the_stepped_poses(h, inserted):
    *_, history, x_teleop = inserted
    s = h.session
    h.idle()
    with h.node._model_lock:
        s.reset()
        for t, tip, rot, first in history:
            if first:
                s.place_blade(tip, rot)
            else:
                s.advance_to_pose(t, tip, rot)
        x_exact = s.solver.x.copy()
    moved = np.abs(x_teleop - s.solver.X).max()
    assert moved > 1e-6                                # the tissue was deformed
    assert np.abs(x_exact - x_teleop).max() <= STATE_TOL_M
    h.fresh()


def test_stale_input_fades_to_zero_then_recovers(h):
    h.fresh()
    z_in = Z0 - 0.25e-3                                # 0.05 mm into the tissue
    h.received(h.stream(300, v=0.25e-3 / 0.3))
    h.idle()
    st = h.stream(100, z0=z_in, v=0.0)                # held: the output reaches the model's
    h.received(st)
    with h.lock:   # what arrives from now on is the fade (a fade after the first stream's
        n_before = len(h.wrenches)   # idle came before, whatever its wall-clock stamp)
    assert h.node.teleop.guard.last[2] > 1e-4
    wait_for(lambda: h.node.teleop.guard.state == "FAULT", "stale input")
    wait_for(lambda: np.all(h.node.teleop.guard.last == 0.0), "the fade to zero")
    time.sleep(0.05)
    with h.lock:
        after = [w for w in h.wrenches[n_before:] if stamp_of(w) not in set(st)]
    fz = [f_of(w)[2] for w in after]
    assert len(fz) >= 3 and fz[-1] == 0.0 and abs(fz[0]) > 1e-4
    assert np.all(np.diff(np.abs(fz)) <= 1e-12)         # monotone to zero
    d = h.node.diagnostics()
    assert d["state"] == "FAULT" and d["fault_reason"] == "stale_input"
    st2 = h.stream(5, z0=z_in, v=0.0)
    h.received(st2)
    assert h.node.teleop.guard.state == "OK"


def test_solver_fault_gives_zero_wrench_and_fault(h):
    h.fresh()
    real = h.session.advance_to_pose

    def raising(*a, **kw):
        raise InstabilityError("test blow-up")
    h.session.advance_to_pose = raising
    try:
        st = h.stream(200)
        got = h.received(st)
        wait_for(lambda: h.node.teleop.guard.state == "FAULT", "the fault")
        st2 = h.stream(100)                            # 0.1 s later: the 0.05 s fade is over
        got2 = h.received(st2)
    finally:
        del h.session.advance_to_pose
    assert h.session.advance_to_pose == real
    assert len(got) == 200 and len(got2) == 100        # still one wrench per pose
    assert all(np.all(f_of(w) == 0.0) for w in got2[-50:])
    d = h.node.diagnostics()
    assert d["state"] == "FAULT" and d["fault_reason"] == "solver_error"
    assert "test blow-up" in d["last_error"]
    h.node.reset()
    assert h.node.diagnostics()["state"] == "OK" and h.node.last_error == ""


def test_clamp_and_rate_limit_hold(h):
    h.fresh()
    st = h.stream(5)
    h.received(st)
    h.idle()
    node = h.node
    node.set_parameters([Parameter("max_force_n", value=0.05),      # no fade: the rate limit
                         Parameter("max_force_step_n", value=0.002),  # alone bounds the rise
                         Parameter("output_ramp_s", value=0.0)])
    try:
        with node._model_lock:   # the FE waits: the answers come from this model alone
            last = node.teleop.gate.last
            node.teleop.worker.model = LocalModel(
                np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]), last.tip.copy(),
                np.diag([0.0, 0.0, 1000.0]), last.sample.stamp_ns, time.monotonic(), 99)
            st2 = h.stream(100, z0=last.tip[2] - V * DT_NS * 1e-9)
            got = h.received(st2)
            d = node.diagnostics()
    finally:
        node.set_parameters([Parameter("max_force_n", value=2.0),
                             Parameter("max_force_step_n", value=100.0),
                             Parameter("output_ramp_s", value=0.05)])
    f = np.array([f_of(w) for w in got])
    norm = np.linalg.norm(f, axis=1)
    assert norm.max() <= 0.05 + 1e-12                 # the clamp
    assert norm[-1] == pytest.approx(0.05)
    steps = np.linalg.norm(np.diff(f, axis=0), axis=1)
    assert steps.max() <= 0.002 + 1e-12                # the rate limit
    assert np.count_nonzero(steps > 0.0019) >= 20      # it was active
    assert d["clamped_poses"] > 0 and d["rate_limited_poses"] >= 20


def _dds_threads():
    """{tid: scheduling policy} of this process's Fast DDS threads (named dds.*)."""
    import os
    from corneal_cut_sim.haptic import placement
    return {tid: os.sched_getscheduler(tid) for tid in placement.dds_threads()}


def test_dds_threads_take_the_executor_priority():
    """placement.realtime_dds_threads gives every DDS thread of the process SCHED_FIFO where
    the OS grants it (and reports 0, changing nothing, where it refuses)."""
    import os
    from corneal_cut_sim.haptic import placement
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("placement_probe", context=ctx)
    try:
        before = _dds_threads()
        assert before and all(p == os.SCHED_OTHER for p in before.values())
        n = placement.realtime_dds_threads(1)
        after = _dds_threads()
        if n == 0:   # refused (no CAP_SYS_NICE / rtprio limit): nothing changed
            assert all(p == os.SCHED_OTHER for p in after.values())
        else:
            assert n >= len(before) and all(p == os.SCHED_FIFO for p in after.values())
    finally:
        for tid in _dds_threads():
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        node.destroy_node()
        rclpy.shutdown(context=ctx)
