"""validate / calibrate machinery: the table against the paper, outputs, and the fit's recovery
of a known failure stress (on a cheap stand-in model: the FE runs are measured by validate)."""
import json
import math

import numpy as np
import pytest

from corneal_cut_sim import calibration, validation
from corneal_cut_sim.config import calibrated_strengths
from corneal_cut_sim.scenario.insertion import InsertionConfig
from corneal_cut_sim.units import mmhg_to_pa
from deps import require
from figure_helpers import curve_trace


def _curve(peak, plateau, n=500, v=2e-3):
    """A synthetic PQRST curve: a Trace with time, insertion and the axial force."""
    t = np.arange(n) / 200.0
    x = v * t - 0.2e-3
    f = np.interp(x, [0.0, 0.3e-3, 0.35e-3, 1.6e-3, 2.4e-3, 2.6e-3],
                  [0.0, peak, plateau, plateau, 0.2 * plateau, 0.0])
    return curve_trace(t, x, f)


def test_compare_reports_each_feature_against_the_paper():
    results = {(2e-3, mmhg_to_pa(15)): _curve(0.24, 0.211), (2e-3, mmhg_to_pa(18)): _curve(0.30, 0.29),
               (1e-3, mmhg_to_pa(15)): _curve(0.22, 0.19, n=1000, v=1e-3)}
    table, feats = validation.compare(results)
    by = {(r["quantity"], r["condition"]): r for r in table}
    r = by[("cutting force Q..full width", "2 mm/s, 15 mmHg")]
    assert r["paper"] == pytest.approx(0.211) and r["met"] is True
    assert r["simulated"] == pytest.approx(0.211, abs=2e-3)
    r18 = by[("cutting force Q..full width", "2 mm/s, 18 mmHg")]
    assert r18["difference"] == pytest.approx(0.29 - 0.281, abs=3e-3) and r18["met"] is True
    drop = by[("drop P->Q", "2 mm/s, 15 mmHg")]
    assert drop["simulated"] == pytest.approx((0.24 - 0.211) / 0.24, abs=0.01)
    assert drop["paper"] == pytest.approx(0.123)
    ratio = by[("peak ratio 18/15 mmHg", "2 mm/s")]
    assert ratio["simulated"] == pytest.approx(0.30 / 0.24, rel=1e-3)
    assert by[("cutting force increases with IOP", "2 mm/s")]["met"] is True
    # 1 mm/s has no goal on the plateau, the paper value is still shown
    r1 = by[("cutting force Q..full width", "1 mm/s, 15 mmHg")]
    assert r1["tolerance"] is None and r1["paper"] == pytest.approx(0.183)
    assert feats["v2_mm_s_iop15"]["has_pqrst"]


def test_outputs_are_written(tmp_path):
    results = {(2e-3, mmhg_to_pa(15)): _curve(0.24, 0.211)}
    table, feats = validation.compare(results)
    validation.write_outputs(tmp_path, table, feats, "header")
    md = (tmp_path / "validation.md").read_text()
    assert "| cutting force Q..full width | 2 mm/s, 15 mmHg |" in md
    js = json.loads((tmp_path / "validation.json").read_text())
    assert js["table"][0]["quantity"] and "v2_mm_s_iop15" in js["features"]


class StandIn:
    """A cheap stand-in for the fit's runs with known strengths: cutting force F = 1.04 c G_c +
    e(P) (c = t dw/dx; the elastic part e and the slope's 4 % are what the closed form does not
    know), Q = 0.95 F, peak P = Q + 0.04 (A / 0.5 MPa)^0.9 (P / 15 mmHg)^0.5 N."""

    def __init__(self, cfg):
        self.c = calibration.cut_area_rate_m(cfg)
        self.runs = []

    def elastic(self, p):
        return 0.006 + 0.004 * (p / mmhg_to_pa(15.0) - 1.0)

    def excess(self, a, p):
        return 0.04 * (a / 0.5e6) ** 0.9 * (p / mmhg_to_pa(15.0)) ** 0.5

    def __call__(self, base_cfg, v, p, g, a, record=None, progress=False):
        from corneal_cut_sim.sweep.insertion_runs import InsertionResult
        self.runs.append((p, g, a))
        f = 1.04 * self.c * g + self.elastic(p)
        q = 0.95 * f
        peak = q + self.excess(a, p)
        res = InsertionResult(None, float("nan"))
        if record is not None:  # each run sends its (here empty) recording back
            assert record.path is not None  # in this process: the file directly
            open(record.path, "wb").close()
        return ({"cutting_force_n": f, "q_force_n": q, "peak_force_n": peak,
                 "drop_fraction": 1.0 - q / peak}, res)

    def truth(self, conds):
        """(G_c, A) per condition that meet the paper exactly, solved in closed form here."""
        g = np.array([(f - self.elastic(p)) / (1.04 * self.c) for _, p, f in conds])
        q = 0.95 * np.array([f for _, _, f in conds])
        peaks = calibration.peak_targets(q)
        a = np.array([0.5e6 * ((pk - qi) / self.excess(0.5e6, p)) ** (1 / 0.9)
                      for (_, p, _), pk, qi in zip(conds, peaks, q)])
        return g, a


