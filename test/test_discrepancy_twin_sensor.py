"""Twin experiments with the effect in the sensor or nowhere (test/twin_helpers.py): a load
cell lag through the command line (CSVs in, a report folder out) and on one run alone, a slow
drift outside the catalog, and nothing hidden."""
import json

import numpy as np
import pytest
import yaml

from corneal_cut_sim.cli import main
from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy import workflow
from corneal_cut_sim.discrepancy.catalog import candidate
from corneal_cut_sim.scenario.sensor import first_order_lag
from corneal_cut_sim.scenario.trace import Trace, read_csv, write_csv
from twin_helpers import analysed, check_lag_and_rate_not_grouped, \
    check_named_recovered_and_closed, simulator, twin


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    cfg, sim = simulator()
    out = {hidden: analysed(sim, cfg, hidden) for hidden in (None, "drift")}
    # the hidden lag through the command line, sharing the simulator: CSVs in, the folder out
    folder = tmp_path_factory.mktemp("twin_cli")
    runs, truths, true = twin(sim, cfg, "load_cell_lag")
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


def test_hidden_lag_is_named_recovered_and_closes_the_gap(cases):
    """The lag is named; its time constant is within its stderr or 15 % of the truth; the RMS
    gap to the noise-free truth shrinks by at least 50 % from the base refit."""
    check_named_recovered_and_closed(cases["load_cell_lag"], "load_cell_lag")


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


def test_lag_is_not_grouped_with_the_rate_law(cases):
    """With both velocities the screen does not group load_cell_lag and toughness_rate (the
    hidden rate law's side: test_discrepancy_twin.py)."""
    check_lag_and_rate_not_grouped(cases["load_cell_lag"][1])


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
