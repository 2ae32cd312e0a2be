"""`bench --haptic`: the teleoperation path measured, reported and never asserted.

* in process: the answering path (:class:`TeleopCore.answer`, no ROS) fed a real-time 2 mm/s
  insertion at 1 kHz while the FE worker steps the node's whole-eye model; latency pose in ->
  wrench out; the FE's real-time factor and update rate;
* fidelity: that 1 kHz stream against the exact replay of the same poses (each stepped by the
  FE, the same session reset), RMS of the force difference and the largest change of the
  stream at the poses where a new local model arrived;
* the same fidelity on a virtual clock (:func:`virtual_fidelity`): the real FE, worker,
  estimator and guard, each update lasting its steps at the exact replay's measured cost per
  step over an FE speed factor: the design's fidelity as a function of the FE's speed, free of
  the host's speed from minute to minute;
* over DDS (:mod:`corneal_cut_sim.bags.haptic_client`, the ROS side): the node as its own
  process (mode teleop); this process publishes the insertion at 1 kHz stamped with the wall
  clock and takes the latency at the wrench's arrival;
* CPU per core over each phase (psutil, else /proc/stat).

Placement: the FE worker on numba's threads, unpinned; the answering path (this thread, or
the node's executor) at SCHED_FIFO where the OS grants it (see
:mod:`corneal_cut_sim.haptic.placement`).
"""
import contextlib
import math
import os
import threading
import time

import numpy as np

#: goals of the issue, shown next to the figures
GOALS = {"inprocess_p99_ms": 1.0, "dds_p50_ms": 2.0, "dds_p99_ms": 5.0, "fidelity_rms_n": 0.005,
         "update_jump_n": 0.02}
RATE_HZ = 1000.0
SPEED_M_S = 2e-3


class CpuMeter:
    """Busy fraction (%) of each core between start() and stop()."""

    def __init__(self):
        try:
            import psutil
            self._psutil = psutil
        except ImportError:
            self._psutil = None

    @staticmethod
    def _proc_stat():
        out = []
        with open("/proc/stat") as fh:
            for line in fh:
                if line.startswith("cpu") and line[3].isdigit():
                    v = [int(x) for x in line.split()[1:]]
                    out.append((sum(v), v[3] + v[4]))   # total, idle + iowait
        return out

    def start(self):
        if self._psutil is not None:
            self._psutil.cpu_percent(percpu=True)
        else:
            self._t0 = self._proc_stat()
        return self

    def stop(self):
        if self._psutil is not None:
            return [float(p) for p in self._psutil.cpu_percent(percpu=True)]
        t1 = self._proc_stat()
        return [100.0 * (1.0 - (i1 - i0) / max(1, a1 - a0))
                for (a0, i0), (a1, i1) in zip(self._t0, t1)]


def insertion_poses(cfg, seconds, rate_hz=RATE_HZ, speed_m_s=SPEED_M_S):
    """(tips (n, 3) m, rotation (3, 3), quaternion (4,)): the default entry's straight insertion
    at speed_m_s, starting approach_m outside the tissue, sampled at rate_hz for seconds."""
    from scipy.spatial.transform import Rotation
    from corneal_cut_sim.scenario.insertion import straight_poses
    tips, rot = straight_poses(cfg, seconds, rate_hz, speed_m_s)
    return tips, rot, Rotation.from_matrix(rot).as_quat()


def node_defaults():
    """{name: default} of the node's parameters (interface.PARAMETERS)."""
    from corneal_cut_sim import interface
    return {n: p.default for n, p in interface.PARAMETERS.items()}


def pace(target):
    """Sleep until perf_counter() reaches target (s): no busy wait (it would hold the GIL and
    a core the FE and the executor need)."""
    dt = target - time.perf_counter()
    if dt > 0:
        time.sleep(dt)


def percentiles_ms(lat_s):
    a = np.asarray(lat_s) * 1e3
    if a.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


def _session(progress):
    """(cfg, CuttingSession of the node's model), warmed up (scenario.insertion.warm_up): the
    JIT's compilation on a cold cache falls outside the timings."""
    from corneal_cut_sim.config import build_config
    from corneal_cut_sim.scenario.insertion import warm_up
    from corneal_cut_sim.scenario.session import CuttingSession
    cfg = build_config(overrides={"half": False})   # the node's model
    with progress.stage("bench --haptic: building the node's whole-eye model"):
        session = CuttingSession(cfg)
        warm_up(session, cfg)
    return cfg, session


