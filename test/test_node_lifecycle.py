"""The managed (lifecycle) variant of the node, driven through its lifecycle_msgs services from
a client node: unconfigured -> configure (the eye built, is_busy meanwhile) -> activate
(poses answered) -> deactivate (no output, state kept) -> activate -> deactivate -> cleanup
(freed). No wrench leaves the node while it is not active."""
import signal
import subprocess
import sys
import time

import pytest

from deps import require

rclpy = require("rclpy")

from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from corneal_cut_sim import operating_state  # noqa: E402
from corneal_cut_sim.node import POSE_TOPIC, CuttingLifecycleNode  # noqa: E402
from node_helpers import LATCHED, STATE_TOPIC, Ros, wait_for  # noqa: E402
from test_node import DT_NS, V, Z_ABOVE, pose_msg, stamp_ns  # noqa: E402

NAME = "cutting_lifecycle"
#: stamps of wrenches published straight into the outputs while the node is not active
INACTIVE_STAMPS = (1_000_000_000, 2_000_000_000)


@pytest.fixture(scope="module")
def ros():
    r = Ros()
    yield r
    r.close()


def test_transitions_and_no_wrench_from_an_inactive_node(ros):
    node = ros.add(CuttingLifecycleNode(NAME, context=ros.ctx, session=ros.session,
                                        parameter_overrides=[
                                            Parameter("mode", value="exact"),
                                            Parameter("marker_rate_hz", value=0.0)]))
    seen = []
    publish = node.state_pub.publish
    node.state_pub.publish = lambda msg: (seen.append(operating_state.parse(msg.data)),
                                          publish(msg))
    t = ros.tester
    change = t.create_client(ChangeState, f"/{NAME}/change_state")
    get = t.create_client(GetState, f"/{NAME}/get_state")
    wrenches, _ = ros.keep(WrenchStamped, "/keratome/tissue_cf")
    states, _ = ros.keep(String, STATE_TOPIC, LATCHED)
    pub = t.create_publisher(PoseStamped, POSE_TOPIC, 100)

    def state():
        return ros.call(get, GetState.Request(), "get_state").current_state.id

    def transition(tid):
        req = ChangeState.Request()
        req.transition.id = tid
        assert ros.call(change, req, f"transition {tid}").success, tid

    def op_state():
        return operating_state.parse(states[-1].data)["state"] if states else None

    def leak(stamp):
        """A wrench straight into the (disabled) output."""
        w = WrenchStamped()
        w.header.stamp.sec = stamp // 1_000_000_000
        node.wrench_pub.publish(w)

    stamp0 = 5_000_000_000_000
    sent = []

    def send(n):
        """n poses moving down from where the last ones left the blade."""
        for _ in range(n):
            k = len(sent)
            sent.append(stamp0 + k * DT_NS)
            pub.publish(pose_msg(sent[-1], Z_ABOVE - V * k * DT_NS * 1e-9))

    try:
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.session is None and node.wrench_pub is None
        wait_for(lambda: op_state() == "DISABLED", "DISABLED while unconfigured")

        transition(Transition.TRANSITION_CONFIGURE)
        assert state() == State.PRIMARY_STATE_INACTIVE
        assert node.session is ros.session
        assert seen[-2:] == [{"state": "DISABLED", "is_homed": True, "is_busy": True},
                             {"state": "DISABLED", "is_homed": True, "is_busy": False}]
        assert t.count_subscribers(POSE_TOPIC) == 0  # inactive: no pose is taken
        wait_for(lambda: t.count_publishers("/keratome/tissue_cf") >= 1, "the wrench output")
        leak(INACTIVE_STAMPS[0])

        transition(Transition.TRANSITION_ACTIVATE)
        assert state() == State.PRIMARY_STATE_ACTIVE
        wait_for(lambda: op_state() == "ENABLED", "ENABLED")
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription")
        send(3)
        wait_for(lambda: len(wrenches) >= 3, "3 wrenches")

        transition(Transition.TRANSITION_DEACTIVATE)
        assert state() == State.PRIMARY_STATE_INACTIVE
        wait_for(lambda: op_state() == "DISABLED", "DISABLED when inactive")
        kept_time, kept_last = node.session.time, node.gate.last
        assert kept_time > 0 and kept_last.sample.stamp_ns == sent[2]
        leak(INACTIVE_STAMPS[1])
        wait_for(lambda: t.count_subscribers(POSE_TOPIC) == 0, "the subscription gone")

        transition(Transition.TRANSITION_ACTIVATE)
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription again")
        send(2)
        wait_for(lambda: len(wrenches) >= 5, "2 more wrenches")
        # the model went on from the kept state (advanced, not placed anew)
        assert node.session.time > kept_time and node.gate.last.sample.stamp_ns == sent[4]
        # in order on one reliable writer: the leaked ones, sent before, would be here
        assert [stamp_ns(w.header) for w in wrenches] == sent
        assert not {stamp_ns(w.header) for w in wrenches} & set(INACTIVE_STAMPS)

        transition(Transition.TRANSITION_DEACTIVATE)
        transition(Transition.TRANSITION_CLEANUP)
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.session is None and node.wrench_pub is None and node.teleop is None
        wait_for(lambda: not any(n.endswith("/reset") for n, _ in
                                 t.get_service_names_and_types_by_node(NAME, "/")),
                 "~/reset gone")
        d = node.diagnostics()  # figures without a model: NaN, the counts kept
        assert d["poses_accepted"] == 5 and d["model_time_s"] != d["model_time_s"]
    finally:
        ros.remove(node)


