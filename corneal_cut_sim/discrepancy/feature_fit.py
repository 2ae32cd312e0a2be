"""The workflow on reported features (a feature table or the paper's numbers) instead of force
curves: a nonlinear refit in which every residual is an FE evaluation.

Features are few (a plateau, a drop, a peak per condition), and the drop and the peak are not
linear in the failure stress over a finite-difference step (the puncture falls on the jagged
force of the cut), so a linearised model of them does not hold. Here each fit is a
Levenberg-Marquardt iteration whose every trial point is run through the FE (one run per
condition, cut short FEATURE_MARGIN_M past full width) and kept only if its FE chi^2 is lower;
the derivatives are finite differences of FE runs (G_c, A and FE candidates: one run per
condition each), exact chain rules through G_c for the laws of the toughness (speed, IOP: in a
run at one speed and IOP they are a change of G_c), and re-reads of the cached runs for the
sensor terms (the load cell's lag, the force offset, shared by all features). The features of a
run are calibrate's (calibration.puncture_features: P, Q and the cutting force tied to the
puncture). Nothing reported is a linear prediction: every chi^2 is of FE runs.

Screen and acceptance as for curves (screen.rank; dBIC > 10; a held-out improvement, by
velocity, or by IOP at one velocity; at least half the excess explained), except that the noise
is the features' reported uncertainty and the whiteness of a curve's residual is replaced by a
goodness of fit: chi^2 within its 99th percentile for the degrees of freedom left (the same
test tells 'none' from 'unexplained').
"""
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2 as chi2_dist

from corneal_cut_sim.calibration import puncture_features
from corneal_cut_sim.discrepancy.catalog import (BASE, CATALOG, NONE, UNEXPLAINED, Param,
                                                 config_value, overrides_for,
                                                 toughness_factor)
from corneal_cut_sim.discrepancy.errors import DiscrepancyInputError
from corneal_cut_sim.discrepancy.screen import DBIC_MIN, MIN_EXPLAINED, contenders, rank
from corneal_cut_sim.scenario.sensor import first_order_lag

#: the runs of a feature fit stop this far past full width (the features end there)
FEATURE_MARGIN_M = 0.3e-3
#: the force offset shared by every feature (a tare error of the lab's load cell); reported
#: features are tared, so it has a prior: 0 within the median uncertainty of the table's forces
#: (without it, on the paper's few numbers, an offset of -0.05 N traded against G_c and took up
#: the drops; a table without forces has no offset)
OFFSET = Param("offset_n", None, "offset", 0.005, "N")
#: Levenberg-Marquardt: iterations, trial points per iteration, largest move per iteration (in
#: finite-difference steps of each parameter); a fit ends when an iteration lowers chi^2 by
#: less than CONVERGED of it or CONVERGED_CHI2 (both far below the dBIC gate of 10)
MAX_ITERATIONS = 6
MAX_TRIALS = 3
MAX_MOVE_STEPS = 4.0
CONVERGED = 0.01
CONVERGED_CHI2 = 0.1
#: percentile of chi^2 (its degrees of freedom) under which the residual is noise
FIT_PERCENTILE = 0.99


@dataclass
class FeatureFit:
    """A fit: free params, values {Param: catalog value} (all parameters), stderr {Param},
    chi2 (FE), n (features), predicted features (n,), resid (n,) noise units, jac (n, k) of the
    predictions per finite-difference step of each free parameter (noise units), iterations."""

    free: list
    values: dict
    stderr: dict
    chi2: float
    n: int
    predicted: np.ndarray
    resid: np.ndarray
    jac: np.ndarray = None
    iterations: int = 0
    feature_ids: list = field(default_factory=list)


