"""The teleoperation core without ROS: local model, stiffness estimate, output guard, FE worker
(latest pose wins) and the answering path. Times are passed in: no timing assertions."""
import math
import threading
import time

import numpy as np
import pytest

from corneal_cut_sim.fe.errors import InstabilityError
from corneal_cut_sim.haptic.fe_worker import FEWorker
from corneal_cut_sim.haptic.guard import FAULT, OK, SOLVER, STALE, OutputGuard
from corneal_cut_sim.haptic.local_model import LocalModel, SecantStiffness, bounded_stiffness
from corneal_cut_sim.haptic.teleop import TeleopCore
from corneal_cut_sim.node_checks import PoseGate, PoseRejected, PoseSample

S2 = math.sqrt(0.5)
Q_DOWN = np.array([0.0, S2, 0.0, S2])
Z0 = 0.69e-3 + 0.2e-3           # 0.2 mm above the apex, m
DT_NS = 1_000_000                # 1 kHz
WAIT_S = 60.0


def wrench(fz, mz=0.0):
    return np.array([0.0, 0.0, fz, 0.0, 0.0, mz])


# -- local model ------------------------------------------------------------------------------
def test_local_model_answer_is_its_formula():
    k = np.array([[100.0, 5.0, 0.0], [5.0, 80.0, 0.0], [0.0, 0.0, 300.0]])
    m = LocalModel(np.array([0.01, 0.02, 0.1, 1e-4, 2e-4, 3e-4]), np.array([0.0, 0.0, 1e-3]),
                   k, 1, 0.0, 0)
    x = np.array([1e-5, -2e-5, 0.9e-3])
    w = m.evaluate(x)
    np.testing.assert_allclose(w[:3], m.wrench[:3] + k @ (x - m.position), rtol=1e-14)
    np.testing.assert_array_equal(w[3:], m.wrench[3:])          # moment held
    np.testing.assert_array_equal(m.evaluate(m.position), m.wrench)


def test_bounded_stiffness_is_symmetric_and_clipped():
    rng = np.random.default_rng(1)
    k = rng.normal(0.0, 1e4, (3, 3))
    b = bounded_stiffness(k, 2000.0)
    np.testing.assert_allclose(b, b.T, atol=1e-9)
    lam = np.linalg.eigvalsh(b)
    assert lam.min() >= -2000.0 - 1e-9 and lam.max() <= 1e-9   # passive: pushes back


def test_secant_recovers_a_linear_stiffness_and_holds_unmoved_directions():
    k_true = -np.array([[200.0, 20.0, 0.0], [20.0, 150.0, 10.0], [0.0, 10.0, 400.0]])
    rng = np.random.default_rng(2)
    est = SecantStiffness(2000.0)
    f0 = np.array([0.0, 0.0, 0.05])
    for _ in range(8):
        x = rng.normal(0.0, 50e-6, 3)
        k = est.update(x, f0 + k_true @ x)
    np.testing.assert_allclose(k, k_true, rtol=1e-3, atol=0.5)
    est.reset()                                   # motion along z only: x, y unidentified
    for i in range(5):
        x = np.array([0.0, 0.0, -10e-6 * i])
        k = est.update(x, f0 + k_true @ x)
    assert k[2, 2] == pytest.approx(-400.0, rel=0.01)
    assert abs(k[0, 0]) < 1.0 and abs(k[1, 1]) < 1.0
    held = k.copy()                               # the blade held still: K kept
    for _ in range(20):
        k = est.update(x + 1e-7, f0)
    np.testing.assert_array_equal(k, held)
    # a move up, then the blade stops there while the force relaxes: the held updates' pairs
    # (at the stop, a half move from the move's midpoint pair) add nothing
    est.reset()
    for i in range(5):
        x = np.array([0.0, 0.0, -10e-6 * i])
        est.update(x, f0 + k_true @ x, 10e-6)
    stop = x + np.array([0.0, 0.0, 3e-6])
    k = est.update(0.5 * (x + stop), f0 + k_true @ (0.5 * (x + stop)), 3e-6)
    held = k.copy()
    for j in range(10):
        k = est.update(stop, f0 + k_true @ stop - np.array([0.0, 0.0, 1e-3 * (j + 1)]), 0.0)
    np.testing.assert_array_equal(k, held)
    assert k[2, 2] == pytest.approx(-400.0, rel=0.01)
    assert np.all(SecantStiffness(300.0).update(np.zeros(3), f0) == 0.0)   # one pair: none
    softening = SecantStiffness(300.0)        # force falls as the blade goes down: held flat
    softening.update(np.zeros(3), f0)
    assert np.abs(softening.update(np.array([0.0, 0.0, -1e-5]), 0.5 * f0)).max() < 1e-9


