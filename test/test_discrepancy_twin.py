"""Twin experiments: data made by the model with one effect switched on at a magnitude drawn
from a realistic range, at 1 and 2 mm/s (15 mmHg), with 0.01 N RMS white noise at 200 Hz and a
small random offset per run; the workflow gets them with the effect switched off and its
identity hidden (a load cell lag, a speed law of the toughness, a Prony term, a drift or
nothing). One simulator (its FE runs cached) serves every case; the half realtime
model."""
import json

import numpy as np
import pytest
import yaml

from corneal_cut_sim.cli import main
from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy import workflow
from corneal_cut_sim.discrepancy.catalog import candidate
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.twin import twin_runs
from corneal_cut_sim.scenario.sensor import first_order_lag
from corneal_cut_sim.scenario.trace import Trace, read_csv, write_csv


def _rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def _twin(sim, cfg, rng, hidden):
    return twin_runs(sim, cfg.iop_pa, rng, hidden)


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    cfg = build_config(overrides={"mesh": "realtime", "half": True})
    sim = Simulator(cfg)
    out = {}
    for k, hidden in enumerate(("toughness_rate", None, "drift", "viscoelastic")):
        runs, truths, true = _twin(sim, cfg, np.random.default_rng(101 + k), hidden)
        problem, result = workflow.analyse(runs, cfg, sim=sim)
        out[hidden] = (problem, result, truths, true)
    # the hidden lag through the command line, sharing the simulator: CSVs in, the folder out
    folder = tmp_path_factory.mktemp("twin_cli")
    runs, truths, true = _twin(sim, cfg, np.random.default_rng(100), "load_cell_lag")
    args = []
    for r in runs:
        tr = Trace.zeros(len(r.time_s)).to_columns()
        tr[:, 0], tr[:, 1], tr[:, 8] = r.time_s, r.insertion_m, r.force_n
        write_csv(folder / f"{r.label}.csv", Trace.from_columns(tr))
        args += ["--run", f"{folder / r.label}.csv:{r.velocity_m_s * 1e3:g}:15"]
    seen = []

    def analyse(*a, **kw):
        seen.append(real_analyse(*a, **kw))
        return seen[-1]
    real_analyse = workflow.analyse
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workflow, "Simulator", lambda _cfg, progress=None, executor=None: sim)
        mp.setattr(workflow, "analyse", analyse)
        code = main(["discrepancy", *args, "--out", str(folder / "out")])
    out["load_cell_lag"] = (*seen[0], truths, true)
    out["single"] = workflow.analyse([runs[1]], cfg, sim=sim)
    out["cli"] = (code, folder / "out", true, sim)
    return out


@pytest.mark.parametrize("hidden", ["load_cell_lag", "toughness_rate", "viscoelastic"])
def test_hidden_effect_is_named_recovered_and_closes_the_gap(cases, hidden):
    """The right effect is named; its parameter is within its stderr or 15 % of the truth; the
    RMS gap to the noise-free truth shrinks by at least 50 % from the base refit."""
    problem, result, truths, true = cases[hidden]
    assert result["effect"] == hidden
    p = candidate(hidden).param
    got, sd = result["best_fit"].values[p], result["best_fit"].stderr[p]
    gap_before = _rms(np.concatenate([pr - t for pr, t in
                                      zip(result["base"].checked["predictions"], truths)]))
    gap_after = _rms(np.concatenate([pr - t for pr, t in
                                     zip(result["best_fit"].checked["predictions"], truths)]))
    print(f"{hidden}: true {true:.4g}, fitted {got:.4g} +- {sd:.2g}; gap {gap_before:.4g} -> "
          f"{gap_after:.4g} N; dBIC {result['dbic']:.1f}, whiteness "
          f"{result['whiteness_base']:.3g} -> {result['whiteness_best']:.3g}")
    assert abs(got - true) <= max(sd, 0.15 * abs(true))
    assert gap_after <= 0.5 * gap_before
    assert result["held_out"]["improves"]


def test_null_case_names_no_effect(cases):
    problem, result, truths, _ = cases[None]
    print(f"null: best {result['best'].name}, dBIC {result['dbic']:.1f}, chi2/N "
          f"{result['chi2_per_sample_base']:.3f}")
    assert result["effect"] == "none"
    assert result["dbic"] < 10.0


