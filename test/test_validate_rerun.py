"""`validate --rerun`: one recording per run of the grid (a tiny grid: one short run), read back
with RrdReader against the run's CSV; rerun missing stops validate before any run."""

import pytest

from corneal_cut_sim.cli import main
from corneal_cut_sim.scenario.trace import read_csv
from deps import require
from rrd_helpers import RUN_ENTITIES, assert_entities, assert_force_matches_trace

TINY = "travel_m: 0.3e-3\nhold_s: 0.02\n"
GRID = ["--velocities-mm-s", "2", "--iops-mmhg", "15"]


@pytest.mark.parametrize("workers", ["1", "2"])
def test_validate_records_each_run(tmp_path, capsys, workers):
    """In this process the run writes its recording itself; from a worker process it comes
    back as bytes and this process writes it: the same file either way."""
    require("rerun")
    from corneal_cut_sim.recording import read_rrd
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out, rrd_dir = tmp_path / "val", tmp_path / "rec"
    assert main(["validate", "--config", str(cfg), *GRID, "--out", str(out),
                 "--rerun", str(rrd_dir), "--workers", workers]) == 0
    assert "wrote " + str(rrd_dir / "run_2mm_s_15mmHg.rrd") in capsys.readouterr().out
    trace = read_csv(out / "run_2mm_s_15mmHg.csv")
    rrd = read_rrd(rrd_dir / "run_2mm_s_15mmHg.rrd")
    assert_entities(rrd, RUN_ENTITIES)
    assert_force_matches_trace(rrd, trace, force_atol=1e-9)
    assert sorted(p.name for p in rrd_dir.iterdir()) == ["run_2mm_s_15mmHg.rrd"]  # no scratch
    assert "15 mmHg" in " ".join(map(str, rrd["eye/iop"]["static"].get("TextDocument:text", [])
                                     + rrd["legend/stress_scale"]["static"]
                                     .get("TextDocument:text", [])))


def test_validate_without_rerun_stops_first(tmp_path, monkeypatch, capsys):
    from corneal_cut_sim import recording

    def missing():
        raise recording.RerunUnavailable("rerun recording needs rerun-sdk >= 0.41")
    monkeypatch.setattr(recording, "import_rerun", missing)
    out = tmp_path / "val"
    assert main(["validate", *GRID, "--out", str(out), "--rerun", str(tmp_path / "r.rrd")]) == 2
    assert "rerun-sdk" in capsys.readouterr().err
    assert not (out / "validation.md").exists()
