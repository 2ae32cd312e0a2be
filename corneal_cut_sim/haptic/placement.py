"""Where the teleoperation threads run (best effort, Linux).

The FE worker runs on all of numba's threads (the node's ``solver_threads``, 0: numba's
default, one per core), unpinned; the answering path (the node's executor thread, or the
answering loop of ``bench --haptic``) runs at SCHED_FIFO (parameter ``executor_priority``), so
a pose that arrives preempts whatever FE thread holds a core and is answered at once, and
the FE takes every cycle the answers leave. ``bench --haptic`` on the idle 2-core machine
(AMD EPYC), interleaved: the FE at 0.85-0.90x real time this way, 0.69-0.76x with the FE
worker pinned to its own core on one numba thread (the answering path pinned to the other),
in-process p99 0.17-0.37 ms against 0.19-0.22 ms, over DDS p50 0.67-0.68 ms and p99 2.2-3.7 ms
against p50 0.64-1.3 ms and p99 3.7-8.7 ms. With the host's neighbours busy the FE's two
threads compete with the DDS threads (normal priority): over DDS p50 1.27-7.3 ms against
0.75-3.1 ms, the FE 0.50-0.77x against 0.59-0.65x; ``solver_threads: 1`` suits such a host.
The node's DDS threads (Fast DDS's receive, event and watchdog threads, ``dds.*``), which
hand each pose to the executor, run at the executor's SCHED_FIFO priority too
(:func:`realtime_dds_threads`): at normal priority they waited behind the FE's two threads.
Interleaved, three pairs, on the 2-core host with its neighbours busy: over DDS p50
0.71-1.35 ms and p99 2.3-5.1 ms this way against p50 2.1-5.1 ms and p99 12-19 ms with
only the executor at SCHED_FIFO. Where the OS refuses SCHED_FIFO (it needs
CAP_SYS_NICE or an rtprio limit) the thread runs at normal priority; measured earlier on the
2-core machine shared at load 3, without it the executor fell behind (p50 70-200 ms), with it
p50 4-8 ms and no backlog.
"""
import os


def fe_threads(requested):
    """numba threads (>= 1) for an FE thread that asks for requested (the node's
    ``solver_threads``; 0: numba's default, one per core), at most numba's."""
    import numba
    most = numba.config.NUMBA_NUM_THREADS
    return min(int(requested), most) if requested > 0 else most


def realtime_priority(priority):
    """Give the calling thread SCHED_FIFO at priority (1-99); True if the OS granted it (it
    needs CAP_SYS_NICE or an rtprio limit). Threads it starts later inherit it."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (AttributeError, OSError, ValueError):
        return False


def normal_priority():
    """Back to normal scheduling (SCHED_OTHER) for the calling thread; True if it took."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (AttributeError, OSError, ValueError):
        return False


def dds_threads():
    """Thread ids of this process's DDS threads that exist now (Fast DDS names them ``dds.*``:
    its receive, event and watchdog threads); [] where /proc is not there."""
    tids = []
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return tids
    for tid in tasks:
        try:
            with open(f"/proc/self/task/{tid}/comm") as fh:
                if fh.read().startswith("dds."):
                    tids.append(int(tid))
        except OSError:
            continue   # the thread ended meanwhile
    return tids


def realtime_dds_threads(priority):
    """SCHED_FIFO at priority for :func:`dds_threads`, so that a sample that arrives preempts
    the FE as the executor does. Returns how many took it (0 where refused)."""
    n = 0
    for tid in dds_threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            n += 1
        except (AttributeError, OSError, ValueError):
            continue
    return n
