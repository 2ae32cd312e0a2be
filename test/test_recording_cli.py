"""`simulate --rerun` on a tiny real run: the recording read back against the CSV and the model;
an unwritable recording path keeps the CSV and the plot; without rerun, simulate still works."""
import numpy as np
import pytest

from corneal_cut_sim import colour_scale
from corneal_cut_sim.cli import main
from corneal_cut_sim.scenario.trace import CSV_HEADER, read_csv
from deps import require

rerun = require("rerun")
from corneal_cut_sim.recording import read_rrd  # noqa: E402
from rrd_helpers import RUN_ENTITIES, assert_entities  # noqa: E402

TINY = "half: true\ntravel_m: 0.3e-3\nhold_s: 0.02\n"
SHORTEST = "half: true\napproach_m: 0.05e-3\ntravel_m: 0.05e-3\nhold_s: 0.005\n"
ARGS = ["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    (d / "tiny.yaml").write_text(TINY)
    assert main(ARGS + ["--config", str(d / "tiny.yaml"), "--out", str(d / "run.csv"),
                        "--rerun", str(d / "run.rrd"), "--rerun-mesh-hz", "50"]) == 0
    return read_csv(d / "run.csv"), read_rrd(d / "run.rrd"), d


def test_entity_paths(recorded):
    _, rrd, _ = recorded
    assert_entities(rrd, RUN_ENTITIES)


def test_force_samples_match_the_csv(recorded):
    trace, rrd, _ = recorded
    f = rrd["force/simulated"]
    assert len(f["sim_time_s"]) == len(trace)
    np.testing.assert_allclose(f["sim_time_s"], trace.time_s, atol=1e-9)
    np.testing.assert_allclose(np.concatenate(f["Scalars:scalars"]), trace.axial_force_n,
                               rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.concatenate(rrd["cut/deleted_elements"]["Scalars:scalars"]),
                               trace.deleted_elements)
    wf = np.array(rrd["wrench/force"]["Scalars:scalars"])
    np.testing.assert_allclose(wf, trace.force_n, rtol=1e-6, atol=1e-9)


def test_mesh_matches_the_model(recorded):
    trace, rrd, _ = recorded
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.scenario.eye_mesh import eye_mesh
    cfg = load_insertion_config(None, half=True)
    mesh = eye_mesh(cfg.geometry, cfg.mesh, half=True)
    n_surface = len(np.unique(mesh.facet_nodes("anterior")))
    surf = rrd["eye/surface"]
    assert all(len(p) == n_surface for p in surf["Mesh3D:vertex_positions"])
    tris = [t for t in surf["Mesh3D:triangle_indices"] if t is not None]
    assert len(tris[0]) == 2 * len(mesh.facet_nodes("anterior"))  # all live at the start
    # throttled to 50 Hz: every fourth 200 Hz sample, plus the last one
    n = len(trace)
    assert len(surf["sim_time_s"]) == int(np.ceil(n / 4)) + (1 if (n - 1) % 4 else 0)
    if trace.deleted_elements[-1] > 0:
        cut = [c for c in rrd["eye/cut"]["Mesh3D:triangle_indices"] if c is not None]
        assert len(cut[-1]) == 12 * int(trace.deleted_elements[-1])  # 6 faces x 2 triangles per deleted element


def test_colours_within_the_scale(recorded):
    _, rrd, _ = recorded
    lut = {int(r) << 24 | int(g) << 16 | int(b) << 8 | 255 for r, g, b in colour_scale.LUT}
    cols = {c for row in rrd["eye/surface"]["Mesh3D:vertex_colors"] for c in row}
    assert cols <= lut and len(cols) > 5


def test_timestamps_increase(recorded):
    _, rrd, _ = recorded
    for ent in ("force/simulated", "wrench/force", "eye/surface", "eye/blade", "cut/deleted_elements"):
        assert np.all(np.diff(rrd[ent]["sim_time_s"]) > 0), ent


def test_unwritable_recording_keeps_the_csv_and_plot(tmp_path, capsys, monkeypatch):
    """The recording's file cannot be written (a full disk, stood in for): one error line and
    exit 2 at the end, the CSV and the plot written before it are kept."""
    from corneal_cut_sim import recording

    def full_disk(path):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(recording, "_temp_path", full_disk)
    (tmp_path / "c.yaml").write_text(SHORTEST)
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    code = main(ARGS + ["--config", str(tmp_path / "c.yaml"), "--out", str(out), "--plot", str(png),
                        "--rerun", str(tmp_path / "rec" / "run.rrd")])
    assert code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot write the rerun recording")
    assert out.read_text().startswith(CSV_HEADER) and png.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml", "rec", "run.csv", "run.png"]
    assert not list((tmp_path / "rec").iterdir())


def test_without_rerun_simulate_still_works(tmp_path, no_rerun):
    (tmp_path / "c.yaml").write_text(SHORTEST)
    out = tmp_path / "run.csv"
    assert main(ARGS + ["--config", str(tmp_path / "c.yaml"), "--out", str(out),
                        "--plot", str(tmp_path / "run.png")]) == 0
    assert out.read_text().startswith(CSV_HEADER) and (tmp_path / "run.png").exists()


def test_bench_recording_cost_structure():
    """`bench --rerun` numbers: present and consistent (sizes and overhead reported, not asserted)."""
    from corneal_cut_sim import bench
    r = bench.recording_cost(travel_m=0.05e-3, hold_s=0.005, half=True, approach_m=0.05e-3)
    assert r["samples"] == 12 and r["mesh_frames"] >= 2 and r["file_mb"] > 0
    assert r["mb_per_simulated_s"] == pytest.approx(r["file_mb"] / r["simulated_s"])
    assert r["recorder_wall_s"] > 0 and r["overhead_percent"] > 0
    assert "MB per simulated s" in bench.format_recording(r)
