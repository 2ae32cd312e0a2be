"""What a replay produced, without ROS: the wrenches matched to their poses, their trace (as
`simulate` writes it), PQRST features, rejected inputs, latencies, and the printed summary."""
import math
from dataclasses import dataclass, field

import numpy as np

from corneal_cut_sim.analysis.features import describe_features, features_of
from corneal_cut_sim.bags.writer import stamp_ns, typestore
from corneal_cut_sim.interface import DIAGNOSTICS, MARKERS, WRENCH
from corneal_cut_sim.scenario.keratome import quaternion_to_matrix
from corneal_cut_sim.scenario.trace import Sample, Trace

WRENCH_TOPIC, MARKERS_TOPIC, DIAGNOSTICS_TOPIC = WRENCH.name, MARKERS.name, DIAGNOSTICS.name
#: the node's topics a replay records: name -> message type
RECORDED_TYPES = {t.name: t.type for t in (WRENCH, MARKERS, DIAGNOSTICS)}


@dataclass
class Wrench:
    """One received WrenchStamped: header stamp (int ns), frame, force (3,) N, torque (3,) N m
    (as published: about the frame origin unless the node is told otherwise)."""

    stamp_ns: int
    frame_id: str
    force: np.ndarray
    torque: np.ndarray

    @classmethod
    def from_cdr(cls, data):
        m = typestore().deserialize_cdr(data, RECORDED_TYPES[WRENCH_TOPIC])
        f, t = m.wrench.force, m.wrench.torque
        return cls(stamp_ns(m.header.stamp), m.header.frame_id, np.array([f.x, f.y, f.z]),
                   np.array([t.x, t.y, t.z]))

    def vector(self):
        return np.concatenate([self.force, self.torque])


def diagnostic_values(data):
    """{key: value} over every status of a serialized DiagnosticArray ("status name/key" when
    two statuses share a key)."""
    m = typestore().deserialize_cdr(data, RECORDED_TYPES[DIAGNOSTICS_TOPIC])
    out = {}
    for st in m.status:
        for kv in st.values:
            key = kv.key if kv.key not in out else f"{st.name}/{kv.key}"
            out[key] = kv.value
    return out


def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def rejected_counts(values):
    """{reason: count} from diagnostic values: keys 'rejected.<reason>' (the node's), also
    'rejected_<reason>'; 'rejected_total' (or a bare 'rejected') is the total, key 'total'."""
    out = {}
    for key, value in values.items():
        k = key.strip().lower()
        if not k.startswith("rejected"):
            continue
        reason = k[len("rejected"):].lstrip("._/ :").strip() or "total"
        n = _number(value)
        if math.isfinite(n):
            out[reason] = int(n)
    return out


def rejected_total(values):
    counts = rejected_counts(values)
    if "total" in counts:
        return counts["total"]
    return sum(counts.values())


def diagnostic_number(values, key):
    """The number under `key` of diagnostic values ({key: text}); NaN if absent or not a number."""
    return _number(values.get(key))