class FeatureProblem:
    """Features against the model cfg (an InsertionConfig), runs through sim (a
    residuals.Simulator). :meth:`predict` gives the model's features at a set of values."""

    def __init__(self, features, sim, cfg, candidates=CATALOG, log=None):
        self.features, self.sim, self.cfg = list(features), sim, cfg
        self.log = log or (lambda _t: None)
        self.candidates = list(candidates)
        self.n = len(self.features)
        forces = [f.sd for f in self.features if f.kind.endswith("_n")]
        #: the offset's prior standard deviation (N), None without force features
        self.offset_sd = float(np.median(forces)) if forces else None
        self.base = list(BASE) + ([OFFSET] if forces else [])
        if self.n <= len(self.base):
            raise DiscrepancyInputError(
                f"{self.n} feature(s): the base refit ({', '.join(p.name for p in self.base)}) "
                f"needs more than {len(self.base)}")
        self.value = np.array([f.value for f in self.features])
        self.sd = np.array([f.sd for f in self.features])
        self.conds = sorted({c for f in self.features for c in f.conditions})
        self.width_m = cfg.keratome.full_width_at_m
        self.short = {"travel_m": min(cfg.travel_m, self.width_m + FEATURE_MARGIN_M),
                      "hold_s": 0.0}
        self.lag = next((c.param for c in self.candidates if c.param.kind == "lag"), None)
        self.start = {p: (0.0 if p.key is None or p.additive else config_value(cfg, p.key))
                      for p in self.base + [c.param for c in self.candidates]}

    # -- the model's features ---------------------------------------------------------------
    def runs_at(self, values):
        """{condition: (trace, puncture time s)} of FE runs at values {Param: catalog value}
        (all but the sensor terms, lag and offset; missing: the start)."""
        self.prefetch([values])
        over = self._overrides(values)
        return {c: self.sim.run(c[0], c[1], over) for c in self.conds}

    def _overrides(self, values):
        fe = {p: v for p, v in values.items() if p.kind not in ("lag", "offset")}
        return {**overrides_for(self.cfg, fe), **self.short}

    def prefetch(self, points):
        """Make the FE runs at each of points [values] together (Simulator.prefetch)."""
        self.sim.prefetch([(c[0], c[1], self._overrides(v)) for v in points
                           for c in self.conds])

    def read(self, runs, values):
        """{condition: {'plateau_n', 'peak_n', 'drop'}} of the runs through the load cell (its
        lag at values) plus the offset."""
        tau = max(values.get(self.lag, self.start.get(self.lag, 0.0)), 0.0) if self.lag else 0.0
        off = values.get(OFFSET, 0.0)
        out = {}
        for c, (tr, breach) in runs.items():
            f = first_order_lag(tr.time_s, tr.axial_force_n, tau) if tau > 0 else tr.axial_force_n
            pf = puncture_features(replace(tr, axial_force_n=f + off), breach + 3.0 * tau,
                                   self.width_m)
            out[c] = {"plateau_n": pf["cutting_force_n"], "peak_n": pf["peak_force_n"],
                      "drop": pf["drop_fraction"]}
        return out

    def combine(self, per_cond):
        """(n,) the features' model values from per-condition features: the mean over a
        feature's IOPs, or for 'peak_ratio' the peak at its second IOP over its first."""
        out = np.empty(self.n)
        for i, f in enumerate(self.features):
            got = [per_cond[c] for c in f.conditions]
            if f.kind == "peak_ratio":
                out[i] = got[1]["peak_n"] / got[0]["peak_n"]
            else:
                out[i] = float(np.mean([g[f.kind] for g in got]))
        return out

    def predict(self, values):
        """(predicted (n,), per-condition features, runs) at values (missing: the start)."""
        v = dict(self.start)
        v.update(values)
        runs = self.runs_at(v)
        per = self.read(runs, v)
        return self.combine(per), per, runs

    def model_features(self, values):
        """{condition: {'plateau_n', 'peak_n', 'drop'}} of the model at values."""
        return self.predict(values)[1]

    # -- derivatives ------------------------------------------------------------------------
    def scale(self, p, values):
        """One finite-difference step of p at values (catalog units)."""
        return p.step * (abs(values[p]) if p.relative else 1.0)

    def jacobian(self, free, values, pred, per, runs):
        """(n, k) change of the predictions (noise units) per step of each free parameter."""
        v = dict(self.start)
        v.update(values)
        cols = []
        gc = BASE[0]
        d_gc = None  # per-condition feature change per unit ln G_c (for the toughness laws)
        moves = dict.fromkeys(gc if p.kind == "toughness" else p for p in free
                              if p.kind not in ("lag", "offset"))
        self.prefetch([{**v, p: v[p] + self.scale(p, v)} for p in moves])  # the FE columns

        def per_gc():
            h = self.scale(gc, v)
            moved = dict(v)
            moved[gc] = v[gc] + h
            per2 = self.read(self.runs_at(moved), moved)
            dl = math.log1p(h / v[gc])
            return {c: {k: (per2[c][k] - per[c][k]) / dl for k in per[c]} for c in per}

        for p in free:
            h = self.scale(p, v)
            moved = dict(v)
            moved[p] = v[p] + h
            if p.kind == "toughness":
                d_gc = d_gc or per_gc()
                per2 = {}
                for (vel, iop), feats in per.items():
                    dlnf = (math.log(toughness_factor(self.cfg, p, moved[p], vel, iop))
                            - math.log(toughness_factor(self.cfg, p, v[p], vel, iop)))
                    per2[(vel, iop)] = {k: feats[k] + d_gc[(vel, iop)][k] * dlnf for k in feats}
            elif p.kind in ("lag", "offset"):
                per2 = self.read(runs, moved)
            else:
                per2 = self.read(self.runs_at(moved), moved)
            cols.append((self.combine(per2) - pred) / self.sd)
        return np.column_stack(cols) if cols else np.zeros((self.n, 0))

    # -- the fit ----------------------------------------------------------------------------
    def fit(self, free, fixed=None, ids=None, start=None):
        """Levenberg-Marquardt fit of the params `free` (the others at `fixed`, else at
        `start`, else the config's) on the features ids (default all), every trial point an FE
        evaluation. Returns a :class:`FeatureFit`."""
        ids = list(range(self.n)) if ids is None else list(ids)
        v = dict(self.start)
        v.update(start or {})
        v.update(fixed or {})
        for p in free:
            if p.kind == "lag" and v[p] < p.step:  # a lag far below a sample has no slope
                v[p] = p.step

        prior = OFFSET in free  # the offset's prior as one more residual

        def evaluate(values):
            pred, per, runs = self.predict(values)
            r = (self.value - pred) / self.sd
            ok = bool(np.all(np.isfinite(r[ids])))
            pen = (values[OFFSET] / self.offset_sd) ** 2 if prior else 0.0
            return pred, per, runs, r, float(r[ids] @ r[ids]) + pen if ok else math.inf

        def rows(jac, r):
            """The fit's residual (noise units) and its Jacobian, the prior's row appended."""
            if not prior:
                return jac, r[ids]
            j = free.index(OFFSET)
            row = np.zeros((1, len(free)))
            row[0, j] = self.scale(OFFSET, v) / self.offset_sd
            return np.vstack([jac, row]), np.r_[r[ids], -v[OFFSET] / self.offset_sd]

        pred, per, runs, r, chi2 = evaluate(v)
        if not math.isfinite(chi2):
            bad = [self.features[i].label for i in ids if not np.isfinite(r[i])]
            raise DiscrepancyInputError(f"the model has no puncture feature for {bad} at the "
                                        "start of the fit: the condition is outside what it "
                                        "can predict")
        lam, it, jac, moved = 1e-2, 0, None, False
        for it in range(1, MAX_ITERATIONS + 1):
            jac = self.jacobian(free, v, pred, per, runs)[ids]
            if not free:
                break
            ja, ra = rows(jac, r)
            a, g = ja.T @ ja, ja.T @ ra
            drop = 0.0
            damp = np.diag(np.diag(a)) + 1e-9 * np.eye(len(free))
            moved = False
            for _ in range(MAX_TRIALS):
                dx = np.linalg.solve(a + lam * damp, g)
                dx = np.clip(dx, -MAX_MOVE_STEPS, MAX_MOVE_STEPS)
                trial = dict(v)
                for j, p in enumerate(free):
                    trial[p] = max(v[p] + dx[j] * self.scale(p, v), p.lower)
                got = evaluate(trial)
                if got[4] < chi2:
                    drop = chi2 - got[4]
                    v, (pred, per, runs, r, chi2) = trial, got
                    lam = max(lam / 3.0, 1e-6)
                    moved = True
                    break
                lam *= 4.0
            self.log(f"feature fit {[p.name for p in free]}: iteration {it}, chi2 {chi2:.4g}, "
                     f"{self.sim.runs} FE runs")
            if not moved or drop < max(CONVERGED * (chi2 + drop), CONVERGED_CHI2):
                break
        if free and moved:  # the derivatives at the point the fit ends on
            jac = self.jacobian(free, v, pred, per, runs)[ids]
        k = len(free)
        sd = {}
        if k:
            ja, _ra = rows(jac, r)
            cov = np.linalg.pinv(ja.T @ ja) * max(1.0, chi2 / max(len(ids) - k, 1))
            sd = {p: float(math.sqrt(max(cov[j, j], 0.0)) * self.scale(p, v))
                  for j, p in enumerate(free)}
        return FeatureFit(list(free), v, sd, chi2, len(ids), pred, r, jac, it, ids)

    # -- screen -----------------------------------------------------------------------------
    def signatures(self, fit):
        """({name: projected signature (n,)}, {name: raw}) of each candidate at the fit,
        noise units per step, the base directions projected out."""
        pred, per, runs = self.predict(fit.values)
        cand = [c.param for c in self.candidates]
        b = (fit.jac if fit.free == self.base and len(fit.feature_ids) == self.n else
             self.jacobian(self.base, fit.values, pred, per, runs))
        jac = self.jacobian(cand, fit.values, pred, per, runs)
        raw, proj = {}, {}
        for j, c in enumerate(self.candidates):
            g = jac[:, j]
            coef, *_ = np.linalg.lstsq(b, g, rcond=None)
            raw[c.name], proj[c.name] = g, g - b @ coef
        return proj, raw


