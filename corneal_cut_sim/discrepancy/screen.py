"""Refit, screen and accept: the statistics of the workflow.

The FE response is linearised about a centre (one FE run per run's condition there, and one
more per FE parameter, each moved by its step: finite differences); a law of the toughness is
its exact change of G_c in each run; the sensor terms (offset per run, load cell lag) are
applied exactly. Every refit (the base one and each candidate's) is globalised on FE runs
(:meth:`Problem.refine`): a step of the linear model, inside a trust region of TRUST_STEPS
finite-difference steps, is kept only when the FE chi^2 at its values falls below the best
so far; the columns learn from every FE check (a Broyden secant update), a kept step moves
the centre there (its FE runs become the centre's forces), a refused one halves the trust
region. It stops when a kept step moved the FE response by at most CHORD_STEPS steps, or the
trust region falls below that, or after REFINE_CHECKS FE checks.
Every fit is a least-squares fit of the measured forces weighted by the noise estimated from
the data (residuals.noise_sd); every verdict is checked on FE runs at the fitted values.

Screen: the residual of the base refit against each candidate's signature (its prediction's
derivative), with the directions of the base parameters projected out: the score
z = g.r / |g| (r, g in noise units) is N(0, 1) without the effect. A candidate whose projected
signature is under 5 % of its own, or under one noise unit for one step, is not identifiable on
the data; two whose projected signatures have |cos| > 0.9 are indistinguishable.
Accept the best-scoring candidate only if its refit gives dBIC > 10 (on FE runs at the fitted
values), the held-out check improves (each condition predicted from a fit on the others, with
the candidate's parameter at its joint value against 0), it explains at least half of the
structured excess of the residual (chi^2 / N - 1), or leaves an excess that noise alone
gives (within EXCESS_Z of its standard deviation 1 / sqrt(N): the noise is estimated from the
data), and leaves a white residual (whiteness below Z_WHITE). Otherwise: 'none' if the base
refit's residual is noise (chi^2 / N <= 1.5 and white), else 'unexplained'.
"""
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from corneal_cut_sim.discrepancy.catalog import (BASE, CATALOG, NONE, UNEXPLAINED,
                                                 config_value, overrides_for,
                                                 toughness_factor)
from corneal_cut_sim.discrepancy.residuals import excess_sd, noise_sd, on_run_samples

DBIC_MIN = 10.0
STRUCTURED_CHI2 = 1.5
COLLINEAR_COS = 0.9
MIN_EXPLAINED = 0.5
#: ... or leave an excess chi^2 / N - 1 within this many of its standard deviations under
#: noise alone (residuals.excess_sd: the noise is estimated, so a weak effect's excess, a few
#: per cent of N, is not known to better than 1 / sqrt(N) and its explained fraction is noise)
EXCESS_Z = 2.0
#: a residual is white noise while its pooled lag-1 autocorrelation, times sqrt(N), stays below
Z_WHITE = 4.0
#: a refit has converged when a kept step moved the FE response at most this many
#: finite-difference steps (the linear model is then trusted to that step)
CHORD_STEPS = 0.25
#: the largest trust region: a fit moves an FE parameter at most this many finite-difference
#: steps from the centre
TRUST_STEPS = 5.0
#: FE checks (one FE run per run's condition each) of one refit at most
REFINE_CHECKS = 8
#: the candidates refitted: the best-scoring one and the next ones scoring at least
#: CONTENDER_SCORE of its |score| (CONTENDERS in all); the refit of the largest FE-checked dBIC
#: is the best candidate (a score is a one-step slope: an effect's signature is not linear over
#: its magnitude: a hidden friction of 0.23 scores 18.0 against a lag's 18.3 in a bench trial)
CONTENDER_SCORE = 0.5
CONTENDERS = 2


def _catalog_start(cfg, p):
    """The catalog value of parameter p in cfg (an additive one starts at 0)."""
    return 0.0 if p.additive else config_value(cfg, p.key)


