"""The FE on its own thread, latest pose wins: after each update it publishes a LocalModel.

:meth:`FEWorker.submit` hands over an accepted pose; the worker, when it finishes an update,
takes the newest one (those in between are superseded, counted, never stepped). A first pose
(after a reset) is never superseded: it places the blade. Model time: each update advances by
the stamp gap to the last stepped pose, at most ``max_update_poses`` (the node's
``fe_update_max_poses``, 2) of the client's pose intervals (a running mean of the stamps'
gaps). An FE slower than real time then moves the blade to the newest pose in less model time
than the hand took, so it stays about two poses behind the hand instead of falling ever
further behind; the model is rate-independent (the cut law and the puncture are; the force
moves 0.5 % between 1 and 2 mm/s), so the faster blade changes little. The cap sets the lag,
and the lag the error at the puncture, where the force drops within a pose: on a virtual clock
(:func:`haptic.bench.virtual_fidelity`: the real FE, estimator and guard, each update costing
its steps, 240 us each over a speed factor, and 130 us besides), the whole eye's 1 kHz stream
differed from the exact replay by RMS 0.0024 N with a cap of 2 poses against 0.0052-0.0061 N
with 5 at speeds 0.8-0.9, 0.0038 against 0.0062 N at 0.6, and 0.0022 N with either at 1.1
and 1.3 (where the FE keeps up and the cap does not act). A cap in pose
intervals, not seconds, serves a 200 Hz client as a 1 kHz one. ``advance_to_pose`` releases
the GIL inside numba, so the answering thread runs meanwhile. The session is touched only
under ``lock``.
"""
import math
import threading
import time

import numpy as np

from corneal_cut_sim.haptic.local_model import LocalModel
from corneal_cut_sim.haptic.placement import fe_threads