def in_process(session, cfg, seconds, progress):
    """The answering path at 1 kHz with the FE loaded; returns (report dict, stream arrays)."""
    from corneal_cut_sim.haptic import placement
    from corneal_cut_sim.haptic.teleop import make_teleop
    from corneal_cut_sim.node_checks import PoseGate, PoseSample
    d = node_defaults()
    gate = PoseGate(max_speed_m_s=d["max_blade_speed_mm_s"] * 1e-3,
                    max_time_gap_s=d["max_time_gap_s"])
    core = make_teleop(session, threading.Lock(), gate, d, keep_history=True)
    worker = core.worker
    session.reset()
    realtime = placement.realtime_priority(d["executor_priority"])  # as the node's executor
    tips, rot, quat = insertion_poses(cfg, seconds)
    n = len(tips)
    lat, out, version = np.zeros(n), np.zeros((n, 6)), np.full(n, -1)
    stamp0 = 1_000_000_000_000
    dt_ns = int(round(1e9 / RATE_HZ))
    bar = progress.bar(n, "bench --haptic: 1 kHz in process", unit="pose")
    cpu = CpuMeter().start()
    t0 = time.perf_counter()
    for k in range(n):
        pace(t0 + k / RATE_HZ)
        t_in = time.perf_counter_ns()
        _, w, m = core.answer(PoseSample(stamp0 + k * dt_ns, "eye", tips[k], quat, t_in))
        lat[k] = (time.perf_counter_ns() - t_in) * 1e-9
        out[k] = w
        version[k] = -1 if m is None else m.version
        if k % 100 == 0:
            bar.update(100 if k else 1)
    wall = time.perf_counter() - t0
    cpu_pct = cpu.stop()
    bar.close()
    t_end = time.monotonic() + 600.0   # let the FE reach the last pose (its figures complete)
    while (worker.model is None or worker.model.stamp_ns != stamp0 + (n - 1) * dt_ns) \
            and not worker.faulted and time.monotonic() < t_end:
        time.sleep(0.01)
    worker.stop()
    if realtime:
        placement.normal_priority()  # the replay that follows runs on this thread
    (_, _, _), (n_upd, model_s, wall_s) = worker.take_window()
    p50, p99, pmax = percentiles_ms(lat)
    rep = {"poses": n, "answered": core.answered, "seconds": wall,
           "latency_p50_ms": p50, "latency_p99_ms": p99, "latency_max_ms": pmax,
           "fe_updates": n_upd, "fe_update_rate_hz": n_upd / wall if wall > 0 else math.nan,
           "fe_real_time_factor": model_s / wall_s if wall_s > 0 else math.nan,
           "poses_superseded": worker.superseded, "cpu_percent_per_core": cpu_pct,
           "fe_solver_threads": worker.solver_threads, "answer_realtime": realtime}
    return rep, {"latency_s": lat, "out": out, "version": version, "tips": tips, "rot": rot}


def exact_replay(session, stream, progress):
    """The exact replay of the stream's poses (each stepped, 1 kHz): wrenches (n, 6) and the
    real-time factor and CPU per core of the replay."""
    tips, rot = stream["tips"], stream["rot"]
    session.reset()
    n = len(tips)
    exact = np.zeros((n, 6))
    bar = progress.bar(n, "bench --haptic: exact replay of the same poses", unit="pose")
    from corneal_cut_sim.fe.kernels import CK_STEPS
    cpu = CpuMeter().start()
    t0 = time.perf_counter()
    session.place_blade(tips[0], rot)
    exact[0] = session.wrench()
    steps0 = session.solver.clock[CK_STEPS]
    for k in range(1, n):
        exact[k] = session.advance_to_pose(k / RATE_HZ, tips[k], rot)
        bar.update(1)
    wall = time.perf_counter() - t0
    steps = int(session.solver.clock[CK_STEPS] - steps0)
    cpu_pct = cpu.stop()
    bar.close()
    return exact, {"exact_real_time_factor": (n - 1) / RATE_HZ / wall,
                   "exact_steps": steps, "exact_step_s": wall / max(steps, 1),
                   "cpu_percent_per_core": cpu_pct}


#: virtual clock: an update's cost besides its steps (s): the worker, the estimator and the
#: placement, measured live at 1 kHz on the whole eye (median 81-84 us, p90 104-166 us)
VIRTUAL_OVERHEAD_S = 1e-4
#: virtual clock: the FE's speeds, as factors of the exact replay's speed per step
VIRTUAL_SPEEDS = (1.2, 1.0, 0.8, 0.6)


