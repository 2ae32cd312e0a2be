"""`calibrate`: fit G_c, A and the fitted IOP law on the paper's 2 mm/s values.

What the paper states at 2 mm/s: the cutting force (the Q-R plateau) at 15 and 18 mmHg, one
drop P->Q (12.3 %) and the peak ratio 18/15 (1.24); it gives no peak. The same drop at both
IOPs would make the peak ratio that of the cutting forces, 1.33, not the 1.24 it prints. So the
drop is read as the mean over the two IOPs, the one reading that meets every stated number:
P_18 = 1.24 P_15 and mean(1 - Q_i / P_i) = 0.123, that is P_15 = (Q_15 + Q_18 / 1.24) /
(2 (1 - 0.123)), with Q_i the model's own force minimum after its puncture
(:func:`peak_targets`). P, Q and the cutting force are read at the model's puncture
(:func:`puncture_features`), so that no later wiggle is fitted as a peak. Four numbers, four
parameters: G_c and A at P0 = 15 mmHg and the two exponents of the fitted IOP law
(P / P0)^k (:mod:`corneal_cut_sim.scenario.iop_law`).

Stage 1, G_c per IOP in closed form: the cutting force is G_c t dw/dx plus what elasticity
adds, e (t the corneal thickness, dw/dx the blade's width per unit advance). A run at G_c gives
e = F - G_c t dw/dx, and G_c = (F_paper - e) / (t dw/dx); the next run checks the relation.
Stage 2, A per IOP: from A x P_target / P, a secant on log A. Each later step of either stage
is the secant through its last two points, or the middle of the bracket where that falls
outside it; a strength is done when its force is within :data:`FORCE_TOL_N` of the target or
its root is bracketed within :data:`STRENGTH_TOL` (the peak scatters with A by several mN:
the puncture falls on the jagged force of the cut), and the evaluation of least residual is
kept. The exponents follow from the per-IOP values, k = ln(x_18 / x_15) / ln(18 / 15).
Every evaluation is one run per IOP, with the IOP law off and that IOP's strengths, stopping
0.3 mm past full width (the cutting force ends there); a run already made is never repeated.
The runs of one evaluation are independent: they go to the sweep executor together.
The result goes to config/calibration.yaml with its provenance; the scenario reads it back as
one layer of its config (:func:`corneal_cut_sim.config.calibrated_strengths`).
"""
import datetime
import math
import os
from dataclasses import replace

import numpy as np

from corneal_cut_sim.config import CALIBRATION_FILE, config_dir
from corneal_cut_sim.errors import CornealCutSimError
from corneal_cut_sim.paper import load_paper_targets
from corneal_cut_sim.scenario.iop_law import PHYSICAL_ONLY, material_at_iop
from corneal_cut_sim.units import condition_label, mm_s_to_m_s, mmhg_to_pa, pa_to_mmhg
from corneal_cut_sim.analysis.features import FULL_WIDTH_M, features_of, window_mean_force
from corneal_cut_sim.sweep.executor import SerialExecutor
from corneal_cut_sim.sweep.insertion_runs import InsertionTask, run_insertion

FIT_VELOCITY_M_S = mm_s_to_m_s(2.0)
FIT_MARGIN_M = 0.3e-3  # travel past full width in the fit's runs
DROP_WINDOW_M = 0.3e-3  # Q is the least force this far past P (as in features.extract_pqrst)
FORCE_TOL_N = 1e-3  # a fitted force within this of its target is met
STRENGTH_TOL = 0.01  # a root bracketed within 1 % of the strength is found
MAX_LOG_STEP = 0.5  # largest change of log A in one step
FIT_IOPS_MMHG = (15.0, 18.0)  # the paper's peak ratio is between these


class CalibrationError(CornealCutSimError, RuntimeError):
    """The fit cannot go on: a run of an evaluation lacks the feature it is fitted on, or the
    paper's targets are not those the fit is built on."""