def test_teleop_deactivate_stops_the_fade_and_cleanup_stops_the_fe_worker(ros):
    """Teleop: poses answered while active; deactivated mid-motion, the stale-input fade (a
    timer of the active state) sends nothing; cleanup stops the FE thread."""
    node = ros.add(CuttingLifecycleNode(f"{NAME}_teleop", context=ros.ctx, session=ros.session,
                                        parameter_overrides=[
                                            Parameter("marker_rate_hz", value=0.0),
                                            Parameter("executor_priority", value=0)]))
    t = ros.tester
    change = t.create_client(ChangeState, f"/{NAME}_teleop/change_state")
    wrenches, _ = ros.keep(WrenchStamped, "/keratome/tissue_cf")
    pub = t.create_publisher(PoseStamped, POSE_TOPIC, 100)

    def transition(tid):
        req = ChangeState.Request()
        req.transition.id = tid
        assert ros.call(change, req, f"transition {tid}").success, tid

    try:
        transition(Transition.TRANSITION_CONFIGURE)
        worker = node.teleop.worker
        assert worker._thread.is_alive()
        transition(Transition.TRANSITION_ACTIVATE)
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription")
        stamp0 = 7_000_000_000_000
        sent = [stamp0 + k * 1_000_000 for k in range(5)]
        for k, s in enumerate(sent):
            pub.publish(pose_msg(s, Z_ABOVE - 1e-3 * k * 1e-3))
        wait_for(lambda: len(wrenches) >= 5, "5 answers")
        transition(Transition.TRANSITION_DEACTIVATE)
        assert node._timers == [] and node.pose_sub is None
        # the guard goes stale (no pose), but nothing publishes its fade any more: a wrench
        # leaked into the disabled output after this would come before the next active one
        node.wrench_pub.publish(WrenchStamped())
        transition(Transition.TRANSITION_ACTIVATE)
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription again")
        pub.publish(pose_msg(sent[-1] + 1_000_000, Z_ABOVE - 5e-6))
        wait_for(lambda: any(stamp_ns(w.header) == sent[-1] + 1_000_000 for w in wrenches),
                 "the answer after re-activation")
        stamps = [stamp_ns(w.header) for w in wrenches]
        assert stamps[:5] == sent and 0 not in stamps
        assert all(stamp_ns(w.header) in sent or stamp_ns(w.header) > sent[-1] for w in wrenches)
        transition(Transition.TRANSITION_DEACTIVATE)
        transition(Transition.TRANSITION_CLEANUP)
        assert not worker._thread.is_alive() and node.teleop is None
    finally:
        ros.remove(node)


def test_console_script_starts_unconfigured_and_serves_once_activated(ros):
    """cutting_lifecycle_node (lifecycle_main) as its own process, driven by a client."""
    name = "cutting_lifecycle_proc"
    cmd = [sys.executable, "-c", "import sys; from corneal_cut_sim.node import lifecycle_main; "
           "sys.exit(lifecycle_main(sys.argv))", "--ros-args", "-r", f"__node:={name}",
           "-p", "mode:=exact", "-p", "marker_rate_hz:=0.0",
           "-r", f"{POSE_TOPIC}:=/lc_proc/measured_cp", "-r", "/keratome/tissue_cf:=/lc_proc/cf"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t = ros.tester
    get = t.create_client(GetState, f"/{name}/get_state")
    change = t.create_client(ChangeState, f"/{name}/change_state")
    got, sub = ros.keep(WrenchStamped, "/lc_proc/cf")
    pub = t.create_publisher(PoseStamped, "/lc_proc/measured_cp", 100)
    try:
        wait_for(lambda: get.service_is_ready() or proc.poll() is not None, "the process")
        assert proc.poll() is None, proc.stdout.read()
        assert ros.call(get, GetState.Request(), "get_state", resend_s=2.0).current_state.id \
            == State.PRIMARY_STATE_UNCONFIGURED   # the reply path to this client now exists
        for tid, state in ((Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
                           (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE)):
            req = ChangeState.Request()
            req.transition.id = tid
            wait_for(change.service_is_ready, "change_state")
            future = change.call_async(req)
            # a lost reply of a new client: the state tells whether the transition was made
            wait_for(lambda: future.done() or ros.call(
                get, GetState.Request(), "get_state", resend_s=2.0).current_state.id == state,
                f"transition {tid}")
            if future.done():
                assert future.result().success
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription")
        sent, t0 = [], 9_000_000_000_000

        def answered():  # best effort: poses go on until one is answered
            sent.append(t0 + len(sent) * 10_000_000)
            pub.publish(pose_msg(sent[-1], Z_ABOVE - V * (sent[-1] - t0) * 1e-9))
            time.sleep(0.01)
            return bool(got) or proc.poll() is not None
        wait_for(answered, "an answer")
        assert stamp_ns(got[0].header) in sent
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        t.destroy_subscription(sub)
        t.destroy_publisher(pub)
