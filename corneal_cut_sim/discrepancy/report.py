"""The output folder: report.md, report.json, residual PNGs before and after, model.yaml; of
force curves (:func:`write`) or of reported features (:func:`write_features`)."""
import json
import math
import os

import numpy as np
import yaml

from corneal_cut_sim.discrepancy.catalog import BASE, NONE, UNEXPLAINED, overrides_for
from corneal_cut_sim.discrepancy.residuals import PHASES, phase_masks
from corneal_cut_sim.units import m_s_to_mm_s, pa_to_mmhg


def _rms(a):
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def _rms_block(problem, residuals):
    """{'overall': N, 'per_run': {label: N}}."""
    return {"overall": _rms(np.concatenate(residuals)),
            "per_run": {r.label: _rms(res) for r, res in zip(problem.runs, residuals)}}


def _phases(problem, residuals):
    """{label: {phase: rms N}} on the phases of each run's simulated curve."""
    out = {}
    for k, r in enumerate(problem.runs):
        tr = problem.lin.traces[k]
        cfg = problem.sim.config(r.velocity_m_s, r.iop_pa)
        masks = phase_masks(r, tr, cfg.move_s)
        out[r.label] = {ph: (_rms(residuals[k][m]) if m.any() else None)
                        for ph, m in masks.items()}
    return out


def _conditions(problem, residuals):
    """{'v mm/s, p mmHg': rms N} over the runs of each condition."""
    groups = {}
    for r, res in zip(problem.runs, residuals):
        key = f"{m_s_to_mm_s(r.velocity_m_s):g} mm/s, {pa_to_mmhg(r.iop_pa):g} mmHg"
        groups.setdefault(key, []).append(res)
    return {k: _rms(np.concatenate(v)) for k, v in groups.items()}


def model_values(result):
    """{Param: catalog value} of the final model: the base refit, plus the effect if one was
    accepted."""
    fit = result["best_fit"] if result["effect"] not in (NONE, UNEXPLAINED) else result["base"]
    return fit, {p: v for p, v in fit.values.items()}


def model_yaml(problem, result):
    """The scenario mapping of the updated model (SI, nested as --config reads it)."""
    from corneal_cut_sim.config import _nested
    _fit, values = model_values(result)
    flat = {"mesh": problem.cfg.mesh, "half": problem.cfg.half,
            "load_cell_tau_s": float(problem.cfg.load_cell_tau_s)}
    flat.update({k: float(v) for k, v in overrides_for(problem.cfg, values).items()})
    return _nested(flat)


def _best_candidate(result, extra):
    """report.json's best_candidate block (None if no candidate was refitted): its name, value,
    stderr, unit, dBIC, explained fraction and held-out check, curves and features alike, plus
    `extra` (the fit's own goodness: whiteness for curves, chi^2 for features)."""
    best, fit = result["best"], result["best_fit"]
    if best is None:
        return None
    out = {"name": best.name, "value": float(fit.values[best.param]),
           "stderr": float(fit.stderr[best.param]), "unit": best.param.unit,
           "delta_bic": result["dbic"], "explained_fraction": result["explained"],
           "held_out": result["held_out"]}
    out.update(extra)
    return out


def _best_line(b, excess, goodness, no_held_out):
    """report.md's line on the best candidate (a best_candidate block): its value, the gates
    and how it did on each; excess names what it explains, goodness the fit's own test,
    no_held_out the words when there was no held-out check."""
    ho = b["held_out"]
    return (f"\nBest candidate `{b['name']}` = {b['value']:.4g} ± {b['stderr']:.2g} "
            f"{b['unit']}: dBIC {b['delta_bic']:.4g} (accept > 10), explains "
            f"{b['explained_fraction'] * 100:.0f} % of {excess} (accept >= 50 %), {goodness}, "
            "held-out: " + (no_held_out if ho is None else
                            ("improves" if ho["improves"] else "does not improve")))


