"""The answering path of teleoperation: every accepted pose answered at once.

:meth:`TeleopCore.answer` runs the stateful pose checks, hands the pose to the FE worker (latest
wins) and returns the guarded wrench of the latest local model at that pose, without waiting
for the FE. ROS-free: the node calls it from its subscription callback.
"""
import threading
import time

from corneal_cut_sim.haptic.fe_worker import FEWorker
from corneal_cut_sim.haptic.guard import OutputGuard
from corneal_cut_sim.haptic.local_model import SecantStiffness
from corneal_cut_sim.node_checks import PoseRejected


def make_worker(session, lock, p, **worker_options):
    """An FEWorker (not started) over session from the node's parameter values p
    (max_stiffness_n_m, fe_update_max_poses, solver_threads; solver_threads 0: numba's default,
    see placement); worker_options go to :class:`FEWorker`."""
    return FEWorker(session, lock, SecantStiffness(p["max_stiffness_n_m"]),
                    p["fe_update_max_poses"], solver_threads=p["solver_threads"],
                    **worker_options)


def make_guard(p):
    """The OutputGuard of the node's parameter values p (max_force_n, max_force_step_n,
    stale_timeout_s, output_ramp_s)."""
    return OutputGuard(p["max_force_n"], p["max_force_step_n"], p["stale_timeout_s"],
                       p["output_ramp_s"])


def make_teleop(session, lock, gate, p, **worker_options):
    """A TeleopCore over session from the node's parameter values p (see make_worker and
    make_guard); its FE worker started. worker_options go to :class:`FEWorker`
    (after_update, on_fault, keep_history)."""
    return TeleopCore(gate, make_worker(session, lock, p, **worker_options).start(),
                      make_guard(p))


class TeleopCore:
    """gate: a PoseGate; worker: an FEWorker (started); guard: an OutputGuard. ``clock``: the
    monotonic clock (s) of the guard's ramps."""

    def __init__(self, gate, worker, guard, clock=time.monotonic):
        self.gate, self.worker, self.guard, self.clock = gate, worker, guard, clock
        self.answered = 0
        self._lock = threading.Lock()  # the guard is driven from the answering thread, the
        #                                worker (fault) and the timer

    def answer(self, sample):
        """(AcceptedPose, wrench (6,) N, N m about the pose's tip, LocalModel or None) for a
        PoseSample; raises PoseRejected (nothing changes then)."""
        acc = self.gate.check(sample)
        if acc.first:
            with self.worker.lock:  # the worker is idle after a reset: no wait
                inside = self.worker.session.blade_inside(acc.tip, acc.rotation)
            if inside:
                raise PoseRejected("inside_tissue", "the first pose after a reset puts the "
                                   "blade inside the tissue: it must start outside")
        self.gate.commit(acc)
        self.worker.submit(acc)
        model = self.worker.model
        target = model.evaluate(acc.tip) if model is not None else None
        with self._lock:
            w = self.guard.output(target, self.clock())
        self.answered += 1
        return acc, w, model

    def fault(self):
        """The solver failed: the output fades to zero, FAULT until :meth:`reset`."""
        with self._lock:
            self.guard.fault(self.clock())

    def reset(self):
        """Pressurised state again, fault cleared, output faded from where it is; the next pose
        is a first pose. Returns the poses the worker dropped."""
        dropped = self.worker.reset()
        self.gate.reset()
        with self._lock:
            self.guard.reset(self.clock())
        return dropped

    def tick(self):
        """Stale-input check (timer): the wrench (6,) to publish now, or None."""
        with self._lock:
            return self.guard.tick(self.clock())

    def model_age_s(self):
        m = self.worker.model
        return self.clock() - m.wall_s if m is not None else float("nan")
