"""Simulated predictions on the measured samples, the measurement noise and the phases.

:class:`Simulator` runs each condition through the model (one insertion per distinct
configuration, cached; the load cell's lag is left out of the FE run and applied by
:func:`predict`, so sensor parameters need no new run). A prediction is put on a run's
samples by time, shifted so that both cross insertion 0 (first contact) at the same moment.
"""
import dataclasses
import math

import numpy as np

from corneal_cut_sim.analysis.features import extract_pqrst
from corneal_cut_sim.scenario.sensor import first_order_lag
from corneal_cut_sim.sweep.executor import SerialExecutor
from corneal_cut_sim.sweep.insertion_runs import InsertionTask, run_insertion

PHASES = ("pre-cut", "puncture", "plateau", "exit", "relaxation")


class Simulator:
    """FE runs of a base InsertionConfig at each run's condition, cached by configuration.
    runs: the number of FE insertions made so far. executor: the sweep executor of
    :meth:`prefetch` (default: this process)."""

    def __init__(self, base_cfg, progress=None, executor=None):
        self.base = dataclasses.replace(base_cfg, load_cell_tau_s=0.0)
        self.cache = {}
        #: puncture time (s, NaN if none) of each cached run, by the cache's key
        self.breach = {}
        self.runs = 0
        self.progress = progress
        self.executor = executor or SerialExecutor()

    def config(self, velocity_m_s, iop_pa, overrides=None):
        """The InsertionConfig at this condition with `overrides` ({dotted field: SI})."""
        from corneal_cut_sim.config import _construct, _layer, _nested
        from corneal_cut_sim.scenario.insertion import InsertionConfig
        values = _layer(InsertionConfig, self.base, "base")
        values.update({"velocity_m_s": velocity_m_s, "iop_pa": iop_pa})
        if overrides:
            values.update(_layer(InsertionConfig, _nested(dict(overrides)), "overrides"))
        values["load_cell_tau_s"] = 0.0
        return _construct(InsertionConfig, values, {})

    def _keyed(self, velocity_m_s, iop_pa, overrides):
        """(InsertionConfig, cache key: the configuration the FE sees, after the IOP and speed
        laws)."""
        from corneal_cut_sim.scenario.iop_law import material_at_iop
        from corneal_cut_sim.scenario.rate_law import material_at_speed
        cfg = self.config(velocity_m_s, iop_pa, overrides)
        resolved = dataclasses.replace(cfg, material=material_at_speed(
            material_at_iop(cfg.material, cfg.iop_pa), cfg.velocity_m_s))
        return cfg, repr(resolved)

    def _store(self, key, result, what):
        self.cache[key], self.breach[key] = result.trace, result.breach_time_s
        self.runs += 1
        if self.progress:
            self.progress(f"FE run {self.runs}: {what}")

    def trace(self, velocity_m_s, iop_pa, overrides=None):
        """The ideal-sensor Trace of the insertion at this condition (cached: the key is the
        configuration the FE sees, after the IOP and speed laws)."""
        return self.run(velocity_m_s, iop_pa, overrides)[0]

    def run(self, velocity_m_s, iop_pa, overrides=None):
        """(ideal-sensor Trace, puncture time s or NaN) of the insertion at this condition,
        cached as :meth:`trace`."""
        cfg, key = self._keyed(velocity_m_s, iop_pa, overrides)
        if key not in self.cache:
            self._store(key, run_insertion(InsertionTask(cfg)),
                        f"{velocity_m_s * 1e3:g} mm/s, {dict(overrides or {})}")
        return self.cache[key], self.breach[key]

    def prefetch(self, requests):
        """Make the runs of requests [(velocity m/s, iop Pa, overrides)] that are not cached
        yet, as one sweep on the executor (they are independent); :meth:`run` then finds
        them."""
        todo = {}
        for v, p, over in requests:
            cfg, key = self._keyed(v, p, over)
            if key not in self.cache and key not in todo:
                todo[key] = (cfg, f"{v * 1e3:g} mm/s, {dict(over or {})}")
        if len(todo) < 2:  # nothing to run together
            return
        keys = list(todo)
        self.executor.map(run_insertion, [InsertionTask(todo[k][0]) for k in keys],
                          desc="FE runs",
                          on_result=lambda i, res: self._store(keys[i], res, todo[keys[i]][1]))


