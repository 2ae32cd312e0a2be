"""The discrepancy workflow on reported features: the feature table (CSV, YAML) and its bad
input, the paper's numbers (--paper), curves and features refused together, and the nonlinear
feature fit end to end. The fit's logic runs on a stand-in of the FE simulator (a PQRST curve
in closed form from the run's resolved G_c, A and friction, the same laws of the toughness
applied), so that each case costs seconds; the real FE on the paper's numbers is what
docs/discrepancy.md reports."""
import json
import math

import numpy as np
import pytest
import yaml

from corneal_cut_sim.cli import main
from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy import workflow
from corneal_cut_sim.discrepancy.catalog import NAMES, candidate
from corneal_cut_sim.discrepancy.errors import DiscrepancyInputError
from corneal_cut_sim.discrepancy.feature_fit import FeatureProblem
from corneal_cut_sim.discrepancy.inputs import (PAPER_REPEATABILITY_N, Feature, check_features,
                                                paper_features, read_feature_table)
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.paper import load_paper_targets
from corneal_cut_sim.scenario.iop_law import material_at_iop
from corneal_cut_sim.scenario.rate_law import material_at_speed
from corneal_cut_sim.scenario.trace import Trace
from corneal_cut_sim.units import mmhg_to_pa

HEADER = "velocity_mm_s,iop_mmhg,plateau_n,plateau_sd_n,drop,drop_sd,peak_n,peak_sd_n"


class StandIn:
    """A residuals.Simulator stand-in: run(v, p, overrides) -> (trace, puncture time) of a
    closed-form PQRST curve: a quadratic rise to the peak P = 0.3 N (A / 72 MPa)^0.7 at 0.6 mm,
    the plateau G_c t dw/dx (1 + mu) from Q on, a linear fall after full width. Counts runs."""

    def __init__(self, cfg):
        self.real = Simulator(cfg)
        self.runs = 0
        self.cache = {}

    def prefetch(self, requests):
        """Nothing to make ahead: a closed-form curve is made when asked for."""

    def run(self, velocity_m_s, iop_pa, overrides=None):
        cfg = self.real.config(velocity_m_s, iop_pa, overrides)
        mat = material_at_speed(material_at_iop(cfg.material, iop_pa), velocity_m_s)
        key = (velocity_m_s, iop_pa, mat.cutting_toughness_j_m2, mat.failure_stress_pa,
               cfg.friction)
        if key not in self.cache:
            self.runs += 1
            self.cache[key] = self._curve(cfg, mat, velocity_m_s)
        return self.cache[key]

    @staticmethod
    def _curve(cfg, mat, v):
        t = np.arange(int(round(cfg.move_s * cfg.sample_rate_hz)) + 1) / cfg.sample_rate_hz
        x = v * t - cfg.approach_m
        xp, width = 0.6e-3, cfg.keratome.full_width_at_m
        peak = 0.3 * (mat.failure_stress_pa / 72e6) ** 0.7
        plateau = (mat.cutting_toughness_j_m2 * cfg.geometry.thickness_m * 2.0
                   * (1.0 + cfg.friction))
        f = np.where(x < 0, 0.0, peak * (np.clip(x, 0, None) / xp) ** 2)
        f = np.where(x > xp, plateau, f)
        f = np.where(x > width, plateau * np.clip(1 - (x - width) / 0.7e-3, 0, None), f)
        cols = Trace.zeros(len(t)).to_columns()
        cols[:, 0], cols[:, 1], cols[:, 8] = t, x, f
        return Trace.from_columns(cols), float(t[np.searchsorted(x, xp)])


@pytest.fixture(scope="module")
def cfg():
    return build_config(overrides={"mesh": "realtime"})


def _write(path, rows):
    path.write_text(HEADER + "\n" + "\n".join(rows) + "\n")
    return path


