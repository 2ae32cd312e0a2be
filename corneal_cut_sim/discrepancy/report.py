"""The output folder: report.md, report.json, residual PNGs before and after, model.yaml."""
import json
import math
import os

import numpy as np
import yaml

from corneal_cut_sim.discrepancy.catalog import BASE, NONE, UNEXPLAINED, overrides_for
from corneal_cut_sim.discrepancy.residuals import PHASES, phase_masks
from corneal_cut_sim.units import condition_label, m_s_to_mm_s, pa_to_mmhg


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
        "best_candidate": None if best is None else {
            "name": best.name, "value": result["best_fit"].values[best.param],
            "stderr": result["best_fit"].stderr[best.param], "unit": best.param.unit,
            "delta_bic": result["dbic"], "explained_fraction": result["explained"],
            "whiteness": result["whiteness_best"],
            "held_out": result["held_out"],
            "rms_n": _rms_block(problem, result["best_fit"].checked["residuals"])},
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
    lines = [f"# Discrepancy report\n", f"**Effect: `{rep['effect']}`**\n"]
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
        ho = b["held_out"]
        lines.append(f"\nBest candidate `{b['name']}` = {b['value']:.4g} ± {b['stderr']:.2g} "
                     f"{b['unit']}: dBIC {b['delta_bic']:.4g} (accept > 10), explains "
                     f"{b['explained_fraction'] * 100:.0f} % of the structured excess "
                     f"(accept >= 50 %), residual whiteness {b['whiteness']:.3g} (accept < 4), "
                     f"held-out: "
                     + ("not possible (one run)" if ho is None else
                        ("improves" if ho["improves"] else "does not improve")))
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


def write(out_dir, problem, result, wall_s):
    """Write the report files into out_dir (claimed by the caller). Returns the JSON dict."""
    rep = build_json(problem, result, wall_s)
    fit, _ = model_values(result)
    with open(os.path.join(out_dir, "report.json"), "w") as fh:
        json.dump(rep, fh, indent=2, default=lambda o: None if isinstance(o, float)
                  and not math.isfinite(o) else str(o))
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write(_markdown(rep))
    with open(os.path.join(out_dir, "model.yaml"), "w") as fh:
        fh.write(f"# the updated model of the discrepancy workflow: effect {rep['effect']}\n")
        yaml.safe_dump(model_yaml(problem, result), fh, sort_keys=False)
    _plot(problem, result["base"].checked["residuals"],
          os.path.join(out_dir, "residuals_before.png"), "residual after the base refit")
    _plot(problem, fit.checked["residuals"], os.path.join(out_dir, "residuals_after.png"),
          f"residual of the final model (effect: {rep['effect']})")
    return rep
