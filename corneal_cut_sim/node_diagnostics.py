"""The node's diagnostic statuses, ROS-free: what each level means, from per-window figures.

Five statuses per report (msg_docs/diagnostics.md): ``input`` (the poses of the reporting
window: received, rejected by reason), ``input rate`` (:class:`FrequencyStatus`), ``input
stamps`` (:class:`StampStatus`), ``solver`` and ``output``. Counts that set a level are those
of the window since the last report, so a rejection shows once, not for ever; the totals since
start-up or the last ``~/reset`` are reported beside them. A window without poses is STALE.

The two rate and stamp checks follow diagnostic_updater's FrequencyStatus and TimeStampStatus
(the same windows, tolerances and messages), except that no data in the window is STALE (the
poses stopped) rather than ERROR / WARN. Times are seconds of the node's clock, passed in.
Levels are the DiagnosticStatus byte values.
"""
import math
import threading
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass
class Status:
    """One DiagnosticStatus as plain data: name suffix, level, message, [(key, value)]."""

    name: str
    level: int
    message: str
    values: list = field(default_factory=list)


class FrequencyStatus:
    """Rate of events (poses) over the last ``window_size`` reports, as diagnostic_updater's
    FrequencyStatus: WARN "Frequency too low." below min_hz (1 - tolerance), "Frequency too
    high." above max_hz (1 + tolerance); min_hz 0 and max_hz inf: any rate is OK."""

    def __init__(self, min_hz=0.0, max_hz=math.inf, tolerance=0.1, window_size=5, now_s=0.0):
        self.min_hz, self.max_hz = float(min_hz), float(max_hz)
        self.tolerance, self.window_size = float(tolerance), int(window_size)
        self._lock = threading.Lock()
        self.count = 0
        self.clear(now_s)

    def clear(self, now_s):
        """Forget the history (the window restarts at now_s)."""
        with self._lock:
            self._times = [float(now_s)] * self.window_size
            self._seq = [self.count] * self.window_size
            self._index = 0

    def event(self):
        with self._lock:
            self.count += 1

    def run(self, now_s):
        """Status of the window ending now (and advance the window)."""
        with self._lock:
            events = self.count - self._seq[self._index]
            span = now_s - self._times[self._index]
            self._times[self._index], self._seq[self._index] = now_s, self.count
            self._index = (self._index + 1) % self.window_size
            total = self.count
        freq = events / span if span > 0 else math.nan
        if events == 0:
            level, msg = STALE, "No events recorded."
        elif freq < self.min_hz * (1.0 - self.tolerance):
            level, msg = WARN, "Frequency too low."
        elif freq > self.max_hz * (1.0 + self.tolerance):
            level, msg = WARN, "Frequency too high."
        else:
            level, msg = OK, "Desired frequency met"
        values = [("rate_window_events", events), ("rate_events_total", total),
                  ("rate_window_s", span), ("rate_hz", freq)]
        if self.min_hz == self.max_hz:
            values.append(("rate_target_hz", self.min_hz))
        else:
            values += [("rate_min_acceptable_hz", self.min_hz * (1.0 - self.tolerance)),
                       ("rate_max_acceptable_hz", self.max_hz * (1.0 + self.tolerance))]
        return Status("input rate", level, msg, values)


class StampStatus:
    """Delay now - stamp (s) of the poses in the window, as diagnostic_updater's
    TimeStampStatus: ERROR when a delay was above ``max_delay_s`` ("Timestamps too far in past
    seen."), below ``min_delay_s`` ("... in future ...") or a stamp was zero."""

    def __init__(self, min_delay_s=-1.0, max_delay_s=5.0):
        self.min_delay_s, self.max_delay_s = float(min_delay_s), float(max_delay_s)
        self._lock = threading.Lock()
        self.late_reports = self.early_reports = self.zero_reports = 0
        self._clear_window()

    def _clear_window(self):
        self._n = self._late = self._early = self._zero = 0
        self._min = self._max = math.nan

    def tick(self, stamp_s, now_s):
        with self._lock:
            self._n += 1
            if stamp_s == 0:
                self._zero += 1
                return
            d = now_s - stamp_s
            self._min = d if not self._min <= d else self._min
            self._max = d if not self._max >= d else self._max
            self._late += d > self.max_delay_s
            self._early += d < self.min_delay_s

    def run(self):
        """Status of the window since the last run (and clear it)."""
        with self._lock:
            n, late, early, zero, lo, hi = (self._n, self._late, self._early, self._zero,
                                            self._min, self._max)
            self.late_reports += late > 0
            self.early_reports += early > 0
            self.zero_reports += zero > 0
            self._clear_window()
        if n == 0:
            level, msg = STALE, "No data since last update."
        else:
            level, msgs = OK, []
            if early:
                msgs.append("Timestamps too far in future seen.")
            if late:
                msgs.append("Timestamps too far in past seen.")
            if zero:
                msgs.append("Zero timestamp seen.")
            level = ERROR if msgs else OK
            msg = " ".join(msgs) or "Timestamps are reasonable."
        return Status("input stamps", level, msg, [
            ("stamp_delay_min_s", lo), ("stamp_delay_max_s", hi),
            ("stamp_delay_min_acceptable_s", self.min_delay_s),
            ("stamp_delay_max_acceptable_s", self.max_delay_s),
            ("stamp_late_poses", late), ("stamp_early_poses", early),
            ("stamp_zero_poses", zero), ("stamp_late_reports", self.late_reports),
            ("stamp_early_reports", self.early_reports),
            ("stamp_zero_reports", self.zero_reports)])


