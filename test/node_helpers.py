"""In-process ROS helpers of the node tests that start their own nodes: one context, one
tester node and one executor thread per module, nodes added and removed per test, on one
pressurised session (whole eye) shared by the nodes of the module."""
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from corneal_cut_sim import interface
from corneal_cut_sim.node import session_config

WAIT_S = 90.0
#: the QoS of a late-joining subscriber to a latched (transient-local) topic
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATE_TOPIC = interface.OPERATING_STATE.name


def wait_for(pred, what, timeout=WAIT_S):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Ros:
    """ctx, tester node, executor spinning in a thread; :meth:`add` / :meth:`remove` nodes."""

    def __init__(self):
        from corneal_cut_sim.scenario.session import CuttingSession
        self.session = CuttingSession(session_config({}))
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.tester = rclpy.create_node("stack_tester", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.tester)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def add(self, node):
        self.ex.add_node(node)
        return node

    def remove(self, node):
        self.ex.remove_node(node)
        node.destroy_node()

    def keep(self, msg_type, topic, qos=100):
        """A tester subscription; returns (list of messages received, subscription)."""
        got = []
        sub = self.tester.create_subscription(msg_type, topic, got.append, qos)
        return got, sub

    def call(self, client, request, what, resend_s=None):
        """The response to request. resend_s: resend an idempotent request after this long
        without an answer (a server process just started may lose the first response while
        its reply path to this client is still being discovered)."""
        wait_for(client.service_is_ready, f"service of {what}")
        t_end = time.monotonic() + WAIT_S
        while True:
            future = client.call_async(request)
            wait = WAIT_S if resend_s is None else min(resend_s, max(t_end - time.monotonic(), 0))
            try:
                wait_for(future.done, what, timeout=wait)
                return future.result()
            except AssertionError:
                client.remove_pending_request(future)
                if resend_s is None or time.monotonic() >= t_end:
                    raise

    def close(self):
        self.ex.shutdown()
        self.tester.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=10)