def contact_time(time_s, insertion_m):
    """Time (s) at which the insertion first reaches 0 (linear between samples)."""
    x = np.asarray(insertion_m, float)
    k = np.flatnonzero(x >= 0.0)
    if k.size == 0:
        return float("nan")
    k = int(k[0])
    if k == 0 or x[k] == x[k - 1]:
        return float(time_s[k])
    return float(time_s[k - 1] + (time_s[k] - time_s[k - 1]) * (0 - x[k - 1]) / (x[k] - x[k - 1]))


def on_run_samples(run, trace, columns, tau_s=0.0):
    """Simulated columns (m, k) on the sim trace's samples -> (n, k) on the run's samples:
    through the load cell lag tau_s (s), then shifted to the run's contact time."""
    cols = np.asarray(columns, float)
    if tau_s > 0:
        cols = first_order_lag(trace.time_s, cols, tau_s)
    shift = contact_time(trace.time_s, trace.insertion_m) - contact_time(run.time_s,
                                                                          run.insertion_m)
    t = run.time_s + shift
    return np.column_stack([np.interp(t, trace.time_s, c) for c in np.atleast_2d(cols.T)])


#: differences farther than this many robust deviations from their median are not noise
NOISE_CLIP = 5.0


def noise_sd(force_n):
    """Sensor noise (N, standard deviation) estimated from the data alone: the standard
    deviation of the first differences over sqrt(2), over the differences within
    :data:`NOISE_CLIP` robust deviations (1.4826 MAD) of their median, so that the cut's
    jumps of force are left out; the model plays no part. Efficient: for white noise its
    pooled chi^2 / N - 1 on N samples has a standard deviation of 1 / sqrt(N)
    (:func:`excess_sd`), where the MAD's own was 2.2 times that (6 % on two 671-sample runs,
    as large as the excess of a weak effect)."""
    d = np.diff(np.asarray(force_n, float))
    med = np.median(d)
    robust = 1.4826 * np.median(np.abs(d - med))
    kept = d[np.abs(d - med) <= NOISE_CLIP * robust] if robust > 0 else d
    return float(np.sqrt(np.mean((kept - np.mean(kept)) ** 2)) / math.sqrt(2.0))


def excess_sd(n):
    """Standard deviation (-) of chi^2 / n - 1 of n samples of white noise weighed by the
    noise :func:`noise_sd` estimates from the same samples: 1 / sqrt(n) (the chi^2's own
    2 / n, the estimate's 3 / n, their covariance 2 / n: 2 + 3 - 4 = 1)."""
    return 1.0 / math.sqrt(max(n, 1))


def phase_masks(run, trace, move_s):
    """{phase: (n,) bool} over the run's samples, from the PQRST points of the simulated
    trace (shifted to the run): pre-cut to P, puncture P-Q, plateau Q-R, exit R to the end
    of the blade's motion (move_s, s), relaxation the hold after it."""
    f = extract_pqrst(trace.time_s, trace.insertion_m, trace.axial_force_n)
    shift = contact_time(trace.time_s, trace.insertion_m) - contact_time(run.time_s,
                                                                          run.insertion_m)
    t = run.time_s + shift
    cuts = [f.peak_time_s, f.q_time_s, f.r_time_s, move_s]
    cuts = [c if math.isfinite(c) else -math.inf for c in cuts]
    edges = [-math.inf] + cuts + [math.inf]
    return {name: (t >= lo) & (t < hi) for name, lo, hi in zip(PHASES, edges[:-1], edges[1:])}
