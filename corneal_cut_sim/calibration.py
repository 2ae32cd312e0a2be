"""`calibrate`: fit the two strengths on the paper's 2 mm/s values.

The paper validated its FE at 2 mm/s. The model has two strengths: A (Eq. 4 on the posterior
layer's stress) decides when the cornea is punctured, and the cutting toughness G_c (work per
unit cut area) sets the cutting force. The paper states the cutting force and
the drop P->Q at 2 mm/s, not the peak itself; with Q at the plateau's level they imply the
peak P = F_cut / (1 - drop). Stage 1 finds the A whose mean peak residual at 15 and 18 mmHg is
zero (short runs through the puncture), stage 2 the G_c whose mean cutting-force residual
is zero (runs that stop 0.3 mm past full width); both by a secant on the log (scipy). The
result goes to config/calibration.yaml with its provenance; the scenario reads it back as one
layer of its config (:func:`corneal_cut_sim.config.calibrated_strengths`).
"""
import datetime
import math
import os
from dataclasses import replace

import numpy as np

from corneal_cut_sim.config import CALIBRATION_FILE, config_dir
from corneal_cut_sim.errors import CornealCutSimError
from corneal_cut_sim.paper import load_paper_targets
from corneal_cut_sim.units import condition_label, mm_s_to_m_s, pa_to_mmhg
from corneal_cut_sim.analysis.features import features_of
from corneal_cut_sim.validation import run_grid

FIT_VELOCITY_M_S = mm_s_to_m_s(2.0)
FIT_MARGIN_M = 0.3e-3  # travel past full width in the fit's runs
PEAK_TRAVEL_M = 1.2e-3  # travel of the puncture (stage 1) runs


class CalibrationError(CornealCutSimError, RuntimeError):
    """The fit cannot go on: a run of an evaluation lacks the feature it is fitted on."""


def fit_conditions(targets=None):
    """[(velocity m/s, iop Pa, paper plateau N)] the fit uses: every stated 2 mm/s force."""
    t = targets or load_paper_targets()
    return sorted((v, p, f) for (v, p), f in t["cutting_force_n"].items()
                  if math.isclose(v, FIT_VELOCITY_M_S))


def implied_peaks(targets=None):
    """[(velocity m/s, iop Pa, peak N)]: the peak the paper's 2 mm/s cutting force and drop
    imply, P = F_cut / (1 - drop)."""
    t = targets or load_paper_targets()
    drop = next(d for v, d in t["drop_fraction"].items() if math.isclose(v, FIT_VELOCITY_M_S))
    return [(v, p, f / (1.0 - drop)) for v, p, f in fit_conditions(t)]


def _residuals(base_cfg, material, travel_m, conditions, feature, progress=None,
               on_sample_factory=None):
    """Simulated minus paper `feature` (N) per condition, with this material, on runs that
    stop after travel_m (m). on_sample_factory(v, p): as in validation.run_grid."""
    cfg = replace(base_cfg, material=material, travel_m=min(base_cfg.travel_m, travel_m),
                  hold_s=0.0)
    runs = run_grid(cfg, [(v, p) for v, p, _ in conditions], progress=progress,
                    on_sample_factory=on_sample_factory)
    sim = [features_of(runs[(v, p)])[feature] for v, p, _ in conditions]
    return np.array(sim) - np.array([f for _, _, f in conditions])


def plateau_residuals(base_cfg, cutting_toughness_j_m2, conditions, progress=None,
                      on_sample_factory=None):
    """Simulated minus paper cutting force (N) per condition for one cutting toughness G_c
    (J/m^2)."""
    mat = replace(base_cfg.material, cutting_toughness_j_m2=float(cutting_toughness_j_m2))
    # the cutting force ends at full width: the run need not go further (it is causal)
    travel = load_paper_targets()["r_insertion_m"] + FIT_MARGIN_M
    return _residuals(base_cfg, mat, travel, conditions, "cutting_force_n", progress,
                      on_sample_factory)


def peak_residuals(base_cfg, failure_stress_pa, conditions, progress=None,
                   on_sample_factory=None):
    """Simulated minus implied peak P (N) per condition for one failure stress A (Pa)."""
    mat = replace(base_cfg.material, failure_stress_pa=float(failure_stress_pa))
    return _residuals(base_cfg, mat, PEAK_TRAVEL_M, conditions, "peak_force_n", progress,
                      on_sample_factory)


def _eval_recordings(recordings, k):
    """on_sample_factory naming each run's recording after evaluation k; None without recordings."""
    if recordings is None:
        return None

    def factory(v, p):
        name = f"eval{k}_{condition_label(v, p)}"
        return recordings.recorder(name, title=name, iop_pa=p).on_sample
    return factory


