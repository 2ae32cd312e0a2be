"""The sweep executor: serial, local processes and a real dask.distributed LocalCluster on
loopback (2 workers). A validate sub-grid gives the same bits everywhere; a worker that dies
under a task is replaced and the sweep completes with every run; an interrupted sweep keeps
what finished; a scheduler that is not there is a clear error within its timeout."""
import os
import signal
import sys
import time

import numpy as np
import pytest

from corneal_cut_sim.config import build_config
from corneal_cut_sim.sweep import executor as X
from corneal_cut_sim.units import mmhg_to_pa
from deps import require

#: a sub-grid of validate, its runs short (the approach and 0.3 mm of cut)
SHORT = {"travel_m": 0.3e-3, "hold_s": 0.02, "half": True}
SUB_GRID = [(2e-3, mmhg_to_pa(15.0)), (2e-3, mmhg_to_pa(18.0)), (1e-3, mmhg_to_pa(15.0))]


def _die_once(task):
    """Square of n; the first attempt of the task (marker file missing) kills its process."""
    marker, n = task
    if not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return n * n


def _tasks(folder, prefix):
    """Four _die_once tasks: the first attempts of the 2nd and 4th kill their worker."""
    tasks = [(str(folder / f"{prefix}{i}"), i) for i in range(4)]
    for marker, i in tasks[::2]:
        open(marker, "w").close()
    return tasks


def _stop_at_3(n):
    if n == 3:
        raise KeyboardInterrupt
    return n


@pytest.fixture(scope="module")
def cluster():
    """A dask.distributed LocalCluster on loopback: 2 worker processes, 1 task slot each."""
    require("distributed")
    import cloudpickle
    from distributed import LocalCluster
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import it
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, worker_dashboard_address=None) as c:
        yield c


@pytest.fixture(scope="module")
def serial_grid():
    from corneal_cut_sim import validation
    cfg = build_config(overrides=SHORT)
    breach = {}
    return validation.run_grid(cfg, SUB_GRID, breach_times=breach), breach


def _same_traces(a, b):
    assert list(a) == list(b)
    for key in a:
        ca, cb = a[key].to_columns(), b[key].to_columns()
        assert ca.shape == cb.shape and np.array_equal(ca, cb, equal_nan=True), key


def test_threads_per_worker_share_the_cores():
    assert [X.threads_per_worker(2, w) for w in (1, 2, 3)] == [2, 1, 1]
    assert X.threads_per_worker(16, 4) == 4 and X.threads_per_worker(None, 1) == 1
    with pytest.raises(ValueError, match="--workers must be a whole number"):
        X.make_executor(0)
    assert isinstance(X.make_executor(1), X.SerialExecutor)


def test_local_processes_keep_order_and_split_the_cores():
    with X.ProcessExecutor(2) as ex:
        done = []
        assert ex.map(abs, [-3, 1, -2, 5], on_result=lambda i, r: done.append((i, r))) \
            == [3, 1, 2, 5]
        assert sorted(done) == [(0, 3), (1, 1), (2, 2), (3, 5)]
        probes = ex.map(X.probe, range(8))
    assert {t for _pid, t in probes} == {X.threads_per_worker(os.cpu_count(), 2)}
    assert os.getpid() not in {pid for pid, _t in probes}


def test_validate_sub_grid_is_the_same_in_processes_and_on_the_cluster(serial_grid, cluster):
    """The same runs, bit for bit: serially, in 2 local processes and on the dask cluster
    (each run's trace and puncture time; every run is handed back in order)."""
    from corneal_cut_sim import validation
    traces, breach = serial_grid
    cfg = build_config(overrides=SHORT)
    for ex in (X.ProcessExecutor(2), X.DaskExecutor(cluster.scheduler_address)):
        with ex:
            got_breach, seen = {}, []
            got = validation.run_grid(cfg, SUB_GRID, breach_times=got_breach, executor=ex,
                                      on_run=lambda c, tr: seen.append(c))
        _same_traces(traces, got)
        assert sorted(seen) == sorted(SUB_GRID)
        assert np.array_equal([breach[c] for c in SUB_GRID], [got_breach[c] for c in SUB_GRID],
                              equal_nan=True)


def test_a_dead_local_worker_is_replaced(tmp_path):
    """The first attempts of two tasks kill their worker processes: the pool is remade, the
    unfinished tasks run again, and every result comes back in order."""
    tasks = _tasks(tmp_path, "m")
    with X.ProcessExecutor(2) as ex:
        assert ex.map(_die_once, tasks) == [0, 1, 4, 9]


def test_dask_workers_split_their_host_s_cores(cluster):
    """Two task slots on this host: each dask worker runs cores // 2 numba threads, and the
    tasks run in the workers' processes, not here."""
    with X.DaskExecutor(cluster.scheduler_address) as ex:
        assert ex.workers == 2
        probes = ex.map(X.probe, range(8))
    assert {t for _pid, t in probes} == {X.threads_per_worker(os.cpu_count(), 2)}
    assert os.getpid() not in {pid for pid, _t in probes}


def test_a_dead_dask_worker_is_replaced(tmp_path, cluster):
    """On the cluster: the nanny restarts the killed worker, the scheduler runs its task again
    elsewhere, and the sweep completes with every run."""
    tasks = _tasks(tmp_path, "d")
    with X.DaskExecutor(cluster.scheduler_address) as ex:
        assert ex.map(_die_once, tasks) == [0, 1, 4, 9]


def test_an_interrupted_sweep_keeps_what_finished():
    kept = []
    with pytest.raises(KeyboardInterrupt):
        X.SerialExecutor().map(_stop_at_3, range(6), on_result=lambda i, r: kept.append(r))
    assert kept == [0, 1, 2]


def test_a_scheduler_that_is_not_there_is_a_clear_error(tmp_path, capsys):
    """--scheduler at a port nobody listens on: one error line within the timeout, and the run
    never starts."""
    require("distributed")
    import socket
    from corneal_cut_sim.cli import main
    with socket.socket() as s:  # a free port, closed again
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(X.SweepError, match="no dask scheduler answered at tcp://127.0.0.1"):
        X.DaskExecutor(f"tcp://127.0.0.1:{port}", timeout_s=2.0)
    assert time.monotonic() - t0 < 2.0 + 8.0
    out = tmp_path / "v"
    assert main(["validate", "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--velocities-mm-s", "2", "--iops-mmhg", "15"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no dask scheduler answered") and err.count("\n") == 1
    assert not list(out.glob("*.csv")) and not (out / "validation.md").exists()


def test_discrepancy_simulator_prefetches_on_the_executor(serial_grid):
    """Simulator.prefetch makes the uncached runs together on the executor; run() then finds
    them (no run made twice) and they are the serial runs, bit for bit."""
    from corneal_cut_sim.discrepancy.residuals import Simulator
    traces, _breach = serial_grid
    cfg = build_config(overrides=SHORT)
    with X.ProcessExecutor(2) as ex:
        sim = Simulator(cfg, executor=ex)
        (v0, p0), (v1, p1) = SUB_GRID[:2]
        sim.prefetch([(v0, p0, None), (v1, p1, None), (v0, p0, {})])  # the first twice
        assert sim.runs == 2
        got = {(v, p): sim.trace(v, p) for v, p in SUB_GRID[:2]}
        assert sim.runs == 2
    _same_traces({c: traces[c] for c in SUB_GRID[:2]}, got)