@dataclass
class Linearisation:
    """FE runs about a centre {Param: catalog value}: per run the force at the centre (m,), the
    change per step of each FE parameter (m, k), the traces at the centre, each run's own
    centre (its G_c with the toughness laws applied) and the steps {Param: catalog units}."""

    centre: dict
    fe_params: list
    traces: list
    base_force: list
    d_force: list
    run_centre: list
    steps: dict
    #: the parameters whose columns were differenced at the current centre
    fresh: set = field(default_factory=set)

    @classmethod
    def build(cls, sim, cfg, runs, centre, fe_params):
        traces, base_force, d_force = [], [], []
        steps = {p: step_of(p, centre) for p in fe_params}
        points = [centre] + [{**centre, p: centre[p] + steps[p]} for p in fe_params]
        sim.prefetch([(r.velocity_m_s, r.iop_pa, overrides_for(cfg, c))
                      for r in runs for c in points])  # independent runs: made together
        for r in runs:
            tr0 = sim.trace(r.velocity_m_s, r.iop_pa, overrides_for(cfg, centre))
            cols = []
            for p in fe_params:
                moved = dict(centre)
                moved[p] = centre[p] + steps[p]
                tr = sim.trace(r.velocity_m_s, r.iop_pa, overrides_for(cfg, moved))
                cols.append(tr.axial_force_n - tr0.axial_force_n)
            traces.append(tr0)
            base_force.append(tr0.axial_force_n)
            d_force.append(np.column_stack(cols) if cols else np.zeros((len(tr0), 0)))
        return cls(dict(centre), list(fe_params), traces, base_force, d_force,
                   [dict(centre) for _ in runs], steps, set(fe_params))

    def copy(self):
        """A copy whose centre can move (chord steps) without moving this one's."""
        return Linearisation(dict(self.centre), list(self.fe_params), list(self.traces),
                             list(self.base_force), list(self.d_force),
                             [dict(c) for c in self.run_centre], dict(self.steps),
                             set(self.fresh))


def step_of(p, centre):
    """Finite-difference step of p at the centre (catalog units)."""
    return p.step * (abs(centre[p]) if p.relative else 1.0)


@dataclass
class Fit:
    """A fit: values and stderr {Param: catalog units}, offsets (N) and their stderr per run,
    chi2 (linear model), residuals per run (N, linear model)."""

    free: list
    values: dict
    stderr: dict
    offsets: list
    offset_stderr: list
    chi2: float
    residuals: list
    n: int = 0
    checked: dict = field(default_factory=dict)