def fit_conditions(targets=None):
    """[(velocity m/s, iop Pa, paper cutting force N)] the fit uses: the 2 mm/s forces the paper
    states, at 15 and 18 mmHg (CalibrationError otherwise)."""
    t = targets or load_paper_targets()
    conds = sorted((v, p, f) for (v, p), f in t["cutting_force_n"].items()
                   if math.isclose(v, FIT_VELOCITY_M_S))
    if not (len(conds) == 2 and all(math.isclose(p, mmhg_to_pa(m), rel_tol=1e-6)
                                    for (_, p, _), m in zip(conds, FIT_IOPS_MMHG))):
        raise CalibrationError(f"the fit needs the paper's 2 mm/s cutting forces at "
                               f"{FIT_IOPS_MMHG} mmHg, got {[pa_to_mmhg(p) for _, p, _ in conds]}")
    return conds


def peak_targets(q_forces_n, targets=None):
    """(2,) peaks P (N) at 15 and 18 mmHg that meet the paper's 2 mm/s drop as the mean over the
    two and its peak ratio 18/15, given the model's Q (N) there: P_15 = (Q_15 + Q_18 / r) /
    (2 (1 - drop)), P_18 = r P_15."""
    t = targets or load_paper_targets()
    drop = next(d for v, d in t["drop_fraction"].items() if math.isclose(v, FIT_VELOCITY_M_S))
    r = t["peak_ratio_18_over_15_at_2mm_s"]
    q15, q18 = q_forces_n
    p15 = (q15 + q18 / r) / (2.0 * (1.0 - drop))
    return np.array([p15, r * p15])


def cut_area_rate_m(cfg):
    """t dw/dx (m): new cut area per unit advance once the edges span the thickness; the
    cutting force is G_c times this plus what elasticity adds."""
    k = cfg.keratome
    return cfg.geometry.thickness_m * k.full_width_m / k.full_width_at_m


def puncture_features(trace, breach_time_s, full_width_at_m=FULL_WIDTH_M,
                      window_m=DROP_WINDOW_M):
    """The fit's features of one run, tied to its puncture so that no later wiggle of the force
    is taken for P: {'peak_force_n': the largest axial force up to the sample after the
    puncture (breach_time_s, s), 'q_force_n': the least force within window_m (m) of insertion
    after P, 'drop_fraction': 1 - Q / P, 'cutting_force_n': the mean force from Q to full
    width}; NaN each if the run was never punctured. trace: a scenario.trace.Trace."""
    t, x, f = trace.time_s, trace.insertion_m, trace.axial_force_n
    nan = float("nan")
    out = dict.fromkeys(("peak_force_n", "q_force_n", "drop_fraction", "cutting_force_n"), nan)
    if not math.isfinite(breach_time_s):
        return out
    upto = np.flatnonzero(t <= breach_time_s)
    i_p = int(np.argmax(f[:min(upto[-1] + 2, len(f))])) if upto.size else 0
    after = np.flatnonzero((x > x[i_p]) & (x <= x[i_p] + window_m))
    if not after.size:
        return out
    i_q = int(after[np.argmin(f[after])])
    out.update(peak_force_n=float(f[i_p]), q_force_n=float(f[i_q]),
               drop_fraction=float(1.0 - f[i_q] / f[i_p]),
               cutting_force_n=window_mean_force(x, f, x[i_q], full_width_at_m))
    return out


def fit_config(base_cfg, velocity_m_s, iop_pa, toughness_j_m2, strength_pa):
    """The InsertionConfig of one fit run: base_cfg at (velocity m/s, iop Pa) with G_c =
    toughness_j_m2 and A = strength_pa as given (the IOP law off), stopping FIT_MARGIN_M past
    full width."""
    mat = replace(base_cfg.material, cutting_toughness_j_m2=float(toughness_j_m2),
                  failure_stress_pa=float(strength_pa),
                  **{k.split(".", 1)[1]: v for k, v in PHYSICAL_ONLY.items()})
    width = load_paper_targets()["r_insertion_m"]
    return replace(base_cfg, velocity_m_s=velocity_m_s, iop_pa=iop_pa, material=mat,
                   travel_m=min(base_cfg.travel_m, width + FIT_MARGIN_M), hold_s=0.0)