def test_slow_drift_is_not_misnamed(cases):
    """A drift of the sensor (outside the catalog) is not named as a catalog effect."""
    _, result, _, true = cases["drift"]
    print(f"drift {true:.3g} N/s: effect {result['effect']}, best {result['best'].name}, "
          f"dBIC {result['dbic']:.1f}, explained {result['explained']:.2f}, whiteness "
          f"{result['whiteness_base']:.3g} -> {result['whiteness_best']:.3g}")
    assert result["effect"] in ("none", "unexplained")


def test_lag_and_rate_signatures_are_told_apart(cases):
    """With both velocities the screen does not group load_cell_lag and toughness_rate."""
    for hidden in ("load_cell_lag", "toughness_rate"):
        groups = cases[hidden][1]["indistinguishable"]
        assert not any({"load_cell_lag", "toughness_rate"} <= set(g) for g in groups)


def test_viscoelastic_and_rate_law_are_told_apart(cases):
    """With both velocities, a hidden Prony term (loading stiffness) and a hidden speed law of
    the toughness (plateau and drop) are each named right: not the other, not grouped with it,
    and the other scores lower on the screen."""
    pair = {"viscoelastic", "toughness_rate"}
    for hidden in pair:
        result = cases[hidden][1]
        other = (pair - {hidden}).pop()
        scores = {d["name"]: abs(d["score"]) for d in result["screen"]}
        print(f"hidden {hidden}: named {result['effect']}, |z| {scores[hidden]:.1f} against "
              f"{other} {scores[other]:.1f}; groups {result['indistinguishable']}")
        assert result["effect"] == hidden
        assert scores[hidden] > scores[other]
        assert not any(pair <= set(g) for g in result["indistinguishable"])


def test_cli_writes_the_report_and_a_model_that_simulate_runs(cases, tmp_path):
    """The command on the twin CSVs: exit 0; report.json with the effect, parameters, RMS
    before / after overall and per run, candidates and groups; both PNGs; model.yaml that
    `simulate --config` runs, whose curve is the final model's prediction (less the offset)."""
    code, out, true, sim = cases["cli"]
    assert code == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["effect"] == "load_cell_lag"
    tau = rep["parameters"]["load_cell_tau_s"]
    assert abs(tau["value"] - true) <= max(tau["stderr"], 0.15 * true)
    assert set(rep["rms_before_n"]["per_run"]) == {"v1mm_s", "v2mm_s"}
    assert rep["rms_after_n"]["overall"] < rep["rms_before_n"]["overall"]
    assert {c["name"] for c in rep["candidates"]} == {"load_cell_lag", "toughness_rate",
                                                     "friction", "iop_sensitivity",
                                                     "viscoelastic"}
    assert isinstance(rep["indistinguishable"], list)
    for name in ("report.md", "residuals_before.png", "residuals_after.png"):
        assert (out / name).stat().st_size > 0
    model = yaml.safe_load((out / "model.yaml").read_text())
    assert model["load_cell_tau_s"] == pytest.approx(tau["value"])
    csv = tmp_path / "sim.csv"
    assert main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--config",
                 str(out / "model.yaml"), "--out", str(csv)]) == 0
    f_sim = read_csv(csv).axial_force_n
    cfg = build_config(out / "model.yaml")
    ideal = sim.trace(2e-3, cfg.iop_pa, {"material.cutting_toughness_j_m2":
                                         cfg.material.cutting_toughness_j_m2,
                                         "material.failure_stress_pa":
                                         cfg.material.failure_stress_pa})
    np.testing.assert_allclose(f_sim, first_order_lag(ideal.time_s, ideal.axial_force_n,
                                                      cfg.load_cell_tau_s), atol=2e-9)



def test_single_run_is_a_worded_reduced_analysis(cases):
    """One run (the 2 mm/s one of the hidden lag): no held-out check, and the result says so;
    the lag is still named (on dBIC, explained fraction and whiteness), within 15 %."""
    _problem, result = cases["single"]
    assert result["held_out"] is None
    assert "no held-out check" in result["reduced"]
    tau = result["best_fit"].values[candidate("load_cell_lag").param]
    true = cases["load_cell_lag"][3]
    print(f"single run: effect {result['effect']}, tau {tau:.4g} (true {true:.4g}), dBIC "
          f"{result['dbic']:.1f}")
    assert result["effect"] == "load_cell_lag"
    assert abs(tau - true) <= 0.15 * true
