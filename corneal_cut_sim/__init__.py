"""Real-time explicit FE simulation of keratome cutting of a pressurised ovine cornea."""

__version__ = "0.1.0"

import os as _os

# numba's OpenMP (libgomp) workers spin while idle by default, for 300,000 pauses; on a
# 2-core machine shared with the ROS executor (or any other process) that made parallel kernels
# hundreds of times slower. Waiting passively instead puts a worker to sleep at once, and waking
# it costs each parallel region about 22 us on this 2-core VM, two regions a step. So a worker
# spins for 3,000 pauses first (about 50-90 us here), which spans the gaps inside a step (its
# region overhead 5 us across a 30 us gap), then sleeps: a process that waits between steps
# leaves the cores to others. Whole-eye insertion on 2 threads, interleaved: 182-218 us a
# step against 205-253 us passive. Set before the first parallel kernel runs; a user's own
# OMP_WAIT_POLICY or GOMP_SPINCOUNT wins.
if "OMP_WAIT_POLICY" not in _os.environ and "GOMP_SPINCOUNT" not in _os.environ:
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    _os.environ["GOMP_SPINCOUNT"] = "3000"