def run_features(base_cfg, velocity_m_s, iop_pa, toughness_j_m2, strength_pa, record=None,
                 progress=False):
    """(features, sweep InsertionResult) of one fit run (:func:`fit_config`): the features are
    :func:`puncture_features` plus 'pqrst': features_of's dict (what validate reads). record:
    the run's recording.RunRecordings spec or None; progress: a per-sample bar."""
    width = load_paper_targets()["r_insertion_m"]
    res = run_insertion(InsertionTask(
        fit_config(base_cfg, velocity_m_s, iop_pa, toughness_j_m2, strength_pa), record,
        progress, desc=record.name if record is not None else "fit run"))
    return ({**puncture_features(res.trace, res.breach_time_s, width),
             "pqrst": features_of(res.trace, width)}, res)


def _fit_task(args):
    """A fit run as a sweep task: args of :func:`run_features`."""
    return run_features(*args)


class _Runs:
    """The fit's runs, each made once: features by (condition, G_c, A). The new runs of one
    evaluation (one per condition) are one sweep on the executor; each gets a recording named
    by stage and evaluation if recordings (a recording.RunRecordings) is given."""

    def __init__(self, base_cfg, conditions, executor, recordings):
        self.base, self.conditions = base_cfg, conditions
        self.executor, self.recordings, self.made = executor, recordings, {}

    def __call__(self, name, toughness, strength):
        keys = [(v, p, float(g), float(a))
                for (v, p, _), g, a in zip(self.conditions, toughness, strength)]
        new = [k for k in dict.fromkeys(keys) if k not in self.made]
        specs = [self._spec(name, k) for k in new]
        tasks = [(self.base, *k, spec, self.executor.in_process) for k, spec in zip(new, specs)]

        def done(i, out):
            features, res = out
            if self.recordings is not None:
                self.recordings.store(specs[i], res)
            self.made[new[i]] = features
        self.executor.map(_fit_task, tasks, desc=f"calibrate {name}", on_result=done)
        return [self.made[k] for k in keys]

    def _spec(self, name, key):
        if self.recordings is None:
            return None
        v, p = key[:2]
        return self.recordings.spec(f"{name}_{condition_label(v, p)}", iop_pa=p,
                                    direct=self.executor.in_process)


def _next_point(us, rs, u_first, log_space, tol_n, xtol):
    """The next point (u) of one component from its evaluations so far (us, rs; u = x or
    log x), or None when it is done: its last residual is within tol_n, or a sign change is
    bracketed within xtol (of log x, or relative to x), or the bracket is inverted (the root
    lies within the scatter of the model's force). Next: the secant through the last two
    points if it rises (and, once bracketed, falls inside the bracket; else the bracket's
    middle), else u_first; a step at most MAX_LOG_STEP in log x."""
    if abs(rs[-1]) <= tol_n:
        return None
    secant = None
    if len(us) > 1 and us[-1] != us[-2] and (rs[-1] - rs[-2]) / (us[-1] - us[-2]) > 0:
        secant = us[-1] - rs[-1] * (us[-1] - us[-2]) / (rs[-1] - rs[-2])
    neg = [u for u, r in zip(us, rs) if r < 0]
    pos = [u for u, r in zip(us, rs) if r > 0]
    if neg and pos:
        lo, hi = max(neg), min(pos)
        if (hi - lo if log_space else (hi - lo) / abs(hi)) <= xtol:
            return None
        return secant if secant is not None and lo < secant < hi else 0.5 * (lo + hi)
    u = secant if secant is not None else u_first
    if log_space:
        u = min(max(u, us[-1] - MAX_LOG_STEP), us[-1] + MAX_LOG_STEP)
    return u


