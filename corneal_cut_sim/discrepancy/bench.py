"""``bench --discrepancy``: the workflow's confusion matrix and parameter recovery over seeded
twin experiments (discrepancy.twin), half model of the given config (the realtime preset by
default).

Which effects are hidden: every catalog candidate the twin can hide (:func:`trial_effects`:
the names in both catalog.NAMES and twin.HIDDEN, in catalog order), then the null case; a new
catalog entry with a twin entry joins by itself. Trials that share a hidden magnitude share its
simulations: each trial's magnitude is one of :data:`LEVELS` evenly spaced levels of the twin's
range (seeded pick), and one simulator per worker (its FE runs cached) serves every trial it
runs; a hidden lag or nothing hidden needs no FE run for the data (the sensor is applied to the
ideal run). The groups of one magnitude are the tasks of one sweep (sweep.executor): in this
process, local processes or a dask cluster, with the same rows."""
import time

import numpy as np

from corneal_cut_sim.discrepancy.catalog import NAMES, NONE, UNEXPLAINED, candidate
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.twin import HIDDEN, twin_runs
from corneal_cut_sim.discrepancy.workflow import analyse

#: hidden magnitudes per effect: this many levels, evenly spaced over the twin's range
LEVELS = 4


def trial_effects():
    """The hidden effects of the benchmark: the catalog names the twin can hide, then None."""
    return tuple(n for n in NAMES if n in HIDDEN) + (None,)


def levels(hidden):
    """(LEVELS,) hidden magnitudes of an effect (its unit in twin.HIDDEN), the range's ends
    included."""
    _key, lo, hi, _unit = HIDDEN[hidden]
    return np.linspace(lo, hi, LEVELS)


def trial_plan(trials, seed=0, effects=None):
    """[(e, k, hidden, magnitude)] of the benchmark, grouped: trials of one hidden magnitude
    are consecutive (they share its FE runs); trial k of effect e draws from the seeded
    generator [seed, k, e] (its magnitude level first, then the data's noise)."""
    effects = trial_effects() if effects is None else tuple(effects)
    plan = []
    for e, hidden in enumerate(effects):
        for k in range(trials):
            rng = np.random.default_rng([seed, k, e])
            magnitude = None if hidden is None else float(rng.choice(levels(hidden)))
            plan.append((e, k, hidden, magnitude))
    return sorted(plan, key=lambda t: (t[0], -np.inf if t[3] is None else t[3], t[1]))


#: a group of one magnitude is split into tasks of at most this many trials (the null case's
#: 20 trials share no data FE runs)
GROUP_TRIALS = 5


def groups_of(plan, most=None):
    """The plan split into its groups of one (hidden, magnitude), in order; each split into
    pieces of at most `most` trials if given."""
    out = {}
    for t in plan:
        out.setdefault((t[2], t[3]), []).append(t)
    groups = list(out.values())
    if most:
        groups = [g[i:i + most] for g in groups for i in range(0, len(g), most)]
    return groups


def interleaved(groups):
    """The tasks taken in turn from each row (the null case first, then the catalog effects
    from the last), so that a benchmark cut short has covered every row about equally."""
    rows = {}
    for g in groups:
        rows.setdefault(g[0][2], []).append(g)
    names = trial_effects()
    order = sorted(rows, key=lambda h: -names.index(h))  # None is the last name: first
    out = []
    while any(rows[h] for h in order):
        out.extend(rows[h].pop(0) for h in order if rows[h])
    return out


def trial(sim, cfg, seed, e, k, hidden):
    """One seeded trial on the shared simulator: its bench row."""
    rng = np.random.default_rng([seed, k, e])
    magnitude = None if hidden is None else float(rng.choice(levels(hidden)))
    runs, _truths, true = twin_runs(sim, cfg.iop_pa, rng, hidden, magnitude=magnitude)
    t0, runs0 = time.perf_counter(), sim.runs
    _problem, result = analyse(runs, cfg, sim=sim)
    wall = time.perf_counter() - t0
    named = result["effect"]
    row = {"hidden": hidden or NONE, "trial": k, "true": true, "named": named,
           "wall_s": wall, "fe_runs": sim.runs - runs0, "value": None, "stderr": None,
           "recovered": None}
    if hidden is not None and named == hidden:
        p = candidate(hidden).param
        v, sd = result["best_fit"].values[p], result["best_fit"].stderr[p]
        row.update(value=float(v), stderr=float(sd),
                   recovered=bool(abs(v - true) <= max(sd, 0.15 * abs(true))))
    return row


#: the worker process's simulator (its FE runs cached across the groups it is given)
_WORKER = {}


def row_line(row):
    """One line of text of a bench row."""
    return (f"{row['hidden']} trial {row['trial']}: named {row['named']}"
            + (f", {row['value']:.4g}" if row["value"] is not None else "")
            + (f" (true {row['true']:.4g})" if row["true"] is not None else "")
            + f", {row['wall_s']:.1f} s, {row.get('fe_runs', 0)} FE runs")


def _group(task):
    """(rows, FE runs made) of one group of trials (cfg, seed, group, log_rows) on the
    worker's cached simulator; each row printed as it is done if log_rows."""
    from corneal_cut_sim import progress
    cfg, seed, group, log_rows = task
    sim = _WORKER.get(repr(cfg))
    if sim is None:
        sim = _WORKER[repr(cfg)] = Simulator(cfg)
    before, rows = sim.runs, []
    for e, k, hidden, _m in group:
        rows.append(trial(sim, cfg, seed, e, k, hidden))
        if log_rows:
            progress.write(row_line(rows[-1]))
    return rows, sim.runs - before