def _secant_reference(pairs, ridge, k_max):
    """The secant fit in numpy: least squares by np.linalg.solve, bound by np.linalg.eigh."""
    xs, fs = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    dx, df = xs[:-1] - xs[-1], fs[:-1] - fs[-1]
    kt = np.linalg.solve(dx.T @ dx + ridge * np.eye(3), dx.T @ df)
    k = 0.5 * (kt.T + kt)
    lam, vec = np.linalg.eigh(k)
    return (vec * np.clip(lam, -k_max, 0.0)) @ vec.T


def test_compiled_secant_equals_the_numpy_reference():
    rng = np.random.default_rng(7)
    k_true = -np.array([[900.0, 50.0, 0.0], [50.0, 300.0, -40.0], [0.0, -40.0, 2500.0]])
    est = SecantStiffness(2000.0, window=5)
    pairs = []
    x = np.zeros(3)
    for i in range(40):           # a drifting walk: the window fills, then slides
        x = x + rng.normal(0.0, 20e-6, 3) + np.array([0.0, 0.0, -10e-6])
        f = k_true @ x + rng.normal(0.0, 1e-4, 3)
        k = est.update(x, f)
        pairs = (pairs + [(x.copy(), f)])[-5:]
        if len(pairs) >= 2:
            np.testing.assert_allclose(k, _secant_reference(pairs, est.ridge, 2000.0),
                                       rtol=1e-9, atol=1e-9)
    lam = np.linalg.eigvalsh(k)
    assert lam.min() == pytest.approx(-2000.0, abs=1e-6)   # 2500 N/m clipped to the bound


# -- guard ------------------------------------------------------------------------------------
def make_guard(**kw):
    args = dict(max_force_n=1.0, max_force_step_n=0.01, stale_timeout_s=0.05, ramp_s=0.1)
    args.update(kw)
    return OutputGuard(**args)


def settle(g, target, t0, n=1000, dt=1e-3):
    w = None
    for i in range(n):
        w = g.output(target, t0 + i * dt)
    return w, t0 + n * dt


def test_clamp_scales_the_wrench_to_max_force():
    g = make_guard(max_force_step_n=100.0)
    w = g.output(np.array([3.0, 0.0, 4.0, 0.1, 0.0, 0.0]), 0.0)
    assert np.linalg.norm(w[:3]) == pytest.approx(1.0)
    np.testing.assert_allclose(w, np.array([3.0, 0.0, 4.0, 0.1, 0.0, 0.0]) / 5.0)
    assert g.clamp_active and g.clamped == 1
    g.output(wrench(0.5), 1e-3)
    assert not g.clamp_active and g.clamped == 1


def test_rate_limit_bounds_the_change_per_pose():
    g = make_guard()
    out = [g.output(wrench(0.5), i * 1e-3) for i in range(60)]
    steps = np.abs(np.diff([o[2] for o in [np.zeros(6)] + out]))
    assert steps.max() <= 0.01 + 1e-15
    assert out[49][2] == pytest.approx(0.5) and out[-1][2] == 0.5
    assert 49 <= g.rate_limited <= 50 and not g.rate_limit_active   # float round-off