class Problem:
    """The runs (measured force curves), their noise, the simulator and the linearised
    model; :meth:`data`, :meth:`observe` and :meth:`noise_of` say what is observed."""

    def __init__(self, runs, sim, cfg, candidates=CATALOG, log=None):
        self.runs, self.sim, self.cfg = runs, sim, cfg
        self.log = log or (lambda _t: None)
        self.sigma = [self.noise_of(r) for r in runs]
        self.candidates = list(candidates)
        self.lag = next((c.param for c in self.candidates if c.param.kind == "lag"), None)
        self.n = int(sum(len(self.data(k)) for k in range(len(runs))))
        fe = list(BASE) + [c.param for c in self.candidates if c.param.kind == "fe"]
        centre = {p: _catalog_start(cfg, p) for p in fe}
        self.tau0 = float(cfg.load_cell_tau_s)
        #: every parameter's starting catalog value (the config's model)
        self.start = dict(centre)
        self.start.update({c.param: (self.tau0 if c.param.kind == "lag"
                                     else _catalog_start(cfg, c.param))
                           for c in self.candidates})
        self.gc = BASE[0]
        self.laws = [c.param for c in self.candidates if c.param.kind == "toughness"]
        self.lin = Linearisation.build(sim, cfg, runs, centre, fe)

    # -- what is observed -----------------------------------------------------------------------
    def noise_of(self, run):
        """The noise (N) of a run's samples, from its data alone."""
        return max(noise_sd(run.force_n), 1e-6)

    def data(self, k):
        """The measured values (n,) of run k."""
        return self.runs[k].force_n

    def observe(self, k, force, trace, tau, offset):
        """What run k would measure (n,) of a simulated force (m,) N on trace's samples,
        through the load cell (tau s), plus the offset (N)."""
        return on_run_samples(self.runs[k], trace, force[:, None], max(tau, 0.0))[:, 0] + offset

    # -- the linear model --------------------------------------------------------------------
    def predict(self, k, values, offset):
        """Force (n,) N predicted for run k at {Param: catalog value} (missing: the centre's)
        plus the offset (N)."""
        lin = self.lin
        u = lin.base_force[k] + lin.d_force[k] @ self._dx(k, values)
        tau = values.get(self.lag, self.tau0) if self.lag is not None else self.tau0
        return self.observe(k, u, lin.traces[k], tau, offset)

    def _law_factor(self, k, values):
        """G_c factor (-) of the toughness laws at `values` (missing: the centre's) in run k."""
        run, f = self.runs[k], 1.0
        for p in self.laws:
            v = values.get(p, self.lin.centre.get(p, self.start[p]))
            f *= toughness_factor(self.cfg, p, v, run.velocity_m_s, run.iop_pa)
        return f

    def fit(self, free, fixed=None, run_ids=None, trust=TRUST_STEPS):
        """Least-squares fit of params `free` (with `fixed` {Param: value}) and one offset per
        run in run_ids (default all), each FE or law parameter within `trust` steps of the
        centre. Returns a :class:`Fit`."""
        fixed = dict(fixed or {})
        run_ids = list(range(len(self.runs))) if run_ids is None else list(run_ids)
        centre = dict(self.start)
        centre.update(self.lin.centre)
        scale = [step_of(p, centre) if p in self.lin.centre else p.step for p in free]
        n_off = len(run_ids)
        x0 = np.zeros(len(free) + n_off)
        lo, hi = np.full(x0.size, -np.inf), np.full(x0.size, np.inf)
        for i, p in enumerate(free):
            lo[i] = (p.lower - centre[p]) / scale[i]
            if p.kind != "lag":  # the linear FE model is trusted this many steps out
                lo[i], hi[i] = max(lo[i], -trust), trust
            else:  # a lag far below the sample interval has no slope: start at one step
                x0[i] = max(x0[i], 1.0 - centre[p] / scale[i])
        for j, k in enumerate(run_ids[:n_off]):  # offsets start at the mean gap
            x0[len(free) + j] = float(np.mean(self.data(k) - self.predict(k, fixed, 0.0)))
        x0 = np.maximum(x0, lo + 1e-12)

        def values_of(x):
            v = dict(fixed)
            v.update({p: centre[p] + x[i] * scale[i] for i, p in enumerate(free)})
            return v

        def offset(x, j):
            return x[len(free) + j] if n_off else 0.0

        def resid(x):
            v = values_of(x)
            return np.concatenate([(self.data(k) - self.predict(k, v, offset(x, j)))
                                   / self.sigma[k] for j, k in enumerate(run_ids)])

        if x0.size == 0:  # nothing free: the residual as it is
            x0 = np.zeros(0)
            fun = resid(x0)
            return Fit([], values_of(x0), {}, [0.0] * len(run_ids), [0.0] * len(run_ids),
                       float(fun @ fun), self._split(fun, run_ids), fun.size)
        # derivatives over 1/20 of a finite-difference step
        sol = least_squares(resid, x0, bounds=(lo, hi), diff_step=0.05,
                            x_scale=np.r_[np.ones(len(free)), np.full(n_off, 0.01)])
        n = sol.fun.size
        chi2 = float(sol.fun @ sol.fun)
        try:
            cov = np.linalg.pinv(sol.jac.T @ sol.jac) * max(1.0, chi2 / max(n - x0.size, 1))
            sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        except np.linalg.LinAlgError:
            sd = np.full(x0.size, np.nan)
        v = values_of(sol.x)
        offs = [float(o) for o in sol.x[len(free):]] if n_off else [0.0] * len(run_ids)
        offs_sd = [float(o) for o in sd[len(free):]] if n_off else [0.0] * len(run_ids)
        return Fit(list(free), v, {p: float(sd[i] * scale[i]) for i, p in enumerate(free)},
                   offs, offs_sd, chi2, self._split(sol.fun, run_ids), n)

    def _split(self, fun, run_ids):
        """Noise-unit residual vector -> residuals per run (data units)."""
        res, start = [], 0
        for k in run_ids:
            m = len(self.data(k))
            res.append(fun[start:start + m] * self.sigma[k])
            start += m
        return res

    # -- FE check of a fit -------------------------------------------------------------------
    def checked(self, fit):
        """Residuals per run (N) of FE runs at the fit's values (sensor terms applied):
        {'residuals': [(n,)], 'chi2': float, 'predictions': [(n,)]}."""
        fe = {p: v for p, v in fit.values.items() if p.kind in ("fe", "toughness")}
        tau = fit.values.get(self.lag, self.tau0) if self.lag is not None else self.tau0
        res, preds, traces, chi2 = [], [], [], 0.0
        self.sim.prefetch([(r.velocity_m_s, r.iop_pa, overrides_for(self.cfg, fe))
                           for r in self.runs])
        for k, r in enumerate(self.runs):
            tr = self.sim.trace(r.velocity_m_s, r.iop_pa, overrides_for(self.cfg, fe))
            traces.append(tr)
            pred = self.observe(k, tr.axial_force_n, tr, tau, fit.offsets[k])
            res.append(self.data(k) - pred)
            preds.append(pred)
            chi2 += float(np.sum((res[-1] / self.sigma[k]) ** 2))
        fit.checked = {"residuals": res, "chi2": chi2, "predictions": preds, "traces": traces}
        return fit.checked

    def chord(self, fit):
        """Move the linearisation's centre to a checked fit (its FE runs become the centre's
        forces), keeping the columns: a chord (simplified Newton) step without new FE runs for
        the derivatives."""
        lin = self.lin
        lin.centre.update({p: v for p, v in fit.values.items()
                           if p in lin.centre or p in self.laws})
        lin.fresh = set()
        for k, tr in enumerate(fit.checked["traces"]):
            rc = dict(lin.centre)
            rc[self.gc] = lin.centre[self.gc] * self._law_factor(k, lin.centre)
            lin.run_centre[k] = rc
            lin.base_force[k] = tr.axial_force_n
            lin.traces[k] = tr

    def _dx(self, k, values):
        """(p,) move of run k's FE parameters from its centre to `values`, in steps."""
        eff = dict(values)
        eff[self.gc] = values.get(self.gc, self.lin.centre[self.gc]) \
            * self._law_factor(k, values)
        rc = self.lin.run_centre[k]
        return np.array([(eff.get(p, rc[p]) - rc[p]) / self.lin.steps[p]
                         for p in self.lin.fe_params])

    def moved(self, fit):
        """Largest move (in steps) of the FE response from the centre over the runs."""
        return max([0.0] + [float(np.max(np.abs(self._dx(k, fit.values)), initial=0.0))
                            for k in range(len(self.runs))])

    def secant(self, fit):
        """Broyden update of each run's columns from the centre to a checked fit: the FE change
        the linear model missed, along the fit's move (the columns are new arrays: copies of
        the linearisation share the old ones)."""
        lin = self.lin
        for k, tr in enumerate(fit.checked["traces"]):
            dx = self._dx(k, fit.values)
            du = tr.axial_force_n - lin.base_force[k]
            nn = float(dx @ dx)
            if nn < 1e-12 or du.shape != lin.base_force[k].shape:
                continue
            miss = du - lin.d_force[k] @ dx
            lin.d_force[k] = lin.d_force[k] + np.outer(miss, dx / nn)

    def stale(self, free):
        """The FE parameters among `free` whose columns were not differenced at the centre."""
        return [p for p in self.lin.fe_params if p in free and p not in self.lin.fresh]

    def relinearise(self, fe):
        """New finite differences about the centre for the FE parameters `fe` (the other
        columns kept; a law of the toughness in the centre is in each run's centre G_c, as
        :meth:`chord` puts it)."""
        old, centre = self.lin, dict(self.lin.centre)
        new = Linearisation.build(self.sim, self.cfg, self.runs, centre, fe)
        for k in range(len(self.runs)):
            cols = [new.d_force[k][:, fe.index(p)] if p in fe else old.d_force[k][:, i]
                    for i, p in enumerate(old.fe_params)]
            new.d_force[k] = np.column_stack(cols)
            new.run_centre[k][self.gc] = centre[self.gc] * self._law_factor(k, centre)
        new.fe_params = list(old.fe_params)
        new.steps = {p: new.steps.get(p, old.steps[p]) for p in old.fe_params}
        new.fresh = old.fresh | set(fe)
        self.lin = new

    def centre_fit(self):
        """The centre as a checked fit (offsets fitted; the linear model is exact there)."""
        f = self.fit([], fixed=dict(self.lin.centre))
        self.checked(f)
        return f

    def refine(self, free, best=None):
        """Globalised least-squares refit of `free` (and the offsets) on FE runs, starting from
        the checked fit `best` at the centre (default :meth:`centre_fit`): see the module
        docstring. Returns the best checked :class:`Fit` (the centre is left there)."""
        best = self.centre_fit() if best is None else best
        trust, fresh = TRUST_STEPS, False
        for _ in range(REFINE_CHECKS):
            f = self.fit(free, trust=trust)
            step = self.moved(f)
            chk = self.checked(f)
            self.secant(f)
            kept = chk["chi2"] < best.checked["chi2"]
            self.log(f"refit of {_names(free)}: {'kept' if kept else 'refused'} a step of "
                     f"{step:.2g} (FE chi2 {chk['chi2']:.5g}, best {best.checked['chi2']:.5g})")
            if kept:
                self.chord(f)
                best = f
                trust = min(TRUST_STEPS, max(trust, 2.0 * step))
            else:
                trust = 0.5 * step
            if (step if kept else trust) <= CHORD_STEPS:  # settled on these columns
                stale = self.stale(free)
                if fresh or not stale:
                    break
                self.relinearise(stale)  # new finite differences at the best: settled there too?
                fresh, trust = True, TRUST_STEPS
        if set(best.free) != set(free):  # no step kept: the start, with every free value
            values = dict(best.values)
            for p in free:
                values.setdefault(p, self.lin.centre.get(p, self.start[p]))
            best = Fit(list(free), values, dict(f.stderr), best.offsets, best.offset_stderr,
                       best.chi2, best.residuals, best.n, best.checked)
        return best

    # -- screening -----------------------------------------------------------------------------
    def signatures(self, fit):
        """({name: (N,) projected signature}, {name: (N,) raw signature}) of each candidate at
        the base fit, in noise units per step; base directions (G_c, A, offsets) projected
        out."""
        def column(values, offsets):
            return np.concatenate([self.predict(k, values, offsets[k]) / self.sigma[k]
                                   for k in range(len(self.runs))])

        ref = column(fit.values, fit.offsets)
        centre = dict(self.start)
        centre.update(self.lin.centre)
        cols = []
        for p in BASE:
            v = dict(fit.values)
            v[p] = v[p] + step_of(p, centre)
            cols.append(column(v, fit.offsets) - ref)
        for k in range(len(self.runs)):
            e = np.zeros(len(self.runs))
            e[k] = 0.01
            cols.append(column(fit.values, np.array(fit.offsets) + e) - ref)
        B = np.column_stack(cols)
        raw, proj = {}, {}
        for c in self.candidates:
            v = dict(fit.values)
            v[c.param] = v.get(c.param, centre[c.param]) + c.param.step
            g = column(v, fit.offsets) - ref
            coef, *_ = np.linalg.lstsq(B, g, rcond=None)
            raw[c.name], proj[c.name] = g, g - B @ coef
        return proj, raw