def build_json(problem, result, wall_s):
    fit, values = model_values(result)
    final = fit.checked["residuals"]
    before = result["base"].checked["residuals"]
    params = {p.name: {"value": float(v), "stderr": float(fit.stderr.get(p, float("nan"))),
                       "unit": p.unit} for p, v in values.items()
              if p in BASE or p in fit.free}
    for r, o, s in zip(problem.runs, fit.offsets, fit.offset_stderr):
        params[f"offset_n[{r.label}]"] = {"value": o, "stderr": s, "unit": "N"}
    best = result["best"]
    out = {
        "effect": result["effect"],
        "parameters": params,
        "rms_before_n": _rms_block(problem, before),
        "rms_after_n": _rms_block(problem, final),
        "noise_n": {r.label: s for r, s in zip(problem.runs, problem.sigma)},
        "chi2_per_sample_before": result["chi2_per_sample_base"],
        "whiteness_before": result["whiteness_base"],
        "candidates": result["screen"],
        "indistinguishable": result["indistinguishable"],
        "refitted": result["refitted"],
        "best_candidate": _best_candidate(result, {
            "whiteness": result["whiteness_best"], "excess_z": result["excess_z_best"],
            "rms_n": None if best is None else _rms_block(
                problem, result["best_fit"].checked["residuals"])}),
        "phases_before_n": _phases(problem, before),
        "phases_after_n": _phases(problem, final),
        "conditions_before_n": _conditions(problem, before),
        "conditions_after_n": _conditions(problem, final),
        "reduced_analysis": result["reduced"],
        "fe_runs": problem.sim.runs,
        "wall_time_s": wall_s,
    }
    return out


def _markdown(rep):
    lines = ["# Discrepancy report\n", f"**Effect: `{rep['effect']}`**\n"]
    if rep["reduced_analysis"]:
        lines.append(f"Reduced analysis: {rep['reduced_analysis']}.\n")
    lines.append("| parameter | value | stderr | unit |\n|---|---|---|---|")
    for k, d in rep["parameters"].items():
        lines.append(f"| {k} | {d['value']:.5g} | {d['stderr']:.3g} | {d['unit']} |")
    lines.append(f"\nRMS residual (N), base refit -> final model: overall "
                 f"{rep['rms_before_n']['overall']:.4g} -> {rep['rms_after_n']['overall']:.4g}")
    for lab, v in rep["rms_before_n"]["per_run"].items():
        lines.append(f"- {lab}: {v:.4g} -> {rep['rms_after_n']['per_run'][lab]:.4g} "
                     f"(noise {rep['noise_n'][lab]:.3g})")
    lines.append("\n## Residual by phase (N, before -> after)\n")
    lines.append("| run | " + " | ".join(PHASES) + " |\n|---|" + "---|" * len(PHASES))
    fmt = lambda v: "-" if v is None else f"{v:.4f}"  # noqa: E731
    for lab, ph in rep["phases_before_n"].items():
        after = rep["phases_after_n"][lab]
        lines.append(f"| {lab} | " + " | ".join(f"{fmt(ph[p])} -> {fmt(after[p])}"
                                                 for p in PHASES) + " |")
    lines.append("\n## Candidates (score: projected score test, noise units)\n")
    lines.append("| candidate | score | identifiable |\n|---|---|---|")
    for c in rep["candidates"]:
        lines.append(f"| {c['name']} | {c['score']:.3g} | {'yes' if c['identifiable'] else 'no'} |")
    if rep["indistinguishable"]:
        lines.append("\nIndistinguishable on these data: "
                     + "; ".join(", ".join(g) for g in rep["indistinguishable"]))
    b = rep["best_candidate"]
    if b:
        lines.append(_best_line(b, "the structured excess", f"or leaves an excess "
                                f"{b['excess_z']:.3g} sd of noise's (accept <= 2), residual "
                                f"whiteness {b['whiteness']:.3g} (accept < 4)",
                                "not possible (one run)"))
    lines.append(f"\n{rep['fe_runs']} FE runs, {rep['wall_time_s']:.1f} s.")
    return "\n".join(lines) + "\n"