def test_stale_input_fades_to_zero_then_recovers_on_the_next_pose():
    g = make_guard(max_force_step_n=1.0)
    w, t = settle(g, wrench(0.4), 0.0, n=10)
    assert g.tick(t + 0.01) is None and g.state == OK        # not stale yet
    t_stale = t + 0.06
    ticks = [g.tick(t_stale + i * 2e-3) for i in range(60)]
    assert g.state == FAULT and g.reason == STALE
    fz = [w[2] for w in ticks if w is not None]
    assert fz[0] == pytest.approx(0.4) and fz[-1] == 0.0
    assert np.all(np.diff(fz) <= 1e-15)                        # monotone to zero
    # linear over ramp_s (0.1 s = 50 ticks of 2 ms)
    assert fz[25] == pytest.approx(0.2, abs=1e-9) and 51 <= len(fz) <= 52  # float round-off
    assert g.tick(t_stale + 0.2) is None                        # nothing once at zero
    t1 = t_stale + 0.3
    first = g.output(wrench(0.4), t1)
    assert g.state == OK and first[2] == 0.0                    # fades back in, no jump
    back = [g.output(wrench(0.4), t1 + i * 1e-3)[2] for i in range(1, 120)]
    assert back[49] == pytest.approx(0.2, abs=1e-9) and back[-1] == pytest.approx(0.4)


def test_solver_fault_fades_to_zero_and_holds_fault_until_reset():
    g = make_guard(max_force_step_n=1.0)
    _, t = settle(g, wrench(0.3), 0.0, n=10)
    g.fault(t)
    out = [g.output(wrench(0.3), t + i * 1e-3)[2] for i in range(200)]
    assert g.state == FAULT and g.reason == SOLVER
    assert out[0] == pytest.approx(0.3) and out[50] == pytest.approx(0.15, abs=1e-9)
    assert out[100:] == [0.0] * 100                             # zero, poses still answered
    assert np.all(np.diff(out) <= 1e-15)
    g.tick(t + 10.0)                                            # staleness cannot clear it
    assert g.reason == SOLVER
    g.output(wrench(0.3), t + 10.0)
    assert g.state == FAULT
    g.reset(t + 11.0)
    assert g.state == OK
    back = [g.output(wrench(0.3), t + 11.0 + i * 1e-3)[2] for i in range(150)]
    assert back[0] == 0.0 and np.abs(np.diff(back)).max() <= 0.3 / 100 + 1e-12


def test_reset_fades_from_the_last_output_to_the_new_state():
    g = make_guard(max_force_step_n=1.0)
    _, t = settle(g, wrench(0.25), 0.0, n=10)
    g.reset(t)                             # the model is back at rest: target zero now
    out = [g.output(wrench(0.0), t + i * 1e-3)[2] for i in range(120)]
    assert out[0] == pytest.approx(0.25) and out[-1] == 0.0
    assert np.abs(np.diff(out)).max() <= 0.25 / 100 + 1e-12   # a ramp over 0.1 s, no jump


# -- worker and answering path ----------------------------------------------------------------
class FakeSession:
    """Records the poses stepped; a step waits for ``gate`` (an Event) when given; the force
    is 100 N/m times the depth below z = 0.69 mm."""

    def __init__(self):
        self.calls = []
        self.gate = None
        self.raise_next = None
        self.tip = None

    def blade_inside(self, tip, rotation):
        return tip[2] < 0.69e-3

    def place_blade(self, tip, rotation):
        self.calls.append(("place", 0.0, tip.copy()))
        self.tip = tip.copy()

    def wrench(self):
        return wrench(max(0.0, 100.0 * (0.69e-3 - self.tip[2])))

    def advance_to_pose(self, t, tip, rotation):
        self.calls.append(("advance", t, tip.copy()))
        if self.gate is not None:
            assert self.gate.wait(WAIT_S)
        if self.raise_next is not None:
            raise self.raise_next
        self.tip = tip.copy()
        return self.wrench()

    def reset(self):
        self.calls.append(("reset", 0.0, None))