def _names(params):
    return "+".join(p.name for p in params)


def screen(problem, base_fit):
    """Scores of the candidates against the base fit's residual: [{name, score, identifiable,
    projected_norm}], best first, and the indistinguishable groups [[names]]."""
    proj, raw = problem.signatures(base_fit)
    r = np.concatenate([res / problem.sigma[k] for k, res in enumerate(base_fit.residuals)])
    return rank(problem.candidates, proj, raw, r)


def rank(candidates, proj, raw, r):
    """The screen's verdict of the candidates' signatures on a residual r (noise units):
    proj and raw {name: signature per step, base directions projected out / as it is} ->
    ([{name, score, identifiable, projected_norm}] best first, [[indistinguishable names]])."""
    rows = []
    for c in candidates:
        g, g0 = proj[c.name], raw[c.name]
        ng, n0 = float(np.linalg.norm(g)), float(np.linalg.norm(g0))
        ident = ng > 1.0 and n0 > 0 and ng / n0 > 0.05
        rows.append({"name": c.name, "score": float(g @ r / ng) if ng > 0 else 0.0,
                     "identifiable": bool(ident), "projected_norm": ng})
    rows.sort(key=lambda d: (not d["identifiable"], -abs(d["score"])))
    groups, ident = [], [d["name"] for d in rows if d["identifiable"]]
    for i, a in enumerate(ident):
        for b in ident[i + 1:]:
            cos = abs(proj[a] @ proj[b]) / (np.linalg.norm(proj[a]) * np.linalg.norm(proj[b]))
            if cos > COLLINEAR_COS:
                for grp in groups:
                    if a in grp or b in grp:
                        grp.update({a, b})
                        break
                else:
                    groups.append({a, b})
    return rows, [sorted(g) for g in groups]