def test_csv_and_yaml_tables_are_read_in_si(tmp_path):
    rows = ["1,15,0.18,0.01,0.19,0.03,,", "2,18,0.28,0.01,,,0.33,0.012"]
    got = read_feature_table(_write(tmp_path / "t.csv", rows))
    assert [f.kind for f in got] == ["plateau_n", "drop", "plateau_n", "peak_n"]
    assert got[0].velocity_m_s == pytest.approx(1e-3)
    assert got[0].iops_pa == pytest.approx((mmhg_to_pa(15.0),))
    assert got[3].value == 0.33 and got[3].sd == 0.012
    (tmp_path / "t.yaml").write_text(yaml.safe_dump({"features": [
        {"velocity_mm_s": 1, "iop_mmhg": 15, "plateau_n": 0.18, "plateau_sd_n": 0.01,
         "drop": 0.19, "drop_sd": 0.03},
        {"velocity_mm_s": 2, "iop_mmhg": 18, "plateau_n": 0.28, "plateau_sd_n": 0.01,
         "peak_n": 0.33, "peak_sd_n": 0.012}]}))
    assert read_feature_table(tmp_path / "t.yaml") == [
        Feature(f.kind, f.velocity_m_s, f.iops_pa, f.value, f.sd, str(tmp_path / "t.yaml"))
        for f in got]


@pytest.mark.parametrize("rows, message", [
    (["1,15,nan,0.01,,,,"], "row 1: plateau_n is 'nan'"),
    (["1,15,0.18,,,,,"], "row 1: plateau_n needs its value and an uncertainty plateau_sd_n"),
    (["1,15,0.18,0,,,,"], "uncertainty plateau_sd_n > 0"),
    (["1,15,,,,,,"], "row 1: no feature reported"),
    (["1,15,abc,0.01,,,,"], "plateau_n must be a number"),
    (["1,15,0.18,0.01,,"], "row 1: 6 fields, the header has 8"),
])
def test_bad_table_rows_are_refused_by_row_and_field(tmp_path, rows, message):
    with pytest.raises(DiscrepancyInputError, match=message.replace("(", r"\(")):
        read_feature_table(_write(tmp_path / "t.csv", rows))


def test_table_without_a_condition_column_or_with_an_unknown_one_is_refused(tmp_path):
    (tmp_path / "a.csv").write_text("velocity_mm_s,plateau_n,plateau_sd_n\n1,0.2,0.01\n")
    with pytest.raises(DiscrepancyInputError, match=r"missing column\(s\) \['iop_mmhg'\]"):
        read_feature_table(tmp_path / "a.csv")
    (tmp_path / "b.yaml").write_text(yaml.safe_dump([{"velocity_mm_s": 1, "iop_mmhg": 15,
                                                      "plateau": 0.2}]))
    with pytest.raises(DiscrepancyInputError, match=r"unknown column\(s\) \['plateau'\]"):
        read_feature_table(tmp_path / "b.yaml")
    (tmp_path / "c.txt").write_text("x")
    with pytest.raises(DiscrepancyInputError, match="expected a .csv or .yaml"):
        read_feature_table(tmp_path / "c.txt")


def test_feature_outside_the_model_range_is_refused(tmp_path):
    got = read_feature_table(_write(tmp_path / "t.csv", ["8,15,0.2,0.01,,,,"]))
    with pytest.raises(DiscrepancyInputError, match="8 mm/s is outside the model's range"):
        check_features(got)


def test_too_few_features_for_the_base_refit_are_refused(cfg, tmp_path):
    got = read_feature_table(_write(tmp_path / "t.csv", ["2,15,0.2,0.01,0.1,0.02,0.3,0.01"]))
    with pytest.raises(DiscrepancyInputError, match="3 feature.*needs more than 3"):
        FeatureProblem(got, StandIn(cfg), cfg)


