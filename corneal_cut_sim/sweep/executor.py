"""One executor for every sweep: a list of independent tasks, each run by a plain function of
its task (a module-level function, picklable arguments, no shared state), results in task order.

Three places to run them, one interface (:meth:`Executor.map`):

* :class:`SerialExecutor`: in this process, one after the other (``--workers 1``);
* :class:`ProcessExecutor`: local spawned processes (``--workers N``);
* :class:`DaskExecutor`: an existing dask.distributed cluster (``--scheduler tcp://HOST:PORT``).

Each task's result reaches ``on_result(index, result)`` in the calling process as soon as it is
done, so the caller writes its outputs there (never the workers) and an interrupted sweep keeps
every finished run. A task whose worker dies is run again (locally in a new pool, at most
:data:`RETRIES` times in a row without progress; on dask by its scheduler); an exception raised
by a task itself stops the sweep and is raised here. numba's threads: each
worker runs ``cores // workers on its host`` of them (at least 1), so workers x threads <= cores.
The FE is deterministic, so a task gives the same bits wherever it runs.
"""
import collections
import os
import uuid

from corneal_cut_sim.errors import CornealCutSimError, InputError

#: local processes: new pools after worker deaths with no task finished in between (dask's
#: scheduler applies its own limit, ``distributed.scheduler.allowed-failures``)
RETRIES = 2
#: seconds to wait for a dask scheduler to answer and to have a worker
CONNECT_TIMEOUT_S = 10.0


class SweepError(CornealCutSimError, RuntimeError):
    """A sweep cannot run: no scheduler answers, a worker keeps dying under a task."""


