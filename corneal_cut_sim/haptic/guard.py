"""The output guard of the teleoperation path: what reaches the haptic master never spikes.

Per answered pose, :meth:`OutputGuard.output` turns the local model's wrench (the target) into
the published one:

1. clamp: a force above ``max_force_n`` scales the whole wrench down to it (the line of action
   kept);
2. fade: after a transition (fault, stale input, recovery, reset) the output crossfades
   linearly, over ``ramp_s`` of wall time, from what it was to the new target (zero while
   FAULT);
3. rate limit: the force changes by at most ``max_force_step_n`` per answer (the moment by the
   same fraction).

The output stays in the clamp's ball (each stage mixes points of it). States: ``OK`` and
``FAULT`` with a reason: ``stale_input`` (no pose for ``stale_timeout_s``; :meth:`tick`, on
a timer, reports the ramp to zero; the next pose recovers) or ``solver_error`` (:meth:`fault`;
poses are answered with the ramp to zero, then zero, until :meth:`reset`). Times are monotonic
seconds passed in by the caller.
"""
import math

import numpy as np

OK, FAULT = "OK", "FAULT"
STALE, SOLVER = "stale_input", "solver_error"


class OutputGuard:
    def __init__(self, max_force_n, max_force_step_n, stale_timeout_s, ramp_s):
        self.max_force_n = float(max_force_n)
        self.max_force_step_n = float(max_force_step_n)
        self.stale_timeout_s = float(stale_timeout_s)
        self.ramp_s = float(ramp_s)
        self.state, self.reason = OK, ""
        self.last = np.zeros(6)          # the last output wrench (6,)
        self.last_input_s = None         # monotonic time of the last answered pose
        self._fade = None                # (start s, from wrench (6,)) or None
        self.clamped = self.rate_limited = 0   # answers the clamp / the rate limit changed
        self.clamp_active = self.rate_limit_active = False   # on the last answer

    # -- transitions ------------------------------------------------------------------------
    def _start_fade(self, now_s):
        self._fade = (now_s, self.last.copy())

    def fault(self, now_s, reason=SOLVER):
        """Go to FAULT (reason :data:`SOLVER` or :data:`STALE`): the output fades to zero."""
        if self.state == FAULT and self.reason == SOLVER:
            return
        self.state, self.reason = FAULT, reason
        self._start_fade(now_s)

    def reset(self, now_s):
        """Clear any fault; the output fades from where it is to the next targets."""
        self.state, self.reason = OK, ""
        self._start_fade(now_s)

    # -- output -----------------------------------------------------------------------------
    def _clamp(self, w):
        f = math.hypot(*w[:3].tolist())
        self.clamp_active = f > self.max_force_n
        if self.clamp_active:
            self.clamped += 1
            return w * (self.max_force_n / f)
        return w

    def _shape(self, target, now_s):
        """Fade, then rate limit, towards target (6,) (already clamped)."""
        w = target
        if self._fade is not None:
            t0, w_from = self._fade
            a = (now_s - t0) / self.ramp_s if self.ramp_s > 0 else 1.0
            if a >= 1.0:
                self._fade = None
            else:
                a = max(a, 0.0)
                w = (1.0 - a) * w_from + a * target
        d = w - self.last
        df = math.hypot(*d[:3].tolist())
        self.rate_limit_active = df > self.max_force_step_n
        if self.rate_limit_active:
            self.rate_limited += 1
            w = self.last + d * (self.max_force_step_n / df)
        self.last = w
        return w.copy()

    def output(self, target, now_s):
        """The wrench (6,) to publish for a pose answered now with target (6,) (None: no model
        yet, zero). A pose after stale input recovers (fade back in)."""
        if self.state == FAULT and self.reason == STALE:
            self.state, self.reason = OK, ""
            self._start_fade(now_s)
        self.last_input_s = now_s
        t = np.zeros(6) if target is None or self.state == FAULT \
            else self._clamp(np.asarray(target, float))
        return self._shape(t, now_s)

    def tick(self, now_s):
        """Timer: after ``stale_timeout_s`` without a pose, FAULT (stale_input). Returns the
        wrench (6,) to publish now while an output without poses is still fading to zero (the
        last one returned is exactly zero), else None."""
        if self.last_input_s is None:
            return None
        if self.state == OK and now_s - self.last_input_s > self.stale_timeout_s:
            self.fault(now_s, STALE)
        if self.state == FAULT and self.reason == STALE and np.any(self.last != 0.0):
            return self._shape(np.zeros(6), now_s)
        return None
