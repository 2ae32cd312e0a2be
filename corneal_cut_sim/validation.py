"""`validate`: the paper's grid (1 and 2 mm/s x 15-18 mmHg), PQRST features against the paper.

Library level (no ROS): runs :class:`Insertion` per condition, extracts features, compares them
with config/paper_targets.yaml and writes validation.md / validation.json. Goals are those of the
scenario issue; every number is measured, never copied from the paper.
"""
import json
import math
import os
from dataclasses import replace

import numpy as np

from corneal_cut_sim.analysis.features import cutting_start_m, features_of
from corneal_cut_sim.paper import load_paper_targets, paper_reference
from corneal_cut_sim.sweep.executor import SerialExecutor
from corneal_cut_sim.sweep.insertion_runs import InsertionTask, run_insertion
from corneal_cut_sim.units import condition_label, mm_s_to_m_s, mmhg_to_pa, pa_to_mmhg

GRID_MM_S = (1.0, 2.0)
GRID_MMHG = (15.0, 16.0, 17.0, 18.0)
#: goals of the scenario issue (measured by validate, reported as they are)
PLATEAU_TOL_N = 0.014
DROP_TOL = 0.03
PEAK_RATIO_TOL = 0.05
QUASI_STATIC_MAX = 0.05  # kinetic / internal energy before puncture
JUMP_MAX_N = 0.02  # largest single-sample change in the plateau of the 200 Hz curve


def grid(velocities_mm_s=GRID_MM_S, iops_mmhg=GRID_MMHG):
    """[(velocity m/s, iop Pa)] of the validation grid."""
    return [(mm_s_to_m_s(v), mmhg_to_pa(p)) for v in velocities_mm_s for p in iops_mmhg]


def run_name(velocity_m_s, iop_pa):
    """The name of a grid run's outputs (CSV, recording): ``run_<condition>``."""
    return f"run_{condition_label(velocity_m_s, iop_pa)}"


def run_configs(configs, executor=None, recordings=None, names=None, on_run=None, desc="runs"):
    """[InsertionResult] of each InsertionConfig in configs, in order, through the sweep
    executor (default: this process). recordings: a recording.RunRecordings that gets each
    run's recording, named names[i]; on_run(i, InsertionResult) is called in this process as
    each run is done (write its outputs there: an interrupted sweep keeps them)."""
    executor = executor or SerialExecutor()
    tasks = [InsertionTask(cfg, None if recordings is None else recordings.spec(
        names[i], iop_pa=cfg.iop_pa, direct=executor.in_process),
        progress=executor.in_process, desc=names[i] if names else desc)
        for i, cfg in enumerate(configs)]

    def done(i, res):
        if recordings is not None:
            recordings.store(tasks[i].record, res)
        if on_run is not None:
            on_run(i, res)
    return executor.map(run_insertion, tasks, desc, on_result=done)


def run_grid(base_cfg, conditions, breach_times=None, executor=None, recordings=None,
             on_run=None, desc="validate"):
    """{(velocity m/s, iop Pa): Trace} for each condition, from base_cfg (InsertionConfig),
    through the sweep executor (default: this process). breach_times: a dict that receives
    each run's puncture time (s); recordings: a recording.RunRecordings (one recording per
    run, named :func:`run_name`); on_run((v, p), Trace) in this process as each run is done."""
    conditions = list(conditions)
    names = [run_name(v, p) for v, p in conditions]
    results = run_configs([replace(base_cfg, velocity_m_s=v, iop_pa=p) for v, p in conditions],
                          executor, recordings, names, None if on_run is None else
                          (lambda i, res: on_run(conditions[i], res.trace)), desc)
    if breach_times is not None:
        breach_times.update({c: r.breach_time_s for c, r in zip(conditions, results)})
    return {c: r.trace for c, r in zip(conditions, results)}


def quasi_static_ratio(trace, t_from, t_before):
    """Largest kinetic / internal energy ratio (-) of a Trace over t_from <= t < t_before (s);
    NaN if empty. For "before the puncture" t_before is the puncture sample: its interval holds
    the failure's dynamic release."""
    t = trace.time_s
    if not (math.isfinite(t_from) and not math.isnan(t_before)):
        return float("nan")
    sel = (t >= t_from) & (t < t_before) & (trace.internal_energy_j > 0)
    return float(trace.energy_ratio()[sel].max()) if sel.any() else float("nan")


def largest_jump(trace, start_m, end_m):
    """Largest single-sample change of a Trace's axial force (N) with start_m <= insertion <=
    end_m."""
    x, f = trace.insertion_m, trace.axial_force_n
    sel = np.flatnonzero((x >= start_m) & (x <= end_m))
    return float(np.abs(np.diff(f[sel])).max()) if sel.size > 1 else float("nan")


