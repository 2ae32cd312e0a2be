"""The managed (lifecycle) variant of the node, driven through its lifecycle_msgs services from
a client node: unconfigured -> configure (the eye built, is_busy meanwhile) -> activate
(poses answered) -> deactivate (no output, state kept) -> activate -> deactivate -> cleanup
(freed). No wrench leaves the node while it is not active."""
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
