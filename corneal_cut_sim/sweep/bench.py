"""``bench --sweep``: what the sweep executor buys on this machine.

The same short insertions (a validate sub-grid: 1 and 2 mm/s x 15 and 18 mmHg, half model,
the approach and `travel_m` of cut) run in this process, then in 1 and in 2 local worker
processes, each pool started and warmed (numba loaded from its cache) before the clock
starts; the speed-up is the 1-worker time over the 2-worker time. The overhead per task is
the wall time of many empty tasks (:func:`executor.probe`) over their count, on the warm
pool and, where dask.distributed is installed, on a 2-worker LocalCluster on loopback."""
import os
import time
from dataclasses import replace

import numpy as np

from corneal_cut_sim.sweep import executor as X
from corneal_cut_sim.sweep.insertion_runs import InsertionTask, run_insertion
from corneal_cut_sim.units import mm_s_to_m_s, mmhg_to_pa

#: the sub-grid: (mm/s, mmHg)
CONDITIONS = ((1.0, 15.0), (1.0, 18.0), (2.0, 15.0), (2.0, 18.0))
#: empty tasks per overhead measurement
PROBES = 200


def tasks_of(cfg, conditions=CONDITIONS):
    """[InsertionTask] of the sub-grid from cfg (InsertionConfig)."""
    return [InsertionTask(replace(cfg, velocity_m_s=mm_s_to_m_s(v), iop_pa=mmhg_to_pa(p)))
            for v, p in conditions]


def _timed_map(ex, fn, tasks):
    t0 = time.perf_counter()
    out = ex.map(fn, tasks, desc="bench sweep")
    return time.perf_counter() - t0, out


def _overhead(ex, probes):
    """Seconds per empty task on the started, warm executor."""
    ex.map(X.probe, range(ex.workers))
    return _timed_map(ex, X.probe, range(probes))[0] / probes


def run(cfg, conditions=CONDITIONS, probes=PROBES, dask=True):
    """{'runs': int, 'cores': int, 'serial_s', 'workers': {n: {'wall_s', 'threads'}},
    'speedup_1_to_2', 'overhead_s': {'local processes': s per task, 'dask': s or None},
    'same_results': bool (every executor gave the serial traces bit for bit)}."""
    tasks = tasks_of(cfg, conditions)
    serial_s, ref = _timed_map(X.SerialExecutor(), run_insertion, tasks)
    out = {"runs": len(tasks), "cores": os.cpu_count(), "serial_s": serial_s, "workers": {},
           "overhead_s": {}, "same_results": True}

    def same(results):
        return all(np.array_equal(a.trace.to_columns(), b.trace.to_columns(), equal_nan=True)
                   for a, b in zip(ref, results))
    for n in (1, 2):
        with X.ProcessExecutor(n) as ex:
            ex.map(X.probe, range(n))  # started, numba loaded in each worker
            wall, res = _timed_map(ex, run_insertion, tasks)
            out["workers"][n] = {"wall_s": wall, "threads": ex.threads}
            out["same_results"] &= same(res)
            if n == 2:
                out["overhead_s"]["local processes"] = _overhead(ex, probes)
    out["speedup_1_to_2"] = out["workers"][1]["wall_s"] / out["workers"][2]["wall_s"]
    out["overhead_s"]["dask"] = _dask_overhead(probes) if dask else None
    return out


def _dask_overhead(probes):
    try:
        from distributed import LocalCluster
    except ImportError:
        return None
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, worker_dashboard_address=None) as cluster, \
            X.DaskExecutor(cluster.scheduler_address) as ex:
        return _overhead(ex, probes)


def format_report(r):
    """The report as text."""
    w1, w2 = r["workers"][1], r["workers"][2]
    dask = r["overhead_s"].get("dask")
    return "\n".join([
        f"sweep of {r['runs']} short insertions on {r['cores']} cores "
        f"(the same bits everywhere: {r['same_results']}):",
        f"  this process: {r['serial_s']:.1f} s",
        f"  1 worker process ({w1['threads']} numba threads): {w1['wall_s']:.1f} s",
        f"  2 worker processes ({w2['threads']} numba thread each): {w2['wall_s']:.1f} s",
        f"  speed-up from 1 to 2 workers: {r['speedup_1_to_2']:.2f}x",
        f"overhead per task: local processes {r['overhead_s']['local processes'] * 1e3:.2f} ms"
        + (f", dask LocalCluster {dask * 1e3:.2f} ms" if dask is not None else
           ", dask not installed")])