class WindowCounts:
    """Counts of the reporting window: :meth:`add` during it, :meth:`take` at the report."""

    def __init__(self):
        self._lock = threading.Lock()
        self._counts = {}

    def add(self, key, n=1):
        with self._lock:
            self._counts[key] = self._counts.get(key, 0) + n

    def take(self):
        with self._lock:
            out, self._counts = self._counts, {}
        return out


#: the keys of the node's figures each status carries (the rest: input)
SOLVER_KEYS = ("real_time_factor", "real_time_factor_total", "model_time_s", "solver_step_s",
               "kinetic_to_internal_energy", "kinetic_energy_j", "internal_energy_j",
               "deleted_elements", "last_error", "mode", "fe_updates", "fe_update_rate_hz",
               "fe_real_time_factor", "fe_real_time_factor_total", "poses_superseded",
               "local_model_age_s", "fe_solver_threads")
OUTPUT_KEYS = ("operating_state", "wrenches_published", "window_wrenches_published",
               "latency_poses", "latency_p50_s", "latency_p99_s", "latency_max_s", "state",
               "fault_reason", "clamp_active", "clamped_poses", "rate_limit_active",
               "rate_limited_poses", "fade_wrenches")


def statuses(d, reasons, window_s):
    """The input, solver and output statuses of the node's figures ``d`` (ordered dict, see
    the node's ``diagnostics()``; ``window.*`` keys the window's counts); ``reasons``: every
    rejection reason; window_s: the window's length (s)."""
    inp = [(k, v) for k, v in d.items() if k not in SOLVER_KEYS and k not in OUTPUT_KEYS]
    received = d["window_poses_received"]
    rejected = {r: d[f"window.rejected.{r}"] for r in reasons if d[f"window.rejected.{r}"]}
    if received == 0:
        level = STALE
        msg = (f"no pose in the last {window_s:.3g} s" if d["poses_received"]
               else "no pose received yet")
    elif rejected or d["foreign_type_publishers"]:
        level = WARN
        msg = f"{sum(rejected.values())} of {received} pose(s) rejected in the last " \
              f"{window_s:.3g} s" + (f" ({', '.join(f'{r}: {n}' for r, n in rejected.items())})"
                                     if rejected else "")
        if d["foreign_type_publishers"]:
            msg += f"; {d['foreign_type_publishers']} foreign-type publisher(s) on the pose topic"
    else:
        level, msg = OK, f"{received} pose(s) in the last {window_s:.3g} s, none rejected"
    out = [Status("input", level, msg, inp)]

    sol = [(k, d[k]) for k in SOLVER_KEYS if k in d]
    if not d["configured"]:
        out.append(Status("solver", STALE, "no model: the node is not configured", sol))
    elif d["last_error"]:
        out.append(Status("solver", ERROR, d["last_error"], sol))
    else:
        out.append(Status("solver", OK, f"model at {d['model_time_s']:.6g} s", sol))

    res = [(k, d[k]) for k in OUTPUT_KEYS if k in d]
    n = d["window_wrenches_published"]
    if d.get("state") == "FAULT":  # teleop's guard; stale input recovers by itself
        level = ERROR if d["fault_reason"] == "solver_error" else WARN
        msg = f"FAULT ({d['fault_reason']}): the wrench fades to zero"
    elif d["operating_state"] == "DISABLED":
        level, msg = OK, "disabled: no output"
    else:
        level, msg = OK, f"{n} wrench(es) in the last {window_s:.3g} s"
    out.append(Status("output", level, msg, res))
    return out
