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


def test_calibrate_recovers_known_strengths(monkeypatch):
    """Stand-in model: peak = k_a A^0.8 and cutting force = k s^0.9, with k_a and k chosen so
    that A* = 0.6 MPa and G_c* = 170 J/m^2 fit the implied peaks and the paper's 2 mm/s forces;
    the two secants must find them from 1 MPa and 150 J/m^2 starts in a few evaluations each, A first."""
    conds, peaks = calibration.fit_conditions(), calibration.implied_peaks()
    target = np.array([f for _, _, f in conds])
    target_p = np.array([f for _, _, f in peaks])
    np.testing.assert_allclose(target_p, target / (1 - 0.123))
    a_true, s_true = 0.6e6, 170.0
    k_a, k = target_p.mean() / a_true ** 0.8, target.mean() / s_true ** 0.9
    calls, order = [], []

    def fake_peak(base_cfg, a, conditions, progress=None, on_sample_factory=None):
        order.append("A")
        return k_a * a ** 0.8 * target_p / target_p.mean() - target_p

    def fake(base_cfg, a, conditions, progress=None, on_sample_factory=None):
        order.append("s")
        calls.append(a)
        assert base_cfg.material.failure_stress_pa == pytest.approx(a_true, rel=5e-3)
        return k * a ** 0.9 * target / target.mean() - target

    monkeypatch.setattr(calibration, "peak_residuals", fake_peak)
    monkeypatch.setattr(calibration, "plateau_residuals", fake)
    from dataclasses import replace
    from corneal_cut_sim.fe.material import CorneaMaterial
    cfg = replace(InsertionConfig(), material=CorneaMaterial(failure_stress_pa=1e6,
                                                             cutting_toughness_j_m2=150.0))
    out = calibration.calibrate(cfg, max_evaluations=6)
    assert out["failure_stress_pa"] == pytest.approx(a_true, rel=5e-3)
    assert out["cutting_toughness_j_m2"] == pytest.approx(s_true, rel=5e-3)
    assert len(calls) <= 6 and len(set(calls)) == len(calls)  # no repeated evaluation
    assert out["rms_error_n"] < 1e-3 and out["rms_peak_error_n"] < 1e-3
    assert order == sorted(order)  # every A evaluation before the first G_c one


def test_calibration_file_round_trip(tmp_path):
    res = {"failure_stress_pa": 0.55e6, "cutting_toughness_j_m2": 123.4, "rms_error_n": 0.001,
           "rms_peak_error_n": 0.002, "evaluations": [(1e6, [0.0])],
           "peak_evaluations": [(1e6, [0.0])], "conditions": calibration.fit_conditions()}
    path = calibration.write_calibration(res, "realtime", str(tmp_path / "cal.yaml"))
    text = open(path).read()
    assert text.startswith("# Fitted by `corneal-cut-sim calibrate --mesh realtime`")
    assert calibrated_strengths(path) == pytest.approx(
        {"failure_stress_pa": 0.55e6, "cutting_toughness_j_m2": 123.4})
    assert calibrated_strengths(str(tmp_path / "missing.yaml")) == {}


def test_validate_cli_on_a_short_grid(tmp_path, capsys):
    """The command end to end on two short runs (1.2 mm of travel, past the puncture): files,
    table, figures."""
    from corneal_cut_sim.cli import main
    cfg = tmp_path / "short.yaml"
    cfg.write_text("travel_m: 1.2e-3\nhold_s: 0.02\n")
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
    """calibrate --rerun: each evaluation's runs get their own recording (stand-in runs)."""
    require("rerun")
    from corneal_cut_sim.recording import RunRecordings
    conds = calibration.fit_conditions()
    target = np.array([f for _, _, f in conds])

    def fake(base_cfg, a, conditions, progress=None, on_sample_factory=None):
        for v, p, _ in conditions:  # each run opens its recording
            assert callable(on_sample_factory(v, p))
        return a / 2e6 * target - target

    monkeypatch.setattr(calibration, "plateau_residuals", fake)
    monkeypatch.setattr(calibration, "peak_residuals", fake)
    rec = RunRecordings(str(tmp_path / "cal"))
    out = calibration.calibrate(InsertionConfig(), max_evaluations=3, recordings=rec)
    rec.finish()  # raises RecordingError if a recording failed
    names = sorted(p.name for p in (tmp_path / "cal").iterdir())
    assert len(names) == 2 * (len(out["evaluations"]) + len(out["peak_evaluations"]))
    assert sum(n.startswith("evalA") for n in names) == 2 * len(out["peak_evaluations"])
    assert names[0].startswith("eval0_2mm_s_15mmHg") and all(n.endswith(".rrd") for n in names)