def test_calibrate_recovers_known_strengths(monkeypatch):
    """G_c in closed form (then one secant on the measured slope), A by the secant on log A, and
    the IOP law through the two IOPs: the stand-in's known strengths are recovered, and the
    fitted peaks meet the paper's drop as the mean over 15 and 18 mmHg and its ratio 1.24."""
    from dataclasses import replace
    from corneal_cut_sim.fe.material import CorneaMaterial
    from corneal_cut_sim.scenario.iop_law import material_at_iop
    cfg = replace(InsertionConfig(), material=CorneaMaterial(failure_stress_pa=1e6,
                                                             cutting_toughness_j_m2=150.0))
    model = StandIn(cfg)
    monkeypatch.setattr(calibration, "run_features", model)
    conds = calibration.fit_conditions()
    assert [f for _, _, f in conds] == [0.211, 0.281]
    g_true, a_true = model.truth(conds)
    out = calibration.calibrate(cfg, max_evaluations=8, tol_n=1e-5)
    assert out["converged"]
    assert out["cutting_toughness_j_m2"] == pytest.approx(g_true[0], rel=1e-3)
    assert out["failure_stress_pa"] == pytest.approx(a_true[0], rel=1e-3)
    assert out["iop_reference_pa"] == mmhg_to_pa(15.0)
    k_g = math.log(g_true[1] / g_true[0]) / math.log(1.2)
    k_a = math.log(a_true[1] / a_true[0]) / math.log(1.2)
    assert out["iop_exponent_toughness"] == pytest.approx(k_g, abs=2e-3)
    assert out["iop_exponent_strength"] == pytest.approx(k_a, abs=2e-3)
    # the fitted law gives back the per-IOP strengths
    law = replace(cfg.material, **{k: out[k] for k in (
        "cutting_toughness_j_m2", "failure_stress_pa", "iop_reference_pa",
        "iop_exponent_toughness", "iop_exponent_strength")})
    at18 = material_at_iop(law, conds[1][1])
    assert at18.cutting_toughness_j_m2 == pytest.approx(g_true[1], rel=1e-3)
    assert at18.failure_stress_pa == pytest.approx(a_true[1], rel=1e-3)
    # closed form: start, its solution (off only by the stand-in's 4 % of slope), one secant
    (_, r0), (_, r1) = out["evaluations"][:2]
    assert np.all(np.abs(r1) <= 0.05 * np.abs(r0))
    assert len(out["evaluations"]) <= 3 and len(out["peak_evaluations"]) <= 8
    per = out["per_condition"]
    assert np.mean([r["drop_fraction"] for r in per]) == pytest.approx(0.123, abs=1e-4)
    assert per[1]["peak_force_n"] / per[0]["peak_force_n"] == pytest.approx(1.24, abs=1e-4)
    assert out["rms_error_n"] < 1e-5 and out["rms_peak_error_n"] < 1e-5
    assert len(set(model.runs)) == len(model.runs)  # no run made twice
    # A is fitted after G_c, with G_c fixed at its fit
    first_a = next(i for i, (_, _, a) in enumerate(model.runs) if a != 1e6)
    g_fit = {r["iop_pa"]: r["cutting_toughness_j_m2"] for r in per}
    assert first_a >= 4 and all(g == g_fit[p] for p, g, _ in model.runs[first_a:])


def test_fit_stops_on_a_scattered_response():
    """A response that scatters by +-5 mN about its trend (as the model's peak does with A):
    the fit brackets the root within 1 % and stops, its best point within the scatter."""
    x_true = 0.5e6

    def evaluate(x, k):
        sim = 0.24 * (x / x_true) ** 0.9 + 0.005 * np.sin(2e3 * x / x_true)
        return sim - 0.24, sim

    hist, best, ok = calibration._solve_each(
        evaluate, np.array([0.8e6]), lambda a, r, sim: a * (sim - r) / sim, True, 8,
        1e-4, 0.01)
    assert ok and len(hist) < 8
    assert abs(best[0] / x_true - 1) < 0.05  # the scatter moves the root by up to ~2.3 %
    assert abs(evaluate(best, 0)[0][0]) <= 0.0055


def test_peak_targets_meet_the_papers_statements():
    """The peaks the fit aims at: drop 12.3 % as the mean over 15 and 18 mmHg, ratio 1.24."""
    q = np.array([0.20, 0.27])
    p = calibration.peak_targets(q)
    assert p[1] / p[0] == pytest.approx(1.24, rel=1e-12)
    assert np.mean(1.0 - q / p) == pytest.approx(0.123, rel=1e-12)


