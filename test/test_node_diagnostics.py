"""The node's diagnostics figures, driven without DDS: poses go straight to the worker's
`_process` (model lock held), then `diagnostics()` is read twice, as the timer would."""
import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from corneal_cut_sim.fe.kernels import CK_DTCRIT
from corneal_cut_sim.node import CuttingNode
from corneal_cut_sim.node_checks import PoseSample

S2 = math.sqrt(0.5)
Q_DOWN = np.array([0.0, S2, 0.0, S2])        # blade +x pointing down (-z)
TIP = np.array([0.0, 0.0, 0.69e-3 + 1.0e-3])  # 1 mm above the apex: outside the tissue


@pytest.fixture(scope="module")
def node():
    ctx = Context()
    rclpy.init(context=ctx)
    n = CuttingNode("cutting_node_diagnostics", context=ctx,
                    parameter_overrides=[Parameter("mode", value="exact")])
    yield n
    n.destroy_node()
    rclpy.shutdown(context=ctx)


def test_step_and_latency_are_meaningful_in_the_last_message(node):
    solver = node.session.solver
    full_step = min(solver.dt_max, solver.safety * solver.clock[CK_DTCRIT])
    # poses 8.01 full steps apart: each advance takes 8 full steps and carries the rest into
    # the next (the steps are not cut to meet the poses' times)
    interval_ns = int(round(8.01 * full_step * 1e9))
    t0 = 5_000_000_000
    with node._model_lock:
        for k in range(3):
            node._process(PoseSample(t0 + k * interval_ns, node.frame_id, TIP, Q_DOWN,
                                     time.perf_counter_ns()))
    assert node.accepted == 3
    assert solver.dt == pytest.approx(full_step, rel=0.02)
    lag = node.session.pose_time - node.session.time   # the model within a step of the pose
    assert 0.0 <= lag < solver.dt and node.session.pose_time == 2 * interval_ns * 1e-9
    d = node.diagnostics()
    # full steps (the stable step barely moves in air)
    assert d["solver_step_s"] == pytest.approx(full_step, rel=0.02)
    assert 0.5 * full_step < d["solver_step_s"] <= full_step
    assert d["latency_poses"] == 3 and d["latency_p50_s"] > 0
    last = node.diagnostics()  # no wrench since the last message, as at the end of a replay
    assert last["latency_poses"] == 0
    for key in ("latency_p50_s", "latency_p99_s", "latency_max_s"):
        assert math.isfinite(last[key]) and last[key] == d[key], key
    assert last["solver_step_s"] == d["solver_step_s"]


def _pose(stamp_ns, z, frame="eye"):
    from geometry_msgs.msg import PoseStamped
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    m.pose.position.z = float(z)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in Q_DOWN)
    return m


def test_statuses_per_window_each_state_and_its_recovery(node, monkeypatch):
    """Reports driven by hand (the node is not spun): a window with a rejection is WARN, the
    next one without is OK; a window without poses is STALE (input, rate and stamps), the next
    with poses OK again; ~/reset clears the totals."""
    from diagnostic_msgs.msg import DiagnosticStatus as DS
    sent = []
    monkeypatch.setattr(node.diag_pub, "publish", sent.append)
    node.reset()
    t = [node.get_clock().now().nanoseconds, 0]

    def feed(n, wrong=0):
        base = node.accepted
        for _ in range(wrong):
            node._on_pose(_pose(t[0], TIP[2], frame="unknown_base"))
        for _ in range(n):
            t[0] += 200_000  # 0.2 ms, the tip 0.2 um lower each time: 1 mm/s, always accepted
            t[1] += 1
            node._on_pose(_pose(t[0], TIP[2] - t[1] * 2e-7))
        deadline = time.monotonic() + 60
        while node.accepted < base + n and time.monotonic() < deadline:
            time.sleep(0.005)
        assert node.accepted == base + n

    def report():
        node._on_diagnostics_timer()
        arr = sent[-1]
        return {st.name.split(": ", 1)[1]: st for st in arr.status}

    report()  # the window up to now
    feed(3, wrong=1)
    r = report()
    assert r["input"].level == DS.WARN
    assert "1 of 4 pose(s) rejected" in r["input"].message and "wrong_frame: 1" in \
        r["input"].message
    assert r["input stamps"].level == DS.OK and r["solver"].level == DS.OK
    feed(2)
    r = report()
    assert r["input"].level == DS.OK and "2 pose(s)" in r["input"].message  # recovered
    v = {kv.key: kv.value for kv in r["input"].values}
    assert v["rejected.wrong_frame"] == "1" and v["window.rejected.wrong_frame"] == "0"
    r = report()  # no pose in this window
    assert r["input"].level == DS.STALE and r["input stamps"].level == DS.STALE
    assert "no pose in the last" in r["input"].message
    for _ in range(node.p["pose_rate_window"] - 1):  # the rate's window: that many reports
        assert r["input rate"].level == DS.OK
        r = report()
    assert r["input rate"].level == DS.STALE and r["input"].level == DS.STALE
    feed(2)
    r = report()
    assert r["input"].level == DS.OK and r["input rate"].level == DS.OK
    assert r["input stamps"].level == DS.OK
    node.reset()  # ~/reset: the totals start again
    d = node.diagnostics()
    assert d["poses_received"] == 0 and d["rejected_total"] == 0 and d["poses_accepted"] == 0
