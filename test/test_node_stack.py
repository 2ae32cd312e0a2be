"""The node in a ROS 2 stack: qos_overrides parameters, latched markers, the launch file, the
CRTK operating state (DISABLED / ENABLED / FAULT, is_busy) and the servo_cf remap."""
import importlib.util
import re
import sys
import types
from pathlib import Path

import pytest

from deps import require

rclpy = require("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from corneal_cut_sim import operating_state  # noqa: E402
from corneal_cut_sim.fe.errors import InstabilityError  # noqa: E402
from corneal_cut_sim.node import POSE_TOPIC, CuttingNode  # noqa: E402
from node_helpers import LATCHED, STATE_TOPIC, Ros, wait_for  # noqa: E402
from test_node import DT_NS, V, Z_ABOVE, pose_msg  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WRENCH_TOPIC = "/keratome/tissue_cf"


@pytest.fixture(scope="module")
def ros():
    r = Ros()
    yield r
    r.close()


def make_node(ros, name, *params, cls=CuttingNode):
    overrides = [Parameter("mode", value="exact"), Parameter("marker_rate_hz", value=0.0),
                 *params]
    return ros.add(cls(name, context=ros.ctx, session=ros.session,
                       parameter_overrides=overrides))


class Stamps:
    def __init__(self):
        self.next = 2_000_000_000_000

    def take(self, n):
        out = [self.next + k * DT_NS for k in range(n)]
        self.next += n * DT_NS + 1_000_000_000
        return out


STAMPS = Stamps()


def poses(n):
    st = STAMPS.take(n)
    return st, [pose_msg(s, Z_ABOVE - V * (s - st[0]) * 1e-9) for s in st]


# -- QoS ----------------------------------------------------------------------------------------
def test_qos_override_parameters_change_the_qos(ros):
    node = make_node(ros, "cutting_qos", Parameter(
        f"qos_overrides.{WRENCH_TOPIC}.publisher.reliability", value="best_effort"),
        Parameter(f"qos_overrides.{WRENCH_TOPIC}.publisher.depth", value=7),
        Parameter(f"qos_overrides.{POSE_TOPIC}.subscription.reliability", value="reliable"))
    try:
        def mine(infos):
            return [i for i in infos if i.node_name == "cutting_qos"]
        wait_for(lambda: mine(ros.tester.get_publishers_info_by_topic(WRENCH_TOPIC))
                 and mine(ros.tester.get_subscriptions_info_by_topic(POSE_TOPIC)), "discovery")
        pub = mine(ros.tester.get_publishers_info_by_topic(WRENCH_TOPIC))[0]
        sub = mine(ros.tester.get_subscriptions_info_by_topic(POSE_TOPIC))[0]
        assert pub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT  # default reliable
        assert sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE  # default best effort
        assert node.wrench_pub.qos_profile.depth == 7  # the graph carries no depth
        # every publisher and the subscription declare the parameters
        names = set(node._parameters)
        for topic, kind in ((WRENCH_TOPIC, "publisher"), ("/cornea/markers", "publisher"),
                            ("/diagnostics", "publisher"), (STATE_TOPIC, "publisher"),
                            (POSE_TOPIC, "subscription")):
            for policy in ("reliability", "history", "depth"):  # with_default_policies()
                assert f"qos_overrides.{topic}.{kind}.{policy}" in names, (topic, policy)
    finally:
        ros.remove(node)


def test_late_subscriber_gets_the_markers_at_once(ros):
    """Markers are transient local: a subscriber joining after the last publish gets it from
    the publisher's history, no new publish needed (the marker timer is stopped first)."""
    node = make_node(ros, "cutting_markers", Parameter("marker_rate_hz", value=20.0))
    sent = []
    publish = node.marker_pub.publish

    def counted(msg):
        sent.append(msg)
        publish(msg)
    node.marker_pub.publish = counted
    try:
        wait_for(lambda: len(sent) >= 1, "a marker publish")
        node.destroy_timer(node._marker_timer)
        node._timers.remove(node._marker_timer)
        n = len(sent)
        got, sub = ros.keep(MarkerArray, "/cornea/markers", LATCHED)
        wait_for(lambda: got, "the latched markers")
        assert len(sent) == n
        last = sent[-1] if isinstance(sent[-1], MarkerArray) \
            else deserialize_message(sent[-1], MarkerArray)  # the node sends serialized arrays
        assert len(got[0].markers) == len(last.markers) >= 1
        assert {m.header.frame_id for m in got[0].markers} == {"eye"}
        ros.tester.destroy_subscription(sub)
    finally:
        ros.remove(node)


# -- launch ---------------------------------------------------------------------------------------
LAUNCH = ROOT / "launch" / "cutting_node.launch.py"


def _stub_launch(monkeypatch):
    """Record-only stand-ins of launch, launch_ros and ament_index_python (not in the pip
    wheels): each action keeps its arguments."""
    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

        def __eq__(self, other):
            return type(self) is type(other) and (self.args, self.kwargs) == \
                (other.args, other.kwargs)

    mods = {}
    for name, attrs in {
            "launch": ["LaunchDescription"], "launch.actions": ["DeclareLaunchArgument"],
            "launch.conditions": ["IfCondition", "UnlessCondition"],
            "launch.substitutions": ["LaunchConfiguration"], "launch_ros": [],
            "launch_ros.actions": ["Node"],
            "launch_ros.parameter_descriptions": ["ParameterValue"]}.items():
        mods[name] = types.ModuleType(name)
        for a in attrs:
            setattr(mods[name], a, type(a, (Recorded,), {}))
    mods["ament_index_python"] = types.ModuleType("ament_index_python")
    mods["ament_index_python.packages"] = types.ModuleType("ament_index_python.packages")
    mods["ament_index_python.packages"].get_package_share_directory = \
        lambda pkg: f"/opt/share/{pkg}"
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    return mods


def _load_launch_file():
    spec = importlib.util.spec_from_file_location("cutting_node_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.generate_launch_description()


def test_launch_file_arguments(monkeypatch):
    """namespace, params_file (default the package's parameter file), use_sim_time; the node
    takes all three. Run against record-only stand-ins of launch (the real one where
    launch_ros is installed: the test below)."""
    text = LAUNCH.read_text()
    for arg in ("namespace", "params_file", "use_sim_time", "lifecycle"):
        assert re.search(rf"DeclareLaunchArgument\(\s*'{arg}'", text), arg
    mods = _stub_launch(monkeypatch)
    desc = _load_launch_file()
    (entities,) = desc.args
    args = {e.args[0]: e.kwargs for e in entities
            if isinstance(e, mods["launch.actions"].DeclareLaunchArgument)}
    assert set(args) == {"namespace", "params_file", "use_sim_time", "lifecycle"}
    assert args["params_file"]["default_value"] == \
        "/opt/share/corneal_cut_sim/config/cutting_node.yaml"
    assert args["namespace"]["default_value"] == "" and \
        args["use_sim_time"]["default_value"] == "false"
    cfg = mods["launch.substitutions"].LaunchConfiguration
    nodes = [e.kwargs for e in entities if isinstance(e, mods["launch_ros.actions"].Node)]
    assert {n["executable"] for n in nodes} == {"cutting_node", "cutting_lifecycle_node"}
    setup = (ROOT / "setup.py").read_text()
    for n in nodes:
        assert re.search(rf"'{n['executable']}\s*=\s*corneal_cut_sim\.node:\w+'", setup)
        assert n["namespace"] == cfg("namespace")
        assert n["parameters"][0] == cfg("params_file")
        assert n["parameters"][1]["use_sim_time"].args == (cfg("use_sim_time"),)
    xml = (ROOT / "package.xml").read_text()
    for dep in ("launch_ros", "ament_index_python"):
        assert f"<exec_depend>{dep}</exec_depend>" in xml


def test_launch_file_with_launch_ros():
    pytest.importorskip("launch_ros", reason="launch_ros is not in the pip wheels")
    assert _load_launch_file() is not None


# -- CRTK operating state ------------------------------------------------------------------------
class _StateLog:
    def __init__(self, ros):
        self.got, self.sub = ros.keep(String, STATE_TOPIC, LATCHED)

    def last(self):
        return operating_state.parse(self.got[-1].data) if self.got else None

    def wait(self, state, what):
        wait_for(lambda: self.got and self.last()["state"] == state, what)
        return self.last()


def test_operating_state_enabled_then_fault_on_a_solver_error_until_reset(ros, monkeypatch):
    seen = []

    class Recording(CuttingNode):
        def _declare(self):
            super()._declare()
            publish = self.state_pub.publish
            self.state_pub.publish = lambda msg: (seen.append(msg.data), publish(msg))
    node = make_node(ros, "cutting_state", cls=Recording)
    log = _StateLog(ros)
    try:
        # built after _declare: busy while pressurising (a session passed in: at once)
        assert [operating_state.parse(t) for t in seen] == [
            {"state": "DISABLED", "is_homed": True, "is_busy": True},
            {"state": "DISABLED", "is_homed": True, "is_busy": False},
            {"state": "ENABLED", "is_homed": True, "is_busy": False}]
        assert log.wait("ENABLED", "ENABLED")["is_busy"] is False
        got, sub = ros.keep(WrenchStamped, WRENCH_TOPIC)
        pub = ros.tester.create_publisher(type(pose_msg(0)), POSE_TOPIC, 100)
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription")

        def blow_up(*a, **k):
            raise InstabilityError("test: the model blew up")
        monkeypatch.setattr(node.session, "advance_to_pose", blow_up)
        st, msgs = poses(2)
        for m in msgs:
            pub.publish(m)
        assert log.wait("FAULT", "FAULT after the solver error")["is_busy"] is False
        assert [w.header.stamp.nanosec for w in got] == [st[0] % 1_000_000_000]
        monkeypatch.undo()
        reset = ros.tester.create_client(Trigger, "/cutting_state/reset")
        assert ros.call(reset, Trigger.Request(), "~/reset").success
        log.wait("ENABLED", "ENABLED after ~/reset")
        ros.tester.destroy_subscription(sub)
        ros.tester.destroy_publisher(pub)
        ros.tester.destroy_client(reset)
    finally:
        ros.remove(node)
        ros.tester.destroy_subscription(log.sub)


def test_operating_state_fault_on_the_guards_stale_input_and_recovery(ros):
    node = make_node(ros, "cutting_state_teleop", Parameter("mode", value="teleop"),
                     Parameter("executor_priority", value=0))
    log = _StateLog(ros)
    pub = ros.tester.create_publisher(type(pose_msg(0)), POSE_TOPIC, 100)
    try:
        log.wait("ENABLED", "ENABLED")
        wait_for(lambda: pub.get_subscription_count() >= 1, "the pose subscription")
        st, msgs = poses(3)
        for m in msgs:
            pub.publish(m)
        # no more poses: the guard goes FAULT (stale_input) after stale_timeout_s
        log.wait("FAULT", "FAULT on stale input")
        assert node.teleop.guard.reason == "stale_input"
        st, msgs = poses(1)
        pub.publish(msgs[0])
        log.wait("ENABLED", "ENABLED after the next pose")
    finally:
        ros.tester.destroy_publisher(pub)
        ros.remove(node)
        ros.tester.destroy_subscription(log.sub)