def sample(k, z=None):
    z = Z0 - 1e-3 * k * DT_NS * 1e-9 if z is None else z    # 1 mm/s down
    return PoseSample(1_000_000_000 + k * DT_NS, "eye", np.array([0.0, 0.0, z]), Q_DOWN, 0)


def make_core(session, max_update_poses=100.0, **guard):
    lock = threading.Lock()
    faults = []
    worker = FEWorker(session, lock, SecantStiffness(2000.0), max_update_poses,
                      on_fault=faults.append, keep_history=True).start()
    g = make_guard(max_force_step_n=10.0, **guard)
    core = TeleopCore(PoseGate(), worker, g)
    worker.on_fault = lambda exc: (faults.append(exc), core.fault())
    return core, faults


def wait_until(pred, what):
    t_end = time.monotonic() + WAIT_S
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.002)
    raise AssertionError(f"timed out waiting for {what}")


def test_latest_pose_wins_and_every_pose_is_answered():
    s = FakeSession()
    core, _ = make_core(s)
    try:
        s.gate = threading.Event()
        answers = [core.answer(sample(0))]                      # first: placed
        wait_until(lambda: core.worker.model is not None, "the placed blade")
        answers.append(core.answer(sample(1)))                 # the worker steps to it, held
        wait_until(lambda: len(s.calls) == 2, "the held step")
        answers += [core.answer(sample(k)) for k in range(2, 30)]   # superseded but the last
        assert len(answers) == 30 and core.answered == 30
        assert [a[0].sample.stamp_ns for a in answers] == [sample(k).stamp_ns for k in range(30)]
        s.gate.set()
        wait_until(lambda: core.worker.updates == 3, "the newest pose stepped")
        stepped = [c[2][2] for c in s.calls]
        assert stepped == [sample(0).position[2], sample(1).position[2], sample(29).position[2]]
        assert core.worker.superseded == 27
        t_hist = [h[0] for h in core.worker.history]
        assert t_hist == pytest.approx([0.0, 1e-3, 29e-3])      # stamp gaps as model time
        m = core.worker.model
        assert m.stamp_ns == sample(29).stamp_ns
        np.testing.assert_allclose(m.position, 0.5 * (sample(1).position + sample(29).position))
    finally:
        core.worker.stop()


def sample_at(k, period_ns):
    """Pose k of a client at one pose per period_ns, going down at 1 mm/s."""
    return PoseSample(1_000_000_000 + k * period_ns, "eye",
                      np.array([0.0, 0.0, Z0 - 1e-3 * k * period_ns * 1e-9]), Q_DOWN, 0)


def test_update_interval_is_capped_in_pose_intervals():
    """An update covers at most max_update_poses of the client's pose intervals (a running
    mean of the stamps' gaps; a gap counts at most 4x the mean): after poses 1 ms apart,
    a pose 26 ms later is reached in 2 x 1.375 ms of model time."""
    s = FakeSession()
    core, _ = make_core(s, max_update_poses=2.0)
    try:
        for k in range(5):
            core.answer(sample(k))
            wait_until(lambda: core.worker.updates == k + 1, f"pose {k}")
        assert core.worker.max_update_s == pytest.approx(2e-3)
        core.answer(sample(30))
        wait_until(lambda: core.worker.updates == 6, "the step")
        assert core.worker.history[-1][0] - core.worker.history[-2][0] == pytest.approx(2.75e-3)
    finally:
        core.worker.stop()