@dataclass
class ReplayResult:
    """Everything a replay collected. wrenches: in arrival order; diagnostics: [(arrival index
    of the wrench count then, values)]; latency_s: pose publish -> wrench arrival per answered
    pose (s); wall_s: first pose sent -> last message; counts: messages recorded per topic."""

    bag: object
    mode: str
    wrenches: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    latency_s: list = field(default_factory=list)
    wall_s: float = math.nan
    counts: dict = field(default_factory=dict)
    out_path: object = None
    partial: str = ""
    sent_at: dict = field(default_factory=dict)   # real-time mode: stamp -> monotonic send time
    t_start: float = math.nan
    markers: list = field(default_factory=list)  # received /cornea/markers (log ns, data)

    @property
    def poses_in(self):
        return len(self.bag)

    def last_diagnostics(self):
        return self.diagnostics[-1][1] if self.diagnostics else {}

    def rejected(self):
        """{reason: count} of the last diagnostics (the node's counts since it started)."""
        return {k: v for k, v in rejected_counts(self.last_diagnostics()).items() if k != "total"}

    def matched(self):
        """[(pose index, Wrench)] for the wrenches whose stamp is that of a pose, in pose order."""
        index = {int(s): k for k, s in enumerate(self.bag.stamp_ns)}
        pairs = [(index[w.stamp_ns], w) for w in self.wrenches if w.stamp_ns in index]
        return sorted(pairs, key=lambda p: p[0])

    def insertion_frame(self):
        """(origin (3,), axis (3,), offset m): insertion = (tip - origin) . axis - offset. With a
        make-bags scenario: from the first pose, minus the approach (so 0 at first contact, as
        in simulate); otherwise from the first pose along the blade's +x axis."""
        origin = self.bag.tip_m[0]
        axis = quaternion_to_matrix(self.bag.quaternion[0], tol=1e-3)[:, 0]
        scen = self.bag.scenario() or {}
        return origin, axis, float(scen.get("approach_m", 0.0))

    def trace(self, moment_about="frame_origin"):
        """The :class:`~corneal_cut_sim.scenario.trace.Trace` of the matched wrenches, one sample
        each: time from the first pose, insertion, wrench with moments about the tip, axial force
        -F.axis, and the deleted elements / energies of the latest diagnostics before it (-1 /
        NaN if none)."""
        origin, axis, offset = self.insertion_frame()
        t0 = int(self.bag.stamp_ns[0])
        diag_at = self._diagnostics_by_arrival()
        out = []
        for k, w in self.matched():
            tip = self.bag.tip_m[k]
            torque = w.torque - np.cross(tip, w.force) if moment_about == "frame_origin" else w.torque
            d = diag_at(w)
            deleted = diagnostic_number(d, "deleted_elements")
            out.append(Sample((w.stamp_ns - t0) * 1e-9, float((tip - origin) @ axis) - offset,
                              w.force, torque, -float(w.force @ axis),
                              int(deleted) if math.isfinite(deleted) else -1,
                              diagnostic_number(d, "kinetic_energy_j"),
                              diagnostic_number(d, "internal_energy_j")))
        return Trace.from_samples(out)

    def _diagnostics_by_arrival(self):
        order = {id(w): i for i, w in enumerate(self.wrenches)}
        diags = self.diagnostics

        def at(w):
            i = order[id(w)]
            best = {}
            for n_before, values in diags:
                if n_before <= i + 1:
                    best = values
                else:
                    break
            return best
        return at

    def insertion_trace(self, trace=None):
        """The trace (default :meth:`trace`) over the insertion and hold: the retract is left
        out, where the insertion goes back."""
        return (self.trace() if trace is None else trace).until_retract()

    def features(self, trace=None):
        """features_of (analysis.features: PQRST and the cutting force) of the axial force over
        the insertion and hold (:meth:`insertion_trace`); None for fewer than 3 samples."""
        part = self.insertion_trace(trace)
        return features_of(part) if len(part) >= 3 else None

    def real_time_factor(self):
        """Simulated time answered (first to last matched wrench) over the wall time."""
        m = self.matched()
        if len(m) < 2 or not self.wall_s > 0:
            return math.nan
        span = (m[-1][1].stamp_ns - m[0][1].stamp_ns) * 1e-9
        return span / self.wall_s

    def latency_percentiles(self):
        if not self.latency_s:
            return math.nan, math.nan
        a = np.asarray(self.latency_s)
        return float(np.percentile(a, 50)), float(np.percentile(a, 99))

    def summary(self):
        """The printed summary (several lines)."""
        bag = self.bag
        span = (bag.stamp_ns[-1] - bag.stamp_ns[0]) * 1e-9
        m = self.matched()
        rej = self.rejected()
        lines = [f"replayed {bag.path} ({bag.storage}, {len(bag)} poses over {span:.3f} s) "
                 f"in {self.mode} mode",
                 f"  poses in        {len(bag)}",
                 f"  wrenches out    {len(self.wrenches)} ({len(m)} matching a pose stamp)",
                 f"  rejected inputs {sum(rej.values())}"
                 + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(rej.items()) if v) + ")"
                    if any(rej.values()) else "")]
        unanswered = len(bag) - len(m) - sum(rej.values())
        if unanswered > 0:
            lines.append(f"  unanswered      {unanswered} (neither a wrench nor a rejection seen)")
        trace = self.insertion_trace()
        if len(trace):
            i = int(np.argmax(trace.axial_force_n))
            lines.append(f"  peak axial force {trace.axial_force_n[i]:.4f} N at t = "
                         f"{trace.time_s[i]:.3f} s, insertion {trace.insertion_m[i] * 1e3:.3f} mm")
        f = self.features(trace)
        if f is not None:
            lines.append("  PQRST features of the axial force (insertion and hold):")
            lines += [f"    {line}" for line in
                      describe_features(f, reached_m=float(trace.insertion_m.max()))]
        p50, p99 = self.latency_percentiles()
        if math.isfinite(p50):
            lines.append(f"  latency pose->wrench p50 {p50 * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms")
        rtf = self.real_time_factor()
        if math.isfinite(rtf):
            lines.append(f"  real-time factor {rtf:.4g} (simulated time / wall time)")
        if self.out_path is not None:
            rec = ", ".join(f"{t} {self.counts.get(t, 0)}" for t in RECORDED_TYPES)
            lines.append(f"  wrote {self.out_path}: {rec}")
        if self.partial:
            lines.append(f"  PARTIAL: {self.partial}")
        return "\n".join(lines)