def folds(problem):
    """[[feature ids]] of the held-out check: by velocity, or by IOP at one velocity; [] with
    fewer than two."""
    vs = sorted({f.velocity_m_s for f in problem.features})
    key = ((lambda f: f.velocity_m_s) if len(vs) >= 2 else (lambda f: f.iops_pa))
    keys = sorted({key(f) for f in problem.features})
    if len(keys) < 2:
        return []
    return [[i for i, f in enumerate(problem.features) if key(f) == k] for k in keys]


def held_out(problem, param, value, base_fit, cand_fit):
    """Each fold's features predicted by a base refit on the others, with the candidate at its
    start and at `value`: {'folds': [{held_out, chi2_base, chi2_candidate}], 'improves'}; None
    without two folds. The refits start at the joint fits' values."""
    out, tot_b, tot_c = [], 0.0, 0.0
    fs = folds(problem)
    if not fs:
        return None
    for fold in fs:
        train = [i for i in range(problem.n) if i not in fold]
        chi = []
        free = problem.base
        for v, start in ((problem.start[param], base_fit.values),
                         (value, cand_fit.values)):
            f = problem.fit(free, fixed={param: v}, ids=train, start=start)
            r = f.resid[fold]
            chi.append(float(r @ r))
        tot_b, tot_c = tot_b + chi[0], tot_c + chi[1]
        out.append({"held_out": [problem.features[i].label for i in fold],
                    "chi2_base": chi[0], "chi2_candidate": chi[1]})
    return {"folds": out, "improves": bool(tot_c < tot_b)}