def _key(v, p):
    return f"v{v * 1e3:g}_mm_s_iop{pa_to_mmhg(p):g}"


def compare(results, targets=None, breach_times=None):
    """Rows of the validation table: each feature with the paper's value and the difference.

    results: {(velocity m/s, iop Pa): Trace}; breach_times: {(v, p): puncture time s} (the
    quasi-static check runs from contact to puncture). Returns (table list of dicts, features).
    """
    t = targets or load_paper_targets()
    feats = {(v, p): features_of(r, t["r_insertion_m"]) for (v, p), r in results.items()}
    table = []

    def add(quantity, condition, sim, paper, tol=None, unit="", upper=None):
        diff = sim - paper if (paper is not None and math.isfinite(sim)) else float("nan")
        met = None if tol is None else bool(math.isfinite(diff) and abs(diff) <= tol)
        if upper is not None:
            met = bool(math.isfinite(sim) and sim <= upper)
        table.append({"quantity": quantity, "condition": condition, "simulated": sim,
                      "paper": paper, "difference": diff, "tolerance": tol, "upper": upper,
                      "met": met, "unit": unit})

    for (v, p), f in sorted(feats.items()):
        cond = f"{v * 1e3:g} mm/s, {pa_to_mmhg(p):g} mmHg"
        ref = paper_reference(v, p, t)
        paper_plateau = ref.get("plateau_n")
        add("cutting force Q..full width", cond, f["cutting_force_n"], paper_plateau,
            PLATEAU_TOL_N if math.isclose(v, 2e-3) and paper_plateau is not None else None, "N")
        add("drop P->Q", cond, f["drop_fraction"], ref.get("drop_fraction"),
            DROP_TOL if math.isclose(v, 2e-3) else None, "-")
        add("peak P", cond, f["peak_force_n"], None, None, "N")
        add("R position", cond, f["r_insertion_m"], ref["full_width_at_m"], None, "m")
        add("PQRST shape", cond, float(f["has_pqrst"]), 1.0, 0.0, "-")
        trace = results[(v, p)]
        t_b = (breach_times or {}).get((v, p), float("nan"))
        f["puncture_time_s"] = t_b
        add("KE/IE from contact to puncture (max)", cond,
            quasi_static_ratio(trace, f["onset_time_s"], t_b), None, None, "-",
            upper=QUASI_STATIC_MAX)
        add("KE/IE over the whole run (max)", cond,
            quasi_static_ratio(trace, 0.0, math.inf), None, None, "-")
        x_q = cutting_start_m(trace, f)
        x_q = x_q if math.isfinite(x_q) else 0.0
        add("largest 200 Hz jump, Q..full width", cond,
            largest_jump(trace, x_q, ref["full_width_at_m"]), None, None, "N", upper=JUMP_MAX_N)
        add("non-finite values", cond, float(trace.non_finite_count()), 0.0, 0.0, "-")
    p15, p18 = mmhg_to_pa(15.0), mmhg_to_pa(18.0)
    for v in sorted({v for v, _ in feats}):
        if (v, p15) in feats and (v, p18) in feats:
            ratio = feats[(v, p18)]["peak_force_n"] / feats[(v, p15)]["peak_force_n"]
            paper = t["peak_ratio_18_over_15_at_2mm_s"] if math.isclose(v, 2e-3) else None
            add("peak ratio 18/15 mmHg", f"{v * 1e3:g} mm/s", ratio, paper,
                PEAK_RATIO_TOL if paper is not None else None, "-")
        plateaus = [feats[(v, p)]["cutting_force_n"] for p in sorted(p for w, p in feats if w == v)]
        if len(plateaus) > 1:
            mono = bool(np.all(np.diff(plateaus) > 0))
            add("cutting force increases with IOP", f"{v * 1e3:g} mm/s", float(mono), 1.0, 0.0, "-")
    v1, v2 = 1e-3, 2e-3
    common = sorted(p for v, p in feats if math.isclose(v, v1) and (v2, p) in feats)
    if common:
        inc = np.mean([feats[(v2, p)]["cutting_force_n"] / feats[(v1, p)]["cutting_force_n"] - 1
                       for p in common])
        add("cutting force increase 1 -> 2 mm/s", "mean over IOPs", float(inc),
            t["velocity_increase_1_to_2"], None, "-")
    return table, {_key(v, p): f for (v, p), f in feats.items()}