def _secant_fit(residuals, x_start, conditions, name, max_evaluations, xtol, log, history):
    """Root of the mean residual in log(strength) by scipy's secant; the second guess scales
    the strength by target / simulated. residuals(strength, k) -> (n,) N, k the evaluation's
    index; every evaluation is appended to history as (strength, residuals) and never repeated.
    Returns (best strength, its residuals, converged)."""
    from scipy.optimize import root_scalar
    cache = {}

    def mean_residual(log_a):
        if log_a in cache:  # each evaluation is two insertions: never repeat one
            return cache[log_a]
        a = math.exp(log_a)
        res = residuals(a, len(history))
        history.append((a, res.tolist()))
        if log:
            log(f"{name} = {a:.5g}: residuals {np.round(res, 4).tolist()} N")
        if not np.all(np.isfinite(res)):
            raise CalibrationError(f"feature not found at {name} = {a:.4g} Pa: cannot calibrate")
        cache[log_a] = float(np.mean(res))
        return cache[log_a]

    x0 = math.log(x_start)
    r0 = mean_residual(x0)
    target = float(np.mean([f for _, _, f in conditions]))
    x1 = x0 + math.log(target / max(target + r0, 1e-6))
    sol = root_scalar(mean_residual, x0=x0, x1=x1, method="secant", xtol=xtol,
                      maxiter=max(1, max_evaluations - 2))
    best_a, best_res = min(history, key=lambda h: float(np.sum(np.square(h[1]))))
    return best_a, best_res, bool(sol.converged)


def calibrate(base_cfg, max_evaluations=6, xtol=0.01, progress=None, log=None,
              recordings=None):
    """Fit A on the implied peaks (stage 1), then G_c on the cutting forces (stage 2),
    each by :func:`_secant_fit` from the config's values, at most max_evaluations each.
    Returns {'failure_stress_pa', 'cutting_toughness_j_m2', 'rms_error_n' (cutting force),
    'rms_peak_error_n', 'evaluations': [(G_c, residuals)], 'peak_evaluations': [(A,
    residuals)], 'conditions', 'peak_conditions', 'converged'}.
    recordings: a recording.RunRecordings that gets one recording per run, named by stage and
    evaluation."""
    conditions, peaks, peak_hist = fit_conditions(), implied_peaks(), []
    a_fit, res_a, ok_a = _secant_fit(
        lambda a, k: peak_residuals(base_cfg, a, peaks, progress,
                                    _eval_recordings(recordings, f"A{k}")),
        base_cfg.material.failure_stress_pa, peaks, "A", max_evaluations, xtol, log, peak_hist)
    cfg = replace(base_cfg, material=replace(base_cfg.material, failure_stress_pa=a_fit))
    history = []
    s_fit, res_s, ok_s = _secant_fit(
        lambda a, k: plateau_residuals(cfg, a, conditions, progress,
                                       _eval_recordings(recordings, k)),
        cfg.material.cutting_toughness_j_m2, conditions, "G_c", max_evaluations, xtol, log,
        history)
    return {"failure_stress_pa": float(a_fit), "cutting_toughness_j_m2": s_fit,
            "rms_error_n": float(np.sqrt(np.mean(np.square(res_s)))),
            "rms_peak_error_n": float(np.sqrt(np.mean(np.square(res_a)))),
            "evaluations": history,
            "peak_evaluations": peak_hist, "conditions": conditions,
            "peak_conditions": peaks, "converged": ok_a and ok_s}


def write_calibration(result, mesh, path=None):
    """config/calibration.yaml (or path): A and G_c with a provenance comment; atomic."""
    path = path or os.path.join(config_dir(), CALIBRATION_FILE)
    stamp = datetime.date.today().isoformat()
    conds = ", ".join(f"{pa_to_mmhg(p):g}" for _, p, _ in result["conditions"])
    text = (f"# Fitted by `corneal-cut-sim calibrate --mesh {mesh}` on {stamp} "
            f"(2 mm/s; {conds} mmHg).\n"
            f"failure_stress_pa: {float(result['failure_stress_pa'])!r}  # A: on the peaks the "
            f"paper's cutting force and drop imply, rms {result['rms_peak_error_n']:.4f} N\n"
            f"cutting_toughness_j_m2: {float(result['cutting_toughness_j_m2'])!r}  # G_c: on the "
            f"paper's Q-R cutting forces, rms {result['rms_error_n']:.4f} N\n")
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path