def noise_like(chi2, dof):
    """True if chi2 lies within the FIT_PERCENTILE of its distribution with dof degrees of
    freedom; None when no degrees of freedom are left (no test)."""
    return None if dof <= 0 else bool(chi2 <= chi2_dist.ppf(FIT_PERCENTILE, dof))


def decide(problem):
    """Base refit, screen, refit with the best, accept: the result dict for the report."""
    base = problem.fit(problem.base)
    dof_b = base.n - len(problem.base)
    proj, raw = problem.signatures(base)
    rows, groups = rank(problem.candidates, proj, raw, base.resid)
    fit_ok_b = noise_like(base.chi2, dof_b)
    result = {"base": base, "screen": rows, "indistinguishable": groups, "best": None,
              "best_fit": None, "dbic": None, "held_out": None, "explained": None,
              "dof_base": dof_b, "dof_best": None, "noise_like_base": fit_ok_b,
              "noise_like_best": None, "reduced": []}
    effect = NONE if fit_ok_b else UNEXPLAINED
    tried, won = [], None
    for d in contenders(rows):
        cand = next(c for c in problem.candidates if c.name == d["name"])
        f = problem.fit(problem.base + [cand.param], start=base.values)
        dbic = base.chi2 - f.chi2 - math.log(base.n)
        tried.append({"name": cand.name, "delta_bic": float(dbic)})
        if won is None or dbic > won[2]:
            won = (cand, f, dbic)
    result["refitted"] = tried
    if won is not None:
        cand, f, dbic = won
        dof_c = f.n - len(f.free)
        excess_b = base.chi2 / max(dof_b, 1) - 1.0
        excess_c = f.chi2 / max(dof_c, 1) - 1.0
        explained = 1.0 - excess_c / excess_b if excess_b > 0 else 0.0
        ho = held_out(problem, cand.param, f.values[cand.param], base, f)
        ok_fit = noise_like(f.chi2, dof_c)
        result.update(best=cand, best_fit=f, dbic=float(dbic), held_out=ho,
                      explained=float(explained), dof_best=dof_c, noise_like_best=ok_fit)
        if (dbic > DBIC_MIN and (ho is None or ho["improves"]) and explained >= MIN_EXPLAINED
                and ok_fit is not False):
            effect = cand.name
    if not folds(problem):
        result["reduced"].append("one velocity and one IOP: no held-out check; the effect "
                                 "rests on dBIC and the goodness of fit alone")
    if result["dof_best"] is not None and result["dof_best"] <= 0:
        result["reduced"].append("no degrees of freedom left with the candidate: no "
                                 "goodness-of-fit test")
    result["effect"] = effect
    result["reduced"] = "; ".join(result["reduced"]) or None
    return result