def _fmt(x, unit):
    if x is None:
        return ""
    if isinstance(x, float) and not math.isfinite(x):
        return "n/a"
    if unit == "m":
        return f"{x * 1e3:.3f} mm"
    if unit == "N":
        return f"{x:.4f} N"
    return f"{x:.3f}"


def format_table(table):
    """The table as Markdown."""
    lines = ["| quantity | condition | simulated | paper | difference | goal | met |",
             "|---|---|---|---|---|---|---|"]
    for r in table:
        goal = "" if r["tolerance"] is None else f"±{_fmt(r['tolerance'], r['unit'])}"
        if r.get("upper") is not None:
            goal = f"<= {_fmt(r['upper'], r['unit'])}"
        met = "" if r["met"] is None else ("yes" if r["met"] else "NO")
        lines.append(f"| {r['quantity']} | {r['condition']} | {_fmt(r['simulated'], r['unit'])} | "
                     f"{_fmt(r['paper'], r['unit'])} | {_fmt(r['difference'], r['unit'])} | "
                     f"{goal} | {met} |")
    return "\n".join(lines)


def write_outputs(out_dir, table, features, header):
    """validation.md and validation.json in out_dir (written atomically)."""
    os.makedirs(out_dir, exist_ok=True)
    md = f"# Validation against the paper\n\n{header}\n\n{format_table(table)}\n"
    js = json.dumps({"header": header, "table": table, "features": features}, indent=1,
                    default=lambda o: None if isinstance(o, float) and not math.isfinite(o) else o)
    for name, text in (("validation.md", md), ("validation.json", js)):
        tmp = os.path.join(out_dir, f".{name}.tmp")
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, os.path.join(out_dir, name))


#: the numerical checks: halving the mass scaling or the damping moves the peak and the cutting
#: force < 2 %; the realtime preset stays within 5 % of the refined mesh on cutting force and peak
MASS_SCALING_TOL = 0.02
MESH_TOL = 0.05


def sensitivity_checks(base_cfg, velocity_m_s=2e-3, iop_pa=None, refined_mesh="refined",
                       executor=None, on_run=None):
    """Table rows of the numerical checks at one condition (default 2 mm/s, 15 mmHg): the
    baseline, the same with half the mass scaling, with half the damping, and on the refined
    mesh, as one sweep (executor: as in :func:`run_configs`; on_run(name, Trace) as each run is
    done). Returns (rows list of dicts as in compare(),
    {'baseline'|'mass_halved'|'damping_halved'|'refined': Trace})."""
    iop_pa = mmhg_to_pa(15.0) if iop_pa is None else iop_pa
    base = replace(base_cfg, velocity_m_s=velocity_m_s, iop_pa=iop_pa)
    variants = {"baseline": base,
                "mass_halved": replace(base, mass_scale_factor=0.5 * base.mass_scale_factor),
                "damping_halved": replace(base, damping_1_s=0.5 * base.damping_1_s),
                "refined": replace(base, mesh=refined_mesh)}
    names = list(variants)
    done = None if on_run is None else (lambda i, res: on_run(names[i], res.trace))
    runs = {k: r.trace for k, r in zip(names, run_configs(
        list(variants.values()), executor, names=[f"check_{k}" for k in names], on_run=done,
        desc="checks"))}
    feats = {k: features_of(r) for k, r in runs.items()}
    cond = f"{velocity_m_s * 1e3:g} mm/s, {pa_to_mmhg(iop_pa):g} mmHg"
    out = []

    def rel(a, b):
        return abs(a - b) / abs(b) if (math.isfinite(a) and math.isfinite(b) and b) else float("nan")

    for quantity, key, other, tol in (
            ("cutting force change, mass scaling halved", "cutting_force_n", "mass_halved",
             MASS_SCALING_TOL),
            ("peak change, mass scaling halved", "peak_force_n", "mass_halved",
             MASS_SCALING_TOL),
            ("cutting force change, damping halved", "cutting_force_n", "damping_halved",
             MASS_SCALING_TOL),
            ("peak change, damping halved", "peak_force_n", "damping_halved", MASS_SCALING_TOL),
            (f"cutting force, {base.mesh} vs {refined_mesh} mesh", "cutting_force_n", "refined",
             MESH_TOL),
            (f"peak, {base.mesh} vs {refined_mesh} mesh", "peak_force_n", "refined", MESH_TOL)):
        d = rel(feats["baseline"][key], feats[other][key])
        out.append({"quantity": quantity, "condition": cond, "simulated": d, "paper": None,
                    "difference": float("nan"), "tolerance": None, "upper": tol,
                    "met": None if tol is None else bool(math.isfinite(d) and d <= tol),
                    "unit": "-", "values_n": [feats["baseline"][key], feats[other][key]]})
    return out, runs