def test_paper_features_are_the_stated_numbers_with_the_repeatability():
    """Every stated cutting force is a plateau feature, each velocity's drop the mean over its
    stated IOPs, plus the 2 mm/s peak ratio; a force's noise is the RMS of the four eyes'
    repeatability."""
    t = load_paper_targets()
    got = paper_features(t)
    plateaus = {(f.velocity_m_s, f.iops_pa[0]): f.value for f in got if f.kind == "plateau_n"}
    assert plateaus == pytest.approx(t["cutting_force_n"])
    drops = {f.velocity_m_s: f.value for f in got if f.kind == "drop"}
    assert drops == pytest.approx(t["drop_fraction"])
    assert [f.value for f in got if f.kind == "peak_ratio"] == [
        t["peak_ratio_18_over_15_at_2mm_s"]]
    sd = math.sqrt(np.mean(np.square(PAPER_REPEATABILITY_N)))
    assert all(f.sd == pytest.approx(sd) for f in got if f.kind == "plateau_n")
    assert all(0 < f.sd < 0.1 for f in got if f.kind != "plateau_n")


def test_curves_and_features_together_are_refused(tmp_path, capsys):
    run = tmp_path / "r.csv"
    t = np.arange(50) * 0.005
    run.write_text("time_s,insertion_m,axial_force_n\n" + "\n".join(
        f"{a:.4f},{a * 2e-3:.6e},0.1" for a in t) + "\n")
    code = main(["discrepancy", "--run", f"{run}:2:15", "--paper", "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "not analysed together" in err[0]
    assert not (tmp_path / "out").exists()
    assert main(["discrepancy", "--out", str(tmp_path / "out")]) == 2
    assert "nothing to analyse" in capsys.readouterr().err


def _table(problem, values, sd_force=2e-3, sd_drop=5e-3):
    """Features at every condition of problem (plateau, drop, peak) made by the model at
    values."""
    per = problem.model_features(values)
    out = []
    for (v, p), d in sorted(per.items()):
        out += [Feature("plateau_n", v, (p,), d["plateau_n"], sd_force, "twin"),
                Feature("drop", v, (p,), d["drop"], sd_drop, "twin"),
                Feature("peak_n", v, (p,), d["peak_n"], sd_force, "twin")]
    return out


def _grid(cfg):
    return [Feature("plateau_n", v, (mmhg_to_pa(p),), 0.2, 0.01, "grid")
            for v in (1e-3, 2e-3) for p in (15.0, 18.0)]


@pytest.mark.parametrize("hidden, value", [("toughness_rate", 0.15), (None, None)])
def test_hidden_speed_law_in_features_is_named_and_recovered(cfg, hidden, value):
    """Features made with a hidden speed law (m = 0.15) at 1 and 2 mm/s x 15, 18 mmHg: the
    feature fit names toughness_rate and recovers m within its stderr or 15 %; with nothing
    hidden it names none."""
    sim = StandIn(cfg)
    shape = FeatureProblem(_grid(cfg), sim, cfg)
    truth = {} if hidden is None else {candidate(hidden).param: value}
    problem, result = workflow.analyse_features(_table(shape, truth), cfg, sim=sim)
    if hidden is None:
        assert result["effect"] == "none"
        return
    assert result["effect"] == hidden
    p = candidate(hidden).param
    got, sd = result["best_fit"].values[p], result["best_fit"].stderr[p]
    assert abs(got - value) <= max(sd, 0.15 * value)
    assert result["held_out"]["improves"]
    assert result["best_fit"].chi2 < result["base"].chi2


def test_one_condition_is_a_worded_reduced_analysis(cfg):
    """Features at one velocity and IOP: no held-out check, said in the result."""
    sim = StandIn(cfg)
    one = [Feature("plateau_n", 2e-3, (mmhg_to_pa(15.0),), 0.2, 0.01, "one")]
    shape = FeatureProblem(one * 4, sim, cfg)
    table = _table(shape, {candidate("friction").param: 0.2})
    table.append(Feature("plateau_n", 2e-3, (mmhg_to_pa(15.0),), table[0].value, 0.002, "one"))
    _problem, result = workflow.analyse_features(table, cfg, sim=sim)
    assert result["held_out"] is None
    assert "no held-out check" in result["reduced"]


def test_paper_runs_end_to_end_and_writes_the_report(cfg, tmp_path, monkeypatch, capsys):
    """`discrepancy --paper` (on the stand-in simulator): exit 0; report.json with the effect
    (a catalog name, none or unexplained), parameters {value, stderr}, rms before / after
    overall and per condition, every candidate with its score, the indistinguishable groups
    and the model's features before and after; both PNGs; a model.yaml the config reads, with
    the fitted G_c."""
    sims = []

    def stand_in(c, progress=None, executor=None):
        sims.append(StandIn(c))
        return sims[-1]

    monkeypatch.setattr(workflow, "Simulator", stand_in)
    out = tmp_path / "out"
    assert main(["discrepancy", "--paper", "--out", str(out)]) == 0
    assert "effect:" in capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    assert rep["effect"] in (*NAMES, "none", "unexplained")
    assert {"cutting_toughness_j_m2", "failure_stress_pa", "offset_n"} <= set(rep["parameters"])
    if rep["effect"] in NAMES:
        assert candidate(rep["effect"]).param.name in rep["parameters"]
    for d in rep["parameters"].values():
        assert math.isfinite(d["value"]) and d["stderr"] >= 0
    for key in ("rms_before_n", "rms_after_n"):
        assert rep[key]["overall"] >= 0 and len(rep[key]["per_run"]) == 4
    assert {c["name"] for c in rep["candidates"]} == set(NAMES)
    assert all(math.isfinite(c["score"]) for c in rep["candidates"])
    assert isinstance(rep["indistinguishable"], list)
    assert len(rep["features"]) == len(paper_features())
    assert set(rep["model_features_after"]) == {"1 mm/s, 15 mmHg", "1 mm/s, 18 mmHg",
                                                "2 mm/s, 15 mmHg", "2 mm/s, 18 mmHg"}
    assert rep["fe_runs"] == sims[0].runs > 0
    for name in ("report.md", "residuals_before.png", "residuals_after.png"):
        assert (out / name).stat().st_size > 0
    model = build_config(out / "model.yaml")
    assert model.material.cutting_toughness_j_m2 == pytest.approx(
        rep["parameters"]["cutting_toughness_j_m2"]["value"])


def test_model_yaml_of_a_named_speed_law_is_the_node_scenario(cfg, tmp_path, monkeypatch):
    """The model.yaml of a named toughness_rate, given to the node as scenario_file: the node's
    scenario holds the fitted G_c, A and m, the node's own physics parameters (IOP) over it,
    the whole eye; its session applies G_c (v / v0)^m at the scenario's velocity_m_s. A missing
    file is a ConfigError naming it."""
    from corneal_cut_sim.errors import ConfigError
    from corneal_cut_sim.node import session_config
    sim = StandIn(cfg)
    monkeypatch.setattr(workflow, "Simulator", lambda c, progress=None, executor=None: sim)
    shape = FeatureProblem(_grid(cfg), sim, cfg)
    table = _table(shape, {candidate("toughness_rate").param: 0.15})
    out = tmp_path / "out"
    out.mkdir()
    rep = workflow.features_to_folder(table, cfg, out)
    assert rep["effect"] == "toughness_rate"
    node_cfg = session_config({"scenario_file": str(out / "model.yaml"), "iop_mmhg": 18.0})
    assert node_cfg.material.toughness_rate_exponent == pytest.approx(
        rep["parameters"]["toughness_rate_exponent"]["value"])
    assert node_cfg.material.cutting_toughness_j_m2 == pytest.approx(
        rep["parameters"]["cutting_toughness_j_m2"]["value"])
    assert node_cfg.iop_pa == pytest.approx(mmhg_to_pa(18.0)) and node_cfg.half is False
    at_v = material_at_speed(node_cfg.material, 1e-3)
    assert at_v.cutting_toughness_j_m2 == pytest.approx(
        node_cfg.material.cutting_toughness_j_m2 * 0.5 ** node_cfg.material.toughness_rate_exponent)
    with pytest.raises(ConfigError, match="nope.yaml"):
        session_config({"scenario_file": str(tmp_path / "nope.yaml")})
