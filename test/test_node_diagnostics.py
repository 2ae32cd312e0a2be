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
    # 8 full steps and a sliver: the last step of the advance is 1 % of a full one
    interval_ns = int(round(8.01 * full_step * 1e9))
    t0 = 5_000_000_000
    with node._model_lock:
        for k in range(3):
            node._process(PoseSample(t0 + k * interval_ns, node.frame_id, TIP, Q_DOWN,
                                     time.perf_counter_ns()))
    assert node.accepted == 3
    assert solver.dt < 0.05 * full_step  # the partial step that was reported before
    d = node.diagnostics()
    # 9 steps per interval: 8 full ones and the sliver (the stable step barely moves in air)
    assert d["solver_step_s"] == pytest.approx(interval_ns * 1e-9 / 9, rel=0.02)
    assert 0.5 * full_step < d["solver_step_s"] <= full_step
    assert d["latency_poses"] == 3 and d["latency_p50_s"] > 0
    last = node.diagnostics()  # no wrench since the last message, as at the end of a replay
    assert last["latency_poses"] == 0
    for key in ("latency_p50_s", "latency_p99_s", "latency_max_s"):
        assert math.isfinite(last[key]) and last[key] == d[key], key
    assert last["solver_step_s"] == d["solver_step_s"]
