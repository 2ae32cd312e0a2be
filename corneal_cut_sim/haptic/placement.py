"""Where the teleoperation threads run on the CPU cores (best effort, Linux).

The FE worker gets the last core the process may use, the ROS executor and the answering path
the others: the FE step saturates its core, and a 1 ms answer must never wait behind it for a
time slice. Numba runs the FE on one thread in teleop mode (a second thread would take the
answering path's core). Where os.sched_setaffinity is missing or refused, nothing is pinned.
"""
import os


def cores():
    """The cores this process may use, sorted (None where the OS does not tell)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def split():
    """(fe core set, other cores set) on a machine with >= 2 usable cores, else None."""
    c = cores()
    if not c or len(c) < 2:
        return None
    return {c[-1]}, set(c[:-1])


def pin_this_thread(cpus):
    """Pin the calling thread (Linux: pid 0 is the thread) to cpus; True if it took."""
    try:
        os.sched_setaffinity(0, cpus)
        return True
    except (AttributeError, OSError, ValueError):
        return False