def run(cfg, trials=20, seed=0, effects=None, log=None, executor=None):
    """{'rows': [{hidden, trial, true, named, value, stderr, recovered, wall_s, fe_runs}],
    'confusion':
    {hidden: {named: count}}, 'right': {hidden: fraction named right}, 'recovery': {hidden:
    fraction recovered}, 'false_discoveries': int, 'workflow_wall_s': median wall time of one
    analysis (s), 'workflow_wall_min_s', 'total_wall_s', 'fe_runs': int, 'trials': int,
    'workers': int, 'executor': str}. effects: the hidden effects (default
    :func:`trial_effects`). The groups of one magnitude (at most :data:`GROUP_TRIALS` trials
    each, rows taken in turn) are the sweep's tasks on `executor` (default: this process);
    each worker keeps one simulator, so a worker's later groups reuse its FE runs. The rows do
    not depend on where a group runs: a trial depends only on its seed and on FE runs, which
    are deterministic."""
    from corneal_cut_sim.sweep.executor import SerialExecutor
    executor = executor or SerialExecutor()
    effects = trial_effects() if effects is None else tuple(effects)
    plan = trial_plan(trials, seed, effects)
    rows, fe_runs = [], [0]
    t_all = time.perf_counter()
    # rows printed where the trial runs, except on a cluster (the group's rows when it is back)
    remote = executor.kind == "dask"
    tasks = [(cfg, seed, g, log is not None and not remote)
             for g in interleaved(groups_of(plan, GROUP_TRIALS))]

    def done(_i, out):
        group_rows, n = out
        fe_runs[0] += n
        rows.extend(group_rows)
        if log:
            for r in group_rows if remote else ():
                log(row_line(r))
            log(f"group of {group_rows[0]['hidden']} at {group_rows[0]['true']} done "
                f"({len(rows)}/{len(plan)} trials)")
    try:
        executor.map(_group, tasks, desc="twin trials", on_result=done)
    finally:
        if executor.in_process:
            _WORKER.clear()  # the simulator's FE runs are not kept past the benchmark here
    order = {(h or NONE, k): i for i, (_e, k, h, _m) in enumerate(sorted(plan, key=lambda t: t[:2]))}
    rows.sort(key=lambda r: order[(r["hidden"], r["trial"])])
    confusion = {}
    for h in effects:
        confusion[h or NONE] = {}
    for r in rows:
        confusion[r["hidden"]].setdefault(r["named"], 0)
        confusion[r["hidden"]][r["named"]] += 1
    right = {h: counts.get(h, 0) / trials for h, counts in confusion.items()}
    recovery = {h: float(np.mean([r["recovered"] is True for r in rows if r["hidden"] == h]))
                for h in confusion if h != NONE}
    walls = [r["wall_s"] for r in rows]
    return {"rows": rows, "confusion": confusion, "right": right, "recovery": recovery,
            "false_discoveries": sum(1 for r in rows if r["hidden"] == NONE
                                     and r["named"] not in (NONE, UNEXPLAINED)),
            "workflow_wall_s": float(np.median(walls)), "workflow_wall_min_s": float(min(walls)),
            "total_wall_s": time.perf_counter() - t_all, "fe_runs": fe_runs[0],
            "trials": trials, "workers": executor.workers, "executor": executor.describe(),
            "mesh": cfg.mesh}


def format_report(rep, full_trials=20):
    """The confusion matrix, the recovery rates and the wall times as text; the total time
    extrapolated to full_trials trials per row (the measured time per trial times the trials:
    an upper bound, later trials reuse more cached runs)."""
    names = sorted({r["named"] for r in rep["rows"]} | set(rep["confusion"]))
    lines = [f"discrepancy workflow, {rep['trials']} seeded twin trials per row (half "
             f"{rep['mesh']} model, 1 and 2 mm/s, 0.01 N noise, {LEVELS} magnitude levels per "
             "effect):",
             "hidden \\ named | " + " | ".join(names)]
    for h, counts in rep["confusion"].items():
        lines.append(f"{h} | " + " | ".join(str(counts.get(n, 0)) for n in names))
    for h, frac in rep["recovery"].items():
        lines.append(f"{h}: named {rep['right'][h]:.0%}, parameter recovered (stderr or 15 %) "
                     f"{frac:.0%}")
    total_right = sum(c.get(h, 0) for h, c in rep["confusion"].items())
    lines.append(f"named right overall: {total_right}/{len(rep['rows'])} (goal >= 95 %); "
                 f"false discoveries in the null trials: {rep['false_discoveries']} (goal 0)")
    lines.append(f"one workflow run: {rep['workflow_wall_s']:.1f} s median, "
                 f"{rep['workflow_wall_min_s']:.1f} s min; {rep['fe_runs']} FE runs in all")
    per_trial = rep["total_wall_s"] / max(len(rep["rows"]), 1)
    lines.append(f"benchmark: {rep['total_wall_s']:.0f} s on "
                 f"{rep.get('executor', 'one process')}; at {full_trials} trials per row about "
                 f"{per_trial * full_trials * len(rep['confusion']) / 60:.0f} min or less")
    return "\n".join(lines)
