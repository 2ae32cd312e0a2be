"""Real-time explicit FE simulation of keratome cutting of a pressurised ovine cornea."""

__version__ = "0.1.0"

import os as _os

# numba's OpenMP workers spin while idle by default; on a 2-core machine shared with the ROS
# executor (or any other process) that makes parallel kernels hundreds of times slower.
# Passive waiting costs each parallel region the wake of a worker, about 22 us on a 2-core VM,
# so the stepper opens one region per advance call (fe.team). A short OpenMP spin instead
# (GOMP_SPINCOUNT=3000) made the whole-eye step 10-15 % faster alone, but two such processes
# on the 2 cores (pytest -n 2, a sweep's workers) ran 3x slower. Set before the first parallel
# kernel runs; a user's own OMP_WAIT_POLICY wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