def contenders(rows):
    """The screen's rows (best first) whose candidates are refitted (see CONTENDER_SCORE)."""
    ident = [d for d in rows if d["identifiable"]]
    if not ident:
        return []
    top = abs(ident[0]["score"])
    return [d for d in ident[:CONTENDERS] if abs(d["score"]) >= CONTENDER_SCORE * top]


def held_out(problem, param, value):
    """Held-out check of a candidate at its joint value: each condition (or each run, with one
    condition) predicted by a base fit on the others (its own offset fitted alone), with the
    candidate's parameter at `value` and at its start. Returns {'folds': [{held_out, rms_base_n,
    rms_candidate_n}], 'improves': bool}, or None with fewer than two folds."""
    runs = problem.runs
    conds = sorted({(r.velocity_m_s, r.iop_pa) for r in runs})
    if len(conds) >= 2:
        folds = [[k for k, r in enumerate(runs) if (r.velocity_m_s, r.iop_pa) == c]
                 for c in conds]
    elif len(runs) >= 2:
        folds = [[k] for k in range(len(runs))]
    else:
        return None
    start = problem.start[param]
    out, tot_b, tot_c = [], 0.0, 0.0
    for fold in folds:
        train = [k for k in range(len(runs)) if k not in fold]
        rms = []
        for v in (start, value):
            f = problem.fit(list(BASE), fixed={param: v}, run_ids=train)
            fixed = dict(f.values)
            g = problem.fit([], fixed=fixed, run_ids=fold)
            rms.append(math.sqrt(g.chi2 / max(g.n, 1)))
        tot_b += rms[0] ** 2
        tot_c += rms[1] ** 2
        out.append({"held_out": [runs[k].label for k in fold], "rms_base_sigma": rms[0],
                    "rms_candidate_sigma": rms[1]})
    return {"folds": out, "improves": bool(tot_c < tot_b)}


