"""`bench --node`: replay a bag (default: the committed 2 mm/s fixture) through the node over
DDS at real time and measure it. Reported, never asserted.

* latency: pose published by the harness -> its wrench received by the harness (s), over the
  answered poses: includes DDS both ways, the node's queue wait and the FE step;
* real-time factor: simulated time answered (first to last wrench stamp) / wall time (first
  pose sent to last wrench received); >= 1 means the node keeps up with the input;
* node_real_time_factor: the node's own figure (model time advanced / wall time stepping,
  ``real_time_factor_total`` of its last diagnostics), which leaves DDS and queueing out.
"""
import math
import tempfile
from pathlib import Path

#: the committed fixture in a source checkout (absent in an installed package)
FIXTURE_2MM = Path(__file__).resolve().parents[2] / "test" / "fixtures" / "mcap" / "insertion_2mm_s"


def _finite_or_none(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def run(bag=None, rate=1.0, fast=False, in_process=False, node_args=(), timeout_s=600.0,
        node_command=None):
    """Replay and measure; returns a dict (see :func:`format_report`; NaN as None). Raises
    BagError if the bag is missing or unreadable, ReplayError if the node fails."""
    from corneal_cut_sim.bags.errors import BagError
    from corneal_cut_sim.bags.replay import replay
    from corneal_cut_sim.bags.summary import diagnostic_number
    bag = Path(bag) if bag is not None else FIXTURE_2MM
    if not bag.exists():
        raise BagError(f"bag {bag} does not exist (the 2 mm/s fixture is in a source checkout "
                       "only; pass --bag, e.g. one made by make-bags)")
    with tempfile.TemporaryDirectory(prefix="bench-node-") as d:
        r = replay(bag, Path(d) / "out", rate=rate, fast=fast, in_process=in_process,
                   node_args=node_args, node_command=node_command, timeout_s=timeout_s,
                   log=lambda _t: None)
    p50, p99 = r.latency_percentiles()
    diag = r.last_diagnostics()
    span = (int(r.bag.stamp_ns[-1]) - int(r.bag.stamp_ns[0])) * 1e-9
    rep = {"bag": str(bag), "mode": r.mode, "node": "in process" if in_process else "process",
            "poses": len(r.bag), "bag_duration_s": span, "input_rate_hz": (len(r.bag) - 1) / span
            if span > 0 else math.nan, "wrenches": len(r.matched()),
            "rejected": r.rejected(), "latency_p50_ms": p50 * 1e3, "latency_p99_ms": p99 * 1e3,
            "latency_max_ms": max(r.latency_s) * 1e3 if r.latency_s else math.nan,
            "real_time_factor": r.real_time_factor(), "wall_s": r.wall_s,
            "node_real_time_factor": diagnostic_number(diag, "real_time_factor_total")}
    return {k: _finite_or_none(v) for k, v in rep.items()}


def format_report(rep):
    rep = {k: (math.nan if v is None else v) for k, v in rep.items()}
    rej = {k: v for k, v in rep["rejected"].items() if v}
    return (f"node replay of {rep['bag']} ({rep['poses']} poses at {rep['input_rate_hz']:.0f} Hz "
            f"over {rep['bag_duration_s']:.3f} s, {rep['mode']}, node {rep['node']})\n"
            f"  wrenches           {rep['wrenches']} of {rep['poses']}"
            + (f"; rejected {rej}" if rej else "") + "\n"
            f"  latency pose->wrench  p50 {rep['latency_p50_ms']:.2f} ms, p99 "
            f"{rep['latency_p99_ms']:.2f} ms, max {rep['latency_max_ms']:.2f} ms\n"
            f"  real-time factor   {rep['real_time_factor']:.4g} (simulated / wall, end to end); "
            f"node's own {rep['node_real_time_factor']:.4g}\n"
            f"  goal (realtime mesh, 1 kHz input): real-time factor >= 1, p99 <= 5 ms")