def _solve_each(evaluate, x0, first_step, log_space, max_evaluations, tol_n, xtol):
    """Roots of each component of evaluate(x (n,), k) -> (residuals (n,) N, simulated (n,) N)
    (k the evaluation's index; each residual rises with its x): from x0, then first_step(x,
    r, sim), then :func:`_next_point` per component (on log x if log_space); a component that
    is done stays. Stops when all are done or after max_evaluations. Returns (history [(x
    list, residuals list)], best x (n,): each component's evaluation of least |residual|,
    converged: every component done)."""
    x = np.asarray(x0, dtype=float)
    fwd, back = (math.log, math.exp) if log_space else ((lambda a: a), (lambda a: a))
    history = []
    for k in range(max_evaluations):
        r, sim = (np.asarray(a, dtype=float) for a in evaluate(x, k))
        history.append((x.tolist(), r.tolist()))
        if not np.all(np.isfinite(r)):
            raise CalibrationError(f"a fit run lacks its feature at {x.tolist()}: cannot "
                                   "calibrate")
        first = np.asarray(first_step(x, r, sim), dtype=float)
        nxt = []
        for i in range(x.size):
            us = [fwd(h[0][i]) for h in history]
            rs = [h[1][i] for h in history]
            u_first = fwd(first[i]) if first[i] > 0 or not log_space else us[-1] - MAX_LOG_STEP
            nxt.append(_next_point(us, rs, u_first, log_space, tol_n, xtol))
        if all(u is None for u in nxt):
            break
        x = np.array([xi if u is None else back(u) for xi, u in zip(x, nxt)])
    else:
        nxt = [0]
    best = np.array([min(history, key=lambda h: abs(h[1][i]))[0][i] for i in range(x.size)])
    return history, best, all(u is None for u in nxt)


def _exponent(values, iops):
    """k of x = x_0 (P / P_0)^k through two (P, x) points."""
    return math.log(values[1] / values[0]) / math.log(iops[1] / iops[0])


def calibrate(base_cfg, max_evaluations=6, tol_n=FORCE_TOL_N, xtol=STRENGTH_TOL,
              log=None, recordings=None, executor=None):
    """Fit G_c per IOP on the paper's cutting forces (stage 1), then A per IOP on
    :func:`peak_targets` (stage 2), each by :func:`_solve_each` in at most max_evaluations
    evaluations, from base_cfg's strengths at each IOP; then the IOP law through them.
    Returns {'cutting_toughness_j_m2', 'failure_stress_pa' (at P0), 'iop_reference_pa' (P0,
    15 mmHg), 'iop_exponent_toughness', 'iop_exponent_strength', 'rms_error_n' (cutting
    force), 'rms_peak_error_n', 'per_condition': [{'iop_pa', 'cutting_toughness_j_m2',
    'failure_stress_pa', 'cutting_force_n', 'peak_force_n', 'q_force_n', 'drop_fraction',
    'peak_target_n', 'pqrst' (features_of's dict)}] of the final runs, 'evaluations': [(G_c list, residuals list)],
    'peak_evaluations': [(A list, residuals list)], 'conditions', 'converged'}.
    recordings: a recording.RunRecordings that gets one recording per run made, named by stage
    and evaluation; executor: the sweep executor of each evaluation's runs (default: this
    process)."""
    conds = fit_conditions()
    iops = [p for _, p, _ in conds]
    paper_f = np.array([f for _, _, f in conds])
    start = [material_at_iop(base_cfg.material, p) for p in iops]
    runs = _Runs(base_cfg, conds, executor or SerialExecutor(), recordings)
    rate = cut_area_rate_m(base_cfg)
    a0 = np.array([m.failure_stress_pa for m in start])

    def say(name, x, r):
        if log:
            log(f"{name} = {np.round(x, 6).tolist()}: residuals {np.round(r, 4).tolist()} N")

    def plateau(g, k):
        sim = np.array([f["cutting_force_n"] for f in runs(f"G{k}", g, a0)])
        say("G_c (J/m^2)", g, sim - paper_f)
        return sim - paper_f, sim

    hist_g, g_fit, ok_g = _solve_each(plateau, [m.cutting_toughness_j_m2 for m in start],
                                      lambda g, r, sim: g - r / rate, False, max_evaluations,
                                      tol_n, xtol)

    def peak(a, k):
        feats = runs(f"A{k}", g_fit, a)
        sim = np.array([f["peak_force_n"] for f in feats])
        target = peak_targets([f["q_force_n"] for f in feats])
        say("A (Pa)", a, sim - target)
        return sim - target, sim

    hist_a, a_fit, ok_a = _solve_each(peak, a0, lambda a, r, sim: a * (sim - r) / sim, True,
                                      max_evaluations, tol_n, xtol)
    final = runs("final", g_fit, a_fit)  # made in stage 2: no new run
    target = peak_targets([f["q_force_n"] for f in final])
    per = [{"iop_pa": p, "cutting_toughness_j_m2": float(g), "failure_stress_pa": float(a),
            "peak_target_n": float(pt), "pqrst": f.get("pqrst"), **{k: f[k] for k in (
                "cutting_force_n", "peak_force_n", "q_force_n", "drop_fraction")}}
           for p, g, a, pt, f in zip(iops, g_fit, a_fit, target, final)]
    return {"cutting_toughness_j_m2": float(g_fit[0]), "failure_stress_pa": float(a_fit[0]),
            "iop_reference_pa": float(iops[0]),
            "iop_exponent_toughness": _exponent(g_fit, iops),
            "iop_exponent_strength": _exponent(a_fit, iops),
            "rms_error_n": float(np.sqrt(np.mean(np.square(
                [f["cutting_force_n"] for f in final] - paper_f)))),
            "rms_peak_error_n": float(np.sqrt(np.mean(np.square(
                [f["peak_force_n"] for f in final] - target)))),
            "per_condition": per, "evaluations": hist_g, "peak_evaluations": hist_a,
            "conditions": conds, "converged": ok_g and ok_a}


