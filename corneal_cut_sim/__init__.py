"""Real-time explicit FE simulation of keratome cutting of a pressurised ovine cornea."""

__version__ = "0.1.0"

import os as _os

# numba's OpenMP workers spin while idle by default; on a 2-core machine shared with the ROS
# executor (or any other process) that makes parallel kernels hundreds of times slower.
# Passive waiting costs nothing measurable in `corneal-cut-sim bench`. Set before the first
# parallel kernel runs; a user's own OMP_WAIT_POLICY wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