def virtual_stream(session, tips, rot, worker, update_cost_s, rate_hz=RATE_HZ, guard=None):
    """The teleop stream of poses tips (n, 3) m (rotation rot (3, 3)) at rate_hz on a virtual
    clock, deterministic: the FE worker's updates (``worker._update``: the real session,
    estimator and local model) run in this thread; an update lasts update_cost_s() s of
    virtual time (called after it); the worker takes the newest pose that has arrived when
    it is free (latest pose wins); each pose is answered on arrival from the newest local model
    published by then, through an OutputGuard of the node's defaults (or guard). Returns the
    stream dict of :func:`in_process` (out, version, tips, rot) and the number of updates."""
    from scipy.spatial.transform import Rotation
    from corneal_cut_sim.haptic.teleop import make_guard
    from corneal_cut_sim.node_checks import AcceptedPose, PoseSample
    if guard is None:
        guard = make_guard(node_defaults())
    n, period = len(tips), 1.0 / rate_hz
    quat = Rotation.from_matrix(rot).as_quat()
    stamp0, dt_ns = 1_000_000_000_000, int(round(1e9 / rate_hz))
    poses = [AcceptedPose(PoseSample(stamp0 + k * dt_ns, "eye", tips[k], quat), k * period,
                          tips[k], rot, k == 0) for k in range(n)]
    session.reset()
    published = []                   # (virtual time s, LocalModel)
    t, last, arrived = 0.0, -1, -1
    while last < n - 1:
        newest = min(n - 1, int(math.floor(t / period + 1e-9)))
        for k in range(arrived + 1, newest + 1):
            worker._note_gap(poses[k])   # as FEWorker.submit does on each arrival
        arrived = max(arrived, newest)
        if newest <= last:           # idle until the next pose arrives
            t = (last + 1) * period
            continue
        k = 0 if last < 0 else newest
        worker._update(poses[k])
        t += update_cost_s()
        last = k
        published.append((t, worker.model))
    out, version = np.zeros((n, 6)), np.full(n, -1)
    j, model = 0, None
    for k in range(n):
        while j < len(published) and published[j][0] <= k * period:
            model = published[j][1]
            j += 1
        out[k] = guard.output(model.evaluate(tips[k]) if model is not None else None,
                              k * period)
        version[k] = -1 if model is None else model.version
    return {"out": out, "version": version, "tips": tips, "rot": rot}, len(published)


def virtual_fidelity(session, stream, exact, step_s, speeds=VIRTUAL_SPEEDS,
                     overhead_s=VIRTUAL_OVERHEAD_S, progress=None):
    """Fidelity (:func:`fidelity`) of the teleop stream of the stream's poses on a virtual clock
    (:func:`virtual_stream`), for an FE whose steps take step_s / speed s each (step_s the
    exact replay's measured wall time per step) and overhead_s per update besides, against
    the exact replay; one dict per speed (speed, updates, rms_n, ...)."""
    from corneal_cut_sim.fe.kernels import CK_STEPS
    from corneal_cut_sim.haptic.teleop import make_worker
    d = node_defaults()
    clock = session.solver.clock
    rows = []
    for speed in speeds:
        worker = make_worker(session, threading.Lock(), d)   # not started: driven here
        steps = [clock[CK_STEPS]]

        def cost():
            s0, steps[0] = steps[0], clock[CK_STEPS]
            return (steps[0] - s0) * step_s / speed + overhead_s
        what = f"bench --haptic: virtual clock, FE at {speed:g}x"
        with progress.stage(what) if progress is not None else contextlib.nullcontext():
            v_stream, updates = virtual_stream(session, stream["tips"], stream["rot"], worker,
                                               cost)
        rows.append(dict(fidelity(v_stream, exact), speed=speed, fe_updates=updates,
                         step_us=1e6 * step_s / speed))
    return rows


def fidelity(stream, exact):
    """The teleop stream's force against the exact replay's: RMS, max, and the largest change
    of the stream at the poses where a new local model arrived (N)."""
    out, version = stream["out"], stream["version"]
    df = np.linalg.norm(out[:, :3] - exact[:, :3], axis=1)
    new_model = np.flatnonzero(np.diff(version) != 0) + 1
    jumps = np.linalg.norm(out[new_model, :3] - out[new_model - 1, :3], axis=1)
    return {"rms_n": float(np.sqrt(np.mean(df ** 2))), "max_n": float(df.max()),
            "exact_peak_n": float(np.linalg.norm(exact[:, :3], axis=1).max()),
            "teleop_peak_n": float(np.linalg.norm(out[:, :3], axis=1).max()),
            "update_jump_max_n": float(jumps.max()) if jumps.size else 0.0,
            "model_updates_in_stream": int(new_model.size)}