def whiteness(problem, residuals):
    """sqrt(N) x the pooled lag-1 autocorrelation of the residuals (in noise units): about
    N(0, 1) for white noise, large for a structured residual."""
    num = den = 0.0
    n = 0
    for k, res in enumerate(residuals):
        r = np.asarray(res) / problem.sigma[k]
        num += float(r[1:] @ r[:-1])
        den += float(r @ r)
        n += r.size
    return float(num / den * math.sqrt(n)) if den > 0 else 0.0


def decide(problem):
    """The whole analysis: base refit, screen, refit with the best, accept. Returns a dict for
    the report."""
    base = problem.refine(list(BASE))
    chk = base.checked
    rows, groups = screen(problem, base)
    chi2_red_base = chk["chi2"] / base.n
    z_base = whiteness(problem, chk["residuals"])
    result = {"base": base, "screen": rows, "indistinguishable": groups, "best": None,
              "best_fit": None, "dbic": None, "held_out": None, "explained": None,
              "chi2_per_sample_base": chi2_red_base, "whiteness_base": z_base,
              "whiteness_best": None, "excess_z_best": None}
    structured = chi2_red_base > STRUCTURED_CHI2 or z_base >= Z_WHITE
    effect = UNEXPLAINED if structured else NONE
    lin0, tried, won = problem.lin, [], None
    for d in contenders(rows):  # each refit from the base linearisation, the best one kept
        problem.lin = lin0.copy()
        cand = next(c for c in problem.candidates if c.name == d["name"])
        f = problem.refine(list(BASE) + [cand.param], best=base)
        fchk = f.checked
        dbic = chk["chi2"] - fchk["chi2"] - math.log(base.n)
        tried.append({"name": cand.name, "delta_bic": float(dbic)})
        if won is None or dbic > won[3]:
            won = (cand, f, fchk, dbic, problem.lin)
    result["refitted"] = tried
    if won is not None:
        cand, f, fchk, dbic, problem.lin = won
        excess_b, excess_c = chi2_red_base - 1.0, fchk["chi2"] / f.n - 1.0
        explained = 1.0 - excess_c / excess_b if excess_b > 0 else 0.0
        ho = held_out(problem, cand.param, f.values[cand.param])
        z_best = whiteness(problem, fchk["residuals"])
        left = excess_c / excess_sd(f.n)
        result.update(best=cand, best_fit=f, dbic=float(dbic), held_out=ho,
                      explained=float(explained), whiteness_best=z_best,
                      excess_z_best=float(left))
        ok_ho = ho["improves"] if ho is not None else True
        ok_excess = explained >= MIN_EXPLAINED or left <= EXCESS_Z
        if dbic > DBIC_MIN and ok_ho and ok_excess and z_best < Z_WHITE:
            effect = cand.name
    result["effect"] = effect
    result["reduced"] = (None if len(problem.runs) >= 2 else
                         "one run: no held-out check; the effect rests on dBIC alone")
    return result