def test_puncture_features_take_the_peak_at_the_puncture():
    """A later, deeper wiggle is not taken for P: P is the force at the puncture, Q the least
    force in the 0.3 mm after it, the cutting force the mean from Q to full width."""
    t = np.arange(600) / 200.0
    x = 2e-3 * t - 0.2e-3
    f = np.interp(x, [0.0, 1.0e-3, 1.05e-3, 1.5e-3, 1.55e-3, 1.6e-3, 2.4e-3],
                  [0.0, 0.25, 0.22, 0.22, 0.40, 0.22, 0.0])
    trace = curve_trace(t, x, f)
    i_p = int(np.argmin(np.abs(x - 1.0e-3)))
    got = calibration.puncture_features(trace, float(t[i_p]))
    assert got["peak_force_n"] == pytest.approx(0.25, abs=2e-3)
    assert got["q_force_n"] == pytest.approx(0.22, abs=1e-3)
    assert got["drop_fraction"] == pytest.approx(0.12, abs=0.01)
    sel = (x >= 1.05e-3 - 1e-9) & (x <= 1.6e-3)
    assert got["cutting_force_n"] == pytest.approx(f[sel].mean(), rel=0.02)
    assert math.isnan(calibration.puncture_features(trace, float("nan"))["peak_force_n"])


def test_calibration_file_round_trip(tmp_path):
    res = {"failure_stress_pa": 0.55e6, "cutting_toughness_j_m2": 123.4,
           "iop_reference_pa": mmhg_to_pa(15.0), "iop_exponent_toughness": 1.5,
           "iop_exponent_strength": -0.25, "rms_error_n": 0.001, "rms_peak_error_n": 0.002,
           "conditions": calibration.fit_conditions()}
    path = calibration.write_calibration(res, "realtime", str(tmp_path / "cal.yaml"))
    text = open(path).read()
    assert text.startswith("# Fitted by `corneal-cut-sim calibrate --mesh realtime`")
    assert calibrated_strengths(path) == pytest.approx(
        {"failure_stress_pa": 0.55e6, "cutting_toughness_j_m2": 123.4,
         "iop_reference_pa": mmhg_to_pa(15.0), "iop_exponent_toughness": 1.5,
         "iop_exponent_strength": -0.25})
    assert calibrated_strengths(str(tmp_path / "missing.yaml")) == {}


def test_validate_cli_on_a_short_grid(tmp_path, capsys):
    """The command end to end on two short runs (1.5 mm of travel: the puncture and the window
    after it): files, table, figures."""
    from corneal_cut_sim.cli import main
    cfg = tmp_path / "short.yaml"
    cfg.write_text("travel_m: 1.5e-3\nhold_s: 0.02\n")
    out = tmp_path / "val"
    assert main(["validate", "--config", str(cfg), "--velocities-mm-s", "2",
                 "--iops-mmhg", "15,18", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| cutting force Q..full width | 2 mm/s, 15 mmHg |" in text
    for name in ("validation.md", "validation.json", "validation_insertion.png",
                 "validation_time.png", "run_2mm_s_15mmHg.csv", "run_2mm_s_18mmHg.csv"):
        assert (out / name).stat().st_size > 100, name
    js = json.loads((out / "validation.json").read_text())
    peaks = [r["simulated"] for r in js["table"] if r["quantity"] == "peak P"]
    assert len(peaks) == 2 and all(p > 0.05 for p in peaks)


@pytest.mark.parametrize("args, match", [
    (["--iops-mmhg", "15,abc"], "comma-separated"),
    (["--iops-mmhg", "70"], "bad grid point"),
    (["--velocities-mm-s", "0"], "bad grid point"),
])
def test_validate_bad_input(tmp_path, capsys, args, match):
    from corneal_cut_sim.cli import main
    assert main(["validate", "--out", str(tmp_path / "v"), *args]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "v" / "validation.md").exists()


def test_calibrate_records_one_rerun_file_per_run(monkeypatch, tmp_path):
    """calibrate --rerun: each run the fit makes gets its own recording, named by stage and
    evaluation (stand-in runs)."""
    require("rerun")
    from corneal_cut_sim.recording import RunRecordings
    cfg = InsertionConfig()
    model = StandIn(cfg)
    monkeypatch.setattr(calibration, "run_features", model)
    rec = RunRecordings(str(tmp_path / "cal"))
    out = calibration.calibrate(cfg, max_evaluations=3, recordings=rec)
    rec.finish()  # raises RecordingError if a recording failed
    names = sorted(p.name for p in (tmp_path / "cal").iterdir())
    assert len(names) == len(model.runs) and all(n.endswith(".rrd") for n in names)
    assert sum(n.startswith("A") for n in names) <= 2 * len(out["peak_evaluations"])
    assert "G0_2mm_s_15mmHg.rrd" in names and "G0_2mm_s_18mmHg.rrd" in names