def write_calibration(result, mesh, path=None):
    """config/calibration.yaml (or path): G_c, A and the IOP law with their provenance;
    atomic."""
    path = path or os.path.join(config_dir(), CALIBRATION_FILE)
    stamp = datetime.date.today().isoformat()
    t = load_paper_targets()
    conds = result["conditions"]
    mmhg = " and ".join(f"{pa_to_mmhg(p):g}" for _, p, _ in conds)
    forces = " / ".join(f"{f:g}" for _, _, f in conds)
    drop = next(d for v, d in t["drop_fraction"].items() if math.isclose(v, FIT_VELOCITY_M_S))
    k_g, k_a = result["iop_exponent_toughness"], result["iop_exponent_strength"]
    text = (f"# Fitted by `corneal-cut-sim calibrate --mesh {mesh}` on {stamp}, 2 mm/s at "
            f"{mmhg} mmHg: G_c on the paper's cutting forces {forces} N, then A on its drop "
            f"{drop:g} (the mean over the two IOPs) and peak ratio "
            f"{t['peak_ratio_18_over_15_at_2mm_s']:g} (corneal_cut_sim/calibration.py).\n"
            f"cutting_toughness_j_m2: {float(result['cutting_toughness_j_m2'])!r}  # G_c at "
            f"P0; cutting force rms error {result['rms_error_n']:.4f} N\n"
            f"failure_stress_pa: {float(result['failure_stress_pa'])!r}  # A at P0; peak rms "
            f"error {result['rms_peak_error_n']:.4f} N\n"
            "# The fitted IOP law, empirical (the model's own IOP effect is far smaller, "
            "docs/model.md): G_c and A x (P / P0)^k; exponents 0 (validate --physical-only) "
            "switch it off.\n"
            f"iop_reference_pa: {float(result['iop_reference_pa'])!r}  # P0 = "
            f"{pa_to_mmhg(result['iop_reference_pa']):g} mmHg\n"
            f"iop_exponent_toughness: {float(k_g)!r}  # k_G\n"
            f"iop_exponent_strength: {float(k_a)!r}  # k_A\n")
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path