class FEWorker:
    """session: a CuttingSession; lock: held while the session is touched (shared with the
    markers); estimator: a SecantStiffness; max_update_poses: the most model time an update
    covers, in the client's pose intervals (>= 1); solver_threads: numba threads of this thread (0:
    numba's default, see placement.fe_threads; resolved in :attr:`solver_threads`);
    after_update(model, wrench,
    stepped): called with the lock held after each update; on_fault(exc): after the session
    raised (the worker then idles until :meth:`reset`). keep_history: keep every stepped pose
    (t s, tip (3,), rotation (3, 3), first) in :attr:`history`."""

    def __init__(self, session, lock, estimator, max_update_poses, *, solver_threads=0,
                 after_update=None, on_fault=None, keep_history=False):
        self.session, self.lock, self.estimator = session, lock, estimator
        self.max_update_poses = float(max_update_poses)
        self.solver_threads = fe_threads(solver_threads)
        self.after_update, self.on_fault = after_update, on_fault
        self.history = [] if keep_history else None
        self.model = None                # the latest LocalModel (None: no pose stepped)
        self.faulted = False
        self._cv = threading.Condition()
        self._first = self._latest = None
        self._stop = False
        self._epoch = 0                  # bumps on reset: an update of an older epoch is dropped
        self._last = None                # (stamp ns, tip) of the last stepped pose
        self._t = 0.0                    # model time of the last stepped pose (s)
        self._stamp_in = None            # stamp (ns) of the last submitted pose
        self._gap_s = None               # the client's pose interval (s): running mean
        self._version = -1
        self.submitted = self.superseded = self.updates = 0
        self._window = [0, 0.0, 0.0]     # updates, model s, wall s since the last take
        self._total = [0, 0.0, 0.0]
        self._thread = threading.Thread(target=self._run, name="fe_worker", daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self, timeout=30.0):
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    # -- input ----------------------------------------------------------------------------
    def submit(self, accepted):
        """Hand over an AcceptedPose (node_checks); it supersedes a waiting one."""
        with self._cv:
            self.submitted += 1
            self._note_gap(accepted)
            if accepted.first:
                self.superseded += self._latest is not None
                self._first, self._latest = accepted, None
            else:
                self.superseded += self._latest is not None
                self._latest = accepted
            self._cv.notify()

    def _note_gap(self, accepted):
        """The running mean of the client's pose interval, from the stamps (over about the last
        8 poses; a gap above 4x the mean counts as 4x, so a pause of the hand does not loosen
        the cap for long, while a lower pose rate is taken within a few poses)."""
        stamp = accepted.sample.stamp_ns
        if accepted.first or self._stamp_in is None:
            self._gap_s = None
        else:
            gap = (stamp - self._stamp_in) * 1e-9
            if self._gap_s is None:
                self._gap_s = gap
            elif gap > 0:
                self._gap_s += (min(gap, 4.0 * self._gap_s) - self._gap_s) / 8.0
        self._stamp_in = stamp

    @property
    def max_update_s(self):
        """The most model time (s) the next update covers (inf before the pose interval is
        known)."""
        gap = self._gap_s
        return math.inf if gap is None else self.max_update_poses * gap

    @property
    def pose_waiting(self):
        """Whether a submitted pose waits for the next update (read without the lock: a
        hint, for work that can wait while the FE has poses to step)."""
        return self._first is not None or self._latest is not None

    def reset(self):
        """Drop waiting poses, wait for the update in progress, restore the pressurised state,
        clear a fault. Returns the poses dropped."""
        with self._cv:
            dropped = (self._first is not None) + (self._latest is not None)
            self._first = self._latest = None
            self._stamp_in = self._gap_s = None
            self._epoch += 1
        with self.lock:
            self.session.reset()
            self.estimator.reset()
            self.model, self.faulted, self._last, self._t = None, False, None, 0.0
            if self.history is not None:
                self.history.clear()
        return dropped

    # -- the thread -----------------------------------------------------------------------
    def _run(self):
        import numba
        numba.set_num_threads(self.solver_threads)
        while True:
            with self._cv:
                while self._first is None and self._latest is None and not self._stop:
                    self._cv.wait(0.1)
                if self._stop:
                    return
                if self._first is not None:
                    acc, self._first = self._first, None
                else:
                    acc, self._latest = self._latest, None
                epoch = self._epoch
            with self.lock:
                if epoch != self._epoch or self.faulted:
                    continue
                try:
                    self._update(acc)
                except Exception as exc:  # noqa: BLE001 - any failure is a solver fault
                    self.faulted = True
                    if self.on_fault is not None:
                        self.on_fault(exc)

    def _update(self, acc):
        """Step the session to an accepted pose (lock held) and publish the model."""
        s = self.session
        stamp = acc.sample.stamp_ns
        wall0 = time.perf_counter()
        if acc.first or self._last is None:
            s.place_blade(acc.tip, acc.rotation)
            w, pos, t = s.wrench(), acc.tip.copy(), 0.0
            moved = math.inf                 # the placement: the window's first pair
            self.estimator.reset()
        else:
            dt = min((stamp - self._last[0]) * 1e-9, self.max_update_s)
            t = self._t + dt
            w = s.advance_to_pose(t, acc.tip, acc.rotation)
            pos = 0.5 * (self._last[1] + acc.tip)
            moved = math.dist(self._last[1], acc.tip)
            wall = time.perf_counter() - wall0
            for acc_ in (self._window, self._total):
                acc_[0] += 1
                acc_[1] += dt
                acc_[2] += wall
        k = self.estimator.update(pos, w[:3], moved)
        self._last, self._t = (stamp, acc.tip.copy()), t
        self._version += 1
        self.updates += 1
        if self.history is not None:
            self.history.append((t, acc.tip.copy(), acc.rotation.copy(), acc.first))
        self.model = LocalModel(np.array(w, float), pos, k, stamp, time.monotonic(),
                                self._version)
        if self.after_update is not None:
            self.after_update(self.model, w, acc)

    # -- figures --------------------------------------------------------------------------
    def take_window(self):
        """(updates, model s, wall s) since the last call, and the totals; resets the window."""
        win, self._window = self._window, [0, 0.0, 0.0]
        return tuple(win), tuple(self._total)