def test_a_slower_client_keeps_its_stamp_gaps():
    """At 200 Hz the cap is 10 ms: an FE that keeps up steps each 5 ms gap in full."""
    s = FakeSession()
    core, _ = make_core(s, max_update_poses=2.0)
    try:
        for k in range(6):
            core.answer(sample_at(k, 5_000_000))
            wait_until(lambda: core.worker.updates == k + 1, f"pose {k}")
        t = [h[0] for h in core.worker.history]
        assert t == pytest.approx([5e-3 * k for k in range(6)])
        assert core.worker.max_update_s == pytest.approx(10e-3)
        core.reset()
        assert core.worker.max_update_s == math.inf       # a new client's interval, unknown
    finally:
        core.worker.stop()


def test_first_pose_inside_the_tissue_is_rejected():
    s = FakeSession()
    core, _ = make_core(s)
    try:
        with pytest.raises(PoseRejected) as exc:
            core.answer(sample(0, z=0.5e-3))
        assert exc.value.reason == "inside_tissue" and core.answered == 0
    finally:
        core.worker.stop()


def test_solver_fault_gives_zero_and_fault_reset_recovers():
    s = FakeSession()
    core, faults = make_core(s, ramp_s=0.0)
    try:
        core.answer(sample(0))
        wait_until(lambda: core.worker.updates == 1, "the placed blade")
        s.raise_next = InstabilityError("test blow-up")
        core.answer(sample(1))
        wait_until(lambda: core.guard.state == FAULT, "the fault")
        assert isinstance(faults[0], InstabilityError) and core.worker.faulted
        assert core.guard.state == FAULT
        for k in range(2, 6):
            _, w, _ = core.answer(sample(k))
            assert np.all(w == 0.0)
        n = len(s.calls)
        assert n == 2                                  # no step while faulted
        s.raise_next = None
        core.reset()
        assert core.guard.state == OK and not core.worker.faulted
        assert core.worker.model is None and s.calls[-1][0] == "reset"
        core.answer(sample(10))                        # placed as a first pose again
        wait_until(lambda: core.worker.model is not None, "the placed blade")
        assert s.calls[-1][0] == "place"
    finally:
        core.worker.stop()


def _lag_on_virtual_clock(max_update_poses, speed=0.5, n=400):
    """On the virtual clock, an FE whose update lasts the model time it covers over speed, plus
    0.1 ms: (how many poses each answer's model is behind the answered pose (n,), the model
    time of each update (s), the number of updates)."""
    from corneal_cut_sim.haptic.bench import virtual_stream
    s = FakeSession()
    worker = FEWorker(s, threading.Lock(), SecantStiffness(2000.0), max_update_poses,
                      keep_history=True)
    tips = np.array([[0.0, 0.0, Z0 - 1e-6 * k] for k in range(n)])   # 1 mm/s at 1 kHz
    rot = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])

    def cost():
        h = worker.history
        return (h[-1][0] - h[-2][0] if len(h) > 1 else 0.0) / speed + 1e-4
    stream, updates = virtual_stream(s, tips, rot, worker, cost)
    # the model of version v stepped history[v]'s pose; its index from the tip's depth
    stepped = np.array([round((Z0 - h[1][2]) * 1e6) for h in worker.history])
    v = stream["version"]
    lag = np.where(v >= 0, np.arange(n) - stepped[np.maximum(v, 0)], 0)
    return lag, np.diff([h[0] for h in worker.history]), updates


def test_on_a_virtual_clock_the_cap_bounds_the_lag_of_a_slow_fe():
    """An FE at half real time: with the cap of 2 pose intervals each update covers 2 ms of
    model time and lasts 4.1 ms, so an answer's model is at most two updates behind the hand
    (9 poses); without a cap the updates grow, and so does the lag."""
    lag, dts, updates = _lag_on_virtual_clock(2.0)
    assert dts.max() == pytest.approx(2e-3) and updates > 80
    assert lag.max() <= 9
    lag_free, dts_free, _ = _lag_on_virtual_clock(1000.0)
    assert dts_free.max() > 50e-3 and lag_free.max() > 100