def threads_per_worker(cores, workers):
    """numba threads for each of `workers` worker processes sharing `cores` cores (>= 1)."""
    return max(1, int(cores or 1) // max(1, int(workers)))


def set_numba_threads(n):
    """Use n numba threads in this thread (at most numba's pool size)."""
    import numba
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


class Executor:
    """Runs a sweep's tasks: :meth:`map`. Use as a context manager (or :meth:`close`)."""

    #: tasks that run at the same time
    workers = 1
    #: True when tasks run in this process (their own progress bars may be shown)
    in_process = False
    #: the kind, for messages: 'serial', 'local processes', 'dask'
    kind = ""

    def map(self, fn, tasks, desc="runs", on_result=None):
        """[fn(task) for task in tasks], in task order; on_result(i, result) is called here as
        each task is done (in completion order). A progress bar of tasks done, labelled desc."""
        raise NotImplementedError

    def close(self):
        """Release the workers (idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self):
        """A few words on where the tasks run."""
        return f"{self.kind}, {self.workers} at a time"


def _bar(n, desc):
    from corneal_cut_sim import progress
    return progress.bar(n, desc, unit="run")


class SerialExecutor(Executor):
    """Each task in this process, in order."""

    workers, in_process, kind = 1, True, "this process"

    def map(self, fn, tasks, desc="runs", on_result=None):
        tasks, out = list(tasks), []
        bar = _bar(len(tasks), desc)
        try:
            for i, task in enumerate(tasks):
                out.append(fn(task))
                if on_result is not None:
                    on_result(i, out[-1])
                bar.update()
        finally:
            bar.close()
        return out


def _process_start(threads):
    set_numba_threads(threads)


class ProcessExecutor(Executor):
    """Tasks in `workers` spawned local processes (a forked numba threading layer is not safe),
    each with `threads` numba threads (default: cores // workers). The pool lives until
    :meth:`close`, so a worker keeps what it cached between tasks of several maps."""

    kind = "local processes"

    def __init__(self, workers, threads=None):
        self.workers = int(workers)
        self.threads = int(threads) if threads else threads_per_worker(os.cpu_count(), workers)
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_process_start, initargs=(self.threads,))
        return self._pool

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _abandon(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def map(self, fn, tasks, desc="runs", on_result=None):
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool
        tasks = list(tasks)
        results, pending = [None] * len(tasks), dict(enumerate(tasks))
        deaths = 0  # pools broken in a row with no task finished in between
        bar = _bar(len(tasks), desc)
        try:
            while pending:
                pool = self._get_pool()
                futures = {pool.submit(fn, task): i for i, task in pending.items()}
                broken = False
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    results[i] = res
                    del pending[i]
                    deaths = 0
                    if on_result is not None:
                        on_result(i, res)
                    bar.update()
                if broken:  # a worker died: every unfinished task runs again in a new pool
                    self._abandon()
                    deaths += 1
                    if deaths > RETRIES:
                        raise SweepError(
                            f"{desc}: the worker processes died {deaths} times in a row with "
                            f"no task finished; giving up with {len(pending)} task(s) left "
                            f"(first: task {min(pending)})")
        except BaseException:
            self._abandon()  # an error or an interrupt: the finished runs are already out
            raise
        finally:
            bar.close()
        return results


def _dask_call(fn, task, threads):
    """A task on a dask worker, with this worker's numba threads."""
    from distributed import get_worker
    set_numba_threads(threads.get(get_worker().address, 1))
    return fn(task)


class DaskExecutor(Executor):
    """Tasks on an existing dask.distributed cluster at `address` (``tcp://HOST:PORT``). The
    workers must have this package installed. Raises SweepError if no scheduler answers, or it
    has no worker, within timeout_s."""

    kind = "dask"

    def __init__(self, address, timeout_s=CONNECT_TIMEOUT_S):
        try:
            from distributed import Client
        except ImportError:
            raise SweepError("--scheduler needs dask.distributed: pip install "
                             "'distributed>=2024.1' (the package's [cluster] extra)") from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"no dask scheduler answered at {address} within {timeout_s:g} s "
                             f"({type(exc).__name__}: {exc})") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            self.client.close()
            raise SweepError(f"the dask scheduler at {address} has no worker after "
                             f"{timeout_s:g} s ({type(exc).__name__})") from None
        self._plan_threads()

    def _plan_threads(self):
        """numba threads per worker: its host's cores over the task slots on that host."""
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        cores = self.client.run(os.cpu_count)
        slots = collections.Counter()
        for w in info.values():
            slots[w["host"]] += w["nthreads"]
        self.threads = {addr: threads_per_worker(cores.get(addr), slots[w["host"]])
                        for addr, w in info.items()}
        self.workers = sum(w["nthreads"] for w in info.values())

    def describe(self):
        return f"dask at {self.address}, {self.workers} task slots"

    def close(self):
        client, self.client = getattr(self, "client", None), None
        if client is not None:
            client.close()

    def map(self, fn, tasks, desc="runs", on_result=None):
        from distributed import as_completed
        self._plan_threads()  # workers may have joined or left since the last sweep
        tasks = list(tasks)
        tag = uuid.uuid4().hex[:8]
        futures = [self.client.submit(_dask_call, fn, task, self.threads, pure=False,
                                      key=f"{desc}-{tag}-{i}") for i, task in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        results = [None] * len(tasks)
        bar = _bar(len(tasks), desc)
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                i = index[fut.key]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - the task's own error, or a lost worker
                    if type(exc).__name__ == "KilledWorker":
                        raise SweepError(f"{desc}: task {i} killed its dask workers repeatedly "
                                         f"({exc})") from None
                    raise
                results[i] = res
                if on_result is not None:
                    on_result(i, res)
                bar.update()
        except BaseException:
            self.client.cancel(futures)
            raise
        finally:
            bar.close()
        return results


def make_executor(workers=1, scheduler=None):
    """The executor of ``--workers`` / ``--scheduler``: dask at `scheduler` if given, else
    `workers` local processes (1: this process). Raises InputError for a bad count."""
    if scheduler:
        return DaskExecutor(scheduler)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be a whole number >= 1, got {workers!r}")
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)


def probe(_task=None):
    """(process id, numba threads) of the worker that runs it: an empty task, for the
    per-task overhead (bench --sweep) and to see where tasks ran."""
    import numba
    return os.getpid(), numba.get_num_threads()
