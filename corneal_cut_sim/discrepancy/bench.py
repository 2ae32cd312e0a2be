"""``bench --discrepancy``: the workflow's confusion matrix and parameter recovery over seeded
twin experiments (discrepancy.twin), half realtime model. One simulator serves every trial, so
trials share the FE runs they have in common (a hidden lag or no effect needs no FE run of its
own for the data)."""
import time

import numpy as np

from corneal_cut_sim.discrepancy.catalog import NONE, UNEXPLAINED, candidate
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.twin import HIDDEN, twin_runs
from corneal_cut_sim.discrepancy.workflow import analyse

#: what each trial hides: the catalog effects the twin can hide, and nothing
TRIAL_EFFECTS = ("load_cell_lag", "toughness_rate", "friction", None)


def run(cfg, trials=20, seed=0, effects=TRIAL_EFFECTS, log=None):
    """{'rows': [{hidden, true, named, value, stderr, recovered, wall_s}], 'confusion':
    {hidden: {named: count}}, 'recovery': {hidden: fraction}, 'false_discoveries': int,
    'workflow_wall_s': median wall time of one analysis (s), 'fe_runs': int}."""
    sim = Simulator(cfg)
    rows = []
    for hidden in effects:
        for k in range(trials):
            rng = np.random.default_rng([seed, k, (effects.index(hidden))])
            runs, _truths, true = twin_runs(sim, cfg.iop_pa, rng, hidden)
            t0 = time.perf_counter()
            _problem, result = analyse(runs, cfg, sim=sim)
            wall = time.perf_counter() - t0
            named = result["effect"]
            row = {"hidden": hidden or NONE, "true": true, "named": named, "wall_s": wall,
                   "value": None, "stderr": None, "recovered": None}
            if hidden is not None and named == hidden:
                p = candidate(hidden).param
                v, sd = result["best_fit"].values[p], result["best_fit"].stderr[p]
                row.update(value=float(v), stderr=float(sd),
                           recovered=bool(abs(v - true) <= max(sd, 0.15 * abs(true))))
            rows.append(row)
            if log:
                log(f"{row['hidden']} trial {k}: named {named}"
                    + (f", {row['value']:.4g} (true {true:.4g})" if row["value"] is not None
                       else "") + f", {wall:.1f} s")
    confusion = {}
    for r in rows:
        confusion.setdefault(r["hidden"], {}).setdefault(r["named"], 0)
        confusion[r["hidden"]][r["named"]] += 1
    recovery = {h: float(np.mean([r["recovered"] is True for r in rows if r["hidden"] == h]))
                for h in confusion if h != NONE}
    return {"rows": rows, "confusion": confusion, "recovery": recovery,
            "false_discoveries": sum(1 for r in rows if r["hidden"] == NONE
                                     and r["named"] not in (NONE, UNEXPLAINED)),
            "workflow_wall_s": float(np.median([r["wall_s"] for r in rows])),
            "fe_runs": sim.runs, "trials": trials}


def format_report(rep):
    """The confusion matrix and recovery rates as text."""
    names = sorted({r["named"] for r in rep["rows"]} | set(rep["confusion"]))
    lines = [f"discrepancy workflow, {rep['trials']} seeded twin trials per row (half "
             "realtime model, 1 and 2 mm/s, 0.01 N noise):",
             "hidden \\ named | " + " | ".join(names)]
    for h, counts in rep["confusion"].items():
        lines.append(f"{h} | " + " | ".join(str(counts.get(n, 0)) for n in names))
    for h, frac in rep["recovery"].items():
        right = rep["confusion"][h].get(h, 0) / rep["trials"]
        lines.append(f"{h}: named {right:.0%}, parameter recovered (stderr or 15 %) {frac:.0%}")
    lines.append(f"false discoveries in the null trials: {rep['false_discoveries']}")
    lines.append(f"one workflow run: {rep['workflow_wall_s']:.1f} s (median); "
                 f"{rep['fe_runs']} FE runs in all")
    return "\n".join(lines)