def _plot(problem, residuals, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(problem.runs), 1, figsize=(8, 2.6 * len(problem.runs)),
                             squeeze=False, sharex=False)
    for k, (r, res) in enumerate(zip(problem.runs, residuals)):
        ax = axes[k, 0]
        cfg = problem.sim.config(r.velocity_m_s, r.iop_pa)
        masks = phase_masks(r, problem.lin.traces[k], cfg.move_s)
        for j, (ph, m) in enumerate(masks.items()):
            if m.any():
                ax.axvspan(r.time_s[m][0], r.time_s[m][-1], color=f"C{j}", alpha=0.12,
                           label=ph)
        ax.plot(r.time_s, res * 1e3, "k-", lw=0.5, alpha=0.6)
        w = 9  # the structure under the noise: a 45 ms moving mean at 200 Hz
        smooth = np.convolve(res, np.ones(w) / w, mode="same")
        ax.plot(r.time_s, smooth * 1e3, "r-", lw=1.2, label="45 ms mean" if k == 0 else None)
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_ylabel("residual (mN)")
        ax.set_title(f"{r.label}: {m_s_to_mm_s(r.velocity_m_s):g} mm/s, "
                     f"{pa_to_mmhg(r.iop_pa):g} mmHg, rms {_rms(res) * 1e3:.2f} mN", fontsize=9)
        if k == 0:
            ax.legend(fontsize=7, ncol=5, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_text(out_dir, problem, result, rep, markdown):
    """report.json, report.md and model.yaml."""
    with open(os.path.join(out_dir, "report.json"), "w") as fh:
        json.dump(rep, fh, indent=2, default=lambda o: None if isinstance(o, float)
                  and not math.isfinite(o) else str(o))
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write(markdown)
    with open(os.path.join(out_dir, "model.yaml"), "w") as fh:
        fh.write(f"# the updated model of the discrepancy workflow: effect {rep['effect']}\n")
        yaml.safe_dump(model_yaml(problem, result), fh, sort_keys=False)


def write(out_dir, problem, result, wall_s):
    """Write the report files into out_dir (claimed by the caller). Returns the JSON dict."""
    rep = build_json(problem, result, wall_s)
    fit, _ = model_values(result)
    _write_text(out_dir, problem, result, rep, _markdown(rep))
    _plot(problem, result["base"].checked["residuals"],
          os.path.join(out_dir, "residuals_before.png"), "residual after the base refit")
    _plot(problem, fit.checked["residuals"], os.path.join(out_dir, "residuals_after.png"),
          f"residual of the final model (effect: {rep['effect']})")
    return rep


# -- reported features ----------------------------------------------------------------------
def _condition_features(problem, values):
    """{'v mm/s, p mmHg': {'plateau_n', 'drop', 'peak_n'}} of the model at values."""
    return {f"{m_s_to_mm_s(v):g} mm/s, {pa_to_mmhg(p):g} mmHg": {k: float(x) for k, x in
                                                                 d.items()}
            for (v, p), d in problem.model_features(values).items()}


def _feature_rms(problem, resid_sigma):
    """{'overall': N, 'per_run': {condition: N}} of the force features' residuals (plateaus and
    peaks, N); each condition of the table plays the part of a run."""
    res = resid_sigma * problem.sd
    force = [i for i, f in enumerate(problem.features) if f.kind.endswith("_n")]
    per = {}
    for i in force:
        f = problem.features[i]
        key = f"{m_s_to_mm_s(f.velocity_m_s):g} mm/s, " + "/".join(
            f"{pa_to_mmhg(p):g}" for p in f.iops_pa) + " mmHg"
        per.setdefault(key, []).append(res[i])
    return {"overall": _rms(res[force]) if force else None,
            "per_run": {k: _rms(v) for k, v in per.items()}}


def _fit_params(fit, problem):
    return {p.name: {"value": float(fit.values[p]), "stderr": float(fit.stderr.get(p, 0.0)),
                     "unit": p.unit} for p in fit.free}


def build_features_json(problem, result, wall_s):
    """report.json of a feature analysis (the keys of :func:`build_json` where they apply)."""
    fit, _ = model_values(result)
    base, best = result["base"], result["best"]
    bf = result["best_fit"]
    rows = []
    for i, f in enumerate(problem.features):
        rows.append({"feature": f.label, "kind": f.kind, "value": f.value, "sd": f.sd,
                     "source": f.source, "before": float(base.predicted[i]),
                     "after": float(fit.predicted[i]),
                     "with_best_candidate": None if bf is None else float(bf.predicted[i]),
                     "residual_before_sigma": float(base.resid[i]),
                     "residual_after_sigma": float(fit.resid[i])})
    return {
        "input": "features",
        "effect": result["effect"],
        "parameters": _fit_params(fit, problem),
        "rms_before_n": _feature_rms(problem, base.resid),
        "rms_after_n": _feature_rms(problem, fit.resid),
        "chi2_before": base.chi2, "dof_before": result["dof_base"],
        "noise_like_before": result["noise_like_base"],
        "chi2_after": fit.chi2,
        "features": rows,
        "candidates": result["screen"],
        "indistinguishable": result["indistinguishable"],
        "refitted": result["refitted"],
        "best_candidate": None if best is None else _best_candidate(result, {
            "parameters": _fit_params(bf, problem),
            "chi2": bf.chi2, "dof": result["dof_best"], "noise_like": result["noise_like_best"],
            "model_features": _condition_features(problem, bf.values)}),
        "model_features_before": _condition_features(problem, base.values),
        "model_features_after": _condition_features(problem, fit.values),
        "reduced_analysis": result["reduced"],
        "fe_runs": problem.sim.runs,
        "wall_time_s": wall_s,
    }


def _features_markdown(rep):
    lines = ["# Discrepancy report (reported features)\n", f"**Effect: `{rep['effect']}`**\n"]
    if rep["reduced_analysis"]:
        lines.append(f"Reduced analysis: {rep['reduced_analysis']}.\n")
    lines.append("| parameter | value | stderr | unit |\n|---|---|---|---|")
    for k, d in rep["parameters"].items():
        lines.append(f"| {k} | {d['value']:.5g} | {d['stderr']:.3g} | {d['unit']} |")
    lines.append("\n| feature | reported | sd | base refit | final | with best candidate |\n"
                 "|---|---|---|---|---|---|")
    for r in rep["features"]:
        wb = "-" if r["with_best_candidate"] is None else f"{r['with_best_candidate']:.4g}"
        lines.append(f"| {r['feature']} | {r['value']:.4g} | {r['sd']:.2g} | "
                     f"{r['before']:.4g} | {r['after']:.4g} | {wb} |")
    lines.append(f"\nchi^2 base refit {rep['chi2_before']:.4g} ({rep['dof_before']} dof) -> "
                 f"final {rep['chi2_after']:.4g}")
    lines.append("\n## Candidates (score: projected score test, noise units)\n")
    lines.append("| candidate | score | identifiable |\n|---|---|---|")
    for c in rep["candidates"]:
        lines.append(f"| {c['name']} | {c['score']:.3g} | {'yes' if c['identifiable'] else 'no'} |")
    if rep["indistinguishable"]:
        lines.append("\nIndistinguishable on these data: "
                     + "; ".join(", ".join(g) for g in rep["indistinguishable"]))
    b = rep["best_candidate"]
    if b:
        fit_txt = ("no test (no dof left)" if b["noise_like"] is None else
                   "noise-like" if b["noise_like"] else "not noise-like")
        lines.append(_best_line(b, "the excess", f"chi^2 {b['chi2']:.4g} on {b['dof']} dof: "
                                f"{fit_txt}", "not possible"))
    lines.append(f"\n{rep['fe_runs']} FE runs, {rep['wall_time_s']:.1f} s.")
    return "\n".join(lines) + "\n"


def _plot_features(rep, path, key, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = [r["feature"] for r in rep["features"]]
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(labels) + 1.5))
    y = np.arange(len(labels))
    ax.barh(y, [r[key] for r in rep["features"]], color="C0")
    ax.axvline(0, color="k", lw=0.6)
    for x in (-1, 1):
        ax.axvline(x, color="grey", lw=0.5, ls="--")
    ax.set_yticks(y, labels, fontsize=7)
    ax.set_xlabel("reported - model (noise units)")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_features(out_dir, problem, result, wall_s):
    """The report files of a feature analysis (feature_fit) into out_dir; the PNGs show each
    feature's residual in noise units. Returns the JSON dict."""
    rep = build_features_json(problem, result, wall_s)
    _write_text(out_dir, problem, result, rep, _features_markdown(rep))
    _plot_features(rep, os.path.join(out_dir, "residuals_before.png"), "residual_before_sigma",
                   "feature residuals after the base refit")
    _plot_features(rep, os.path.join(out_dir, "residuals_after.png"), "residual_after_sigma",
                   f"feature residuals of the final model (effect: {rep['effect']})")
    return rep