def histogram_png(path, inproc_s, dds_s):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    lo = max(1e-3, min([np.min(a) * 1e3 for a in (inproc_s, dds_s) if len(a)] or [1e-3]))
    hi = max([np.max(a) * 1e3 for a in (inproc_s, dds_s) if len(a)] or [10.0])
    bins = np.logspace(math.log10(lo), math.log10(hi * 1.01), 60)
    for a, label in ((inproc_s, "in process (answer)"), (dds_s, "over DDS (publish -> receipt)")):
        if len(a):
            p50, p99, _ = percentiles_ms(a)
            ax.hist(np.asarray(a) * 1e3, bins=bins, alpha=0.6,
                    label=f"{label}: p50 {p50:.3f} ms, p99 {p99:.3f} ms")
    ax.set_xscale("log")
    ax.set_xlabel("latency pose -> wrench (ms)")
    ax.set_ylabel("poses")
    ax.set_title("teleop at 1 kHz, 2 mm/s insertion, FE loaded")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(seconds=1.0, dds_seconds=2.0, png="bench_haptic.png", progress=None, virtual=True):
    """All phases; returns the report dict (latency arrays left out). virtual: also the
    fidelity on a virtual clock at the FE speeds VIRTUAL_SPEEDS (:func:`virtual_fidelity`)."""
    if progress is None:
        from corneal_cut_sim import progress
    cfg, session = _session(progress)
    inproc, stream = in_process(session, cfg, seconds, progress)
    exact, replay = exact_replay(session, stream, progress)
    fid = dict(fidelity(stream, exact), **replay)
    # the design's fidelity as a function of the FE's speed, free of the host's minute-to-
    # minute speed: the same poses on a virtual clock
    virtual_rows = virtual_fidelity(session, stream, exact, replay["exact_step_s"],
                                    progress=progress) if virtual else []
    from corneal_cut_sim.bags.haptic_client import over_dds
    dds = over_dds(cfg, dds_seconds, progress) if dds_seconds > 0 else {}
    dds_lat = dds.pop("latency_s", [])
    if png:
        histogram_png(png, stream["latency_s"], dds_lat)
    return {"in_process": inproc, "fidelity": fid, "fidelity_virtual_clock": virtual_rows,
            "dds": dds, "png": str(png) if png else None,
            "load_average": os.getloadavg(), "goals": GOALS}


def format_report(r):
    i, f, d = r["in_process"], r["fidelity"], r["dds"]
    g = r["goals"]
    cpu = lambda c: ", ".join(f"{v:.0f}%" for v in c)  # noqa: E731
    lines = [
        f"teleop, 2 mm/s insertion at 1 kHz ({i['poses']} poses), whole-eye model; load "
        f"average {', '.join(f'{v:.2f}' for v in r['load_average'])}",
        f"  placement: FE worker on {i['fe_solver_threads']} numba thread(s), unpinned; "
        f"answering path at {'SCHED_FIFO' if i['answer_realtime'] else 'normal priority'}",
        f"  in process   answered {i['answered']} of {i['poses']}; latency p50 "
        f"{i['latency_p50_ms']:.3f} ms, p99 {i['latency_p99_ms']:.3f} ms, max "
        f"{i['latency_max_ms']:.3f} ms (goal p99 <= {g['inprocess_p99_ms']:g} ms)",
        f"  FE           {i['fe_updates']} updates, {i['fe_update_rate_hz']:.1f} Hz, real-time "
        f"factor {i['fe_real_time_factor']:.3g}; {i['poses_superseded']} poses superseded; "
        f"CPU per core {cpu(i['cpu_percent_per_core'])}",
        f"  fidelity     RMS {f['rms_n']:.4f} N, max {f['max_n']:.4f} N (goal RMS <= "
        f"{g['fidelity_rms_n']:g} N); largest change at an FE update {f['update_jump_max_n']:.4f}"
        f" N (goal <= {g['update_jump_n']:g} N); peak exact {f['exact_peak_n']:.4f} N, teleop "
        f"{f['teleop_peak_n']:.4f} N; exact replay RTF {f['exact_real_time_factor']:.3g}",
    ]
    for v in r.get("fidelity_virtual_clock") or []:
        lines.append(
            f"  virtual clock FE at {v['speed']:g}x the replay's speed ({v['step_us']:.0f} us a "
            f"step, {VIRTUAL_OVERHEAD_S * 1e6:.0f} us an update besides): {v['fe_updates']} "
            f"updates, RMS {v['rms_n']:.4f} N, largest change at an update "
            f"{v['update_jump_max_n']:.4f} N")
    if d.get("error"):
        lines.append(f"  over DDS     {d['error']}")
    elif d:
        lines.append(
            f"  over DDS     answered {d['answered']} of {d['poses']} ({d['unanswered']} "
            f"unanswered); latency p50 {d['latency_p50_ms']:.3f} ms, p99 "
            f"{d['latency_p99_ms']:.3f} ms, max {d['latency_max_ms']:.3f} ms (goal p50 <= "
            f"{g['dds_p50_ms']:g}, p99 <= {g['dds_p99_ms']:g} ms); CPU per core "
            f"{cpu(d['cpu_percent_per_core'])}")
    if r["png"]:
        lines.append(f"  histogram    {r['png']}")
    return "\n".join(lines)
