"""Synthetic PQRST force curves shaped like the paper's (for figure tests; not simulation)."""
import numpy as np

from corneal_cut_sim.scenario.trace import Trace

PA_PER_MMHG = 133.322387415


def synthetic_trace(velocity_m_s, iop_pa, noise_n=0.0, seed=0, approach_m=0.2e-3, travel_m=3.5e-3,
                   hold_s=0.2):
    """A Trace with time, insertion and axial force (the blade axis +x): onset at 0, P at 0.5 mm,
    drop to Q, plateau to R at 1.6 mm, fall to ~0 by 3.4 mm; the plateau grows with IOP and
    speed like the paper's values."""
    mmhg = iop_pa / PA_PER_MMHG
    fc = (0.183 + (mmhg - 15) / 3 * (0.287 - 0.183)) * (1.0 + 0.077 * (velocity_m_s / 1e-3 - 1))
    drop = 0.191 if velocity_m_s < 1.5e-3 else 0.123
    fp = fc / (1 - drop)
    t_move = (approach_m + travel_m) / velocity_m_s
    t = np.arange(int(round((t_move + hold_s) * 200)) + 1) / 200.0
    x = np.minimum(velocity_m_s * t, approach_m + travel_m) - approach_m
    xm = x * 1e3
    f = np.select([xm < 0, xm < 0.5, xm < 0.55, xm < 1.6, xm < 3.4],
                  [0.0, fp * np.clip(xm / 0.5, 0, 1) ** 1.5, fp - (fp - fc) * (xm - 0.5) / 0.05,
                   fc * (1 + 0.02 * (xm - 0.55)), fc * 1.021 * (3.4 - xm) / 1.8], 0.0)
    f = f + noise_n * np.random.default_rng(seed).standard_normal(len(f)) * (f > 0)
    return curve_trace(t, x, f)


def curve_trace(time_s, insertion_m, axial_force_n):
    """A Trace of an axial force curve, the blade axis +x (force along -x), the rest zero."""
    n = len(time_s)
    force = np.zeros((n, 3))
    force[:, 0] = -np.asarray(axial_force_n)
    return Trace(time_s, insertion_m, force, np.zeros((n, 3)), axial_force_n,
                 np.zeros(n, np.int64), np.zeros(n), np.zeros(n))
