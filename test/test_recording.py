"""rerun recordings: the Recorder on a cheap session-like stand-in (contents, throttling, measured
force and residual, write failures, rerun missing). The real `simulate --rerun` run is in
test_recording_cli.py."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from deps import require

from corneal_cut_sim import colour_scale

rerun = require("rerun")
from corneal_cut_sim import recording  # noqa: E402
from corneal_cut_sim.recording import Recorder, read_rrd  # noqa: E402


class FakeSession:
    """Session-like: a 3x3 grid of vertices, 8 triangles; the blade moves along +x."""

    def __init__(self):
        g = np.stack(np.meshgrid(np.arange(3.0), np.arange(3.0), indexing="ij"), -1).reshape(-1, 2)
        self.x0 = np.column_stack([g * 1e-3, np.zeros(9)])
        self.solver = SimpleNamespace(x=self.x0.copy())
        q = np.array([[0, 3, 4, 1], [1, 4, 5, 2], [3, 6, 7, 4], [4, 7, 8, 5]])
        self.tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
        self.cfg = SimpleNamespace(iop_pa=2000.0)
        self.tip = np.array([-1e-3, 0.0, 1e-3])
        self.rotation = np.eye(3)
        self.deleted_elements = 0
        self.t = 0.0

    def advance(self, t):
        self.t = t
        self.tip = np.array([-1e-3 + 2e-3 * t, 0.0, 1e-3])
        self.solver.x = self.x0 + np.array([0.0, 0.0, -1e-4 * t])
        self.deleted_elements = 1 if t > 0.05 else 0

    def surface(self):
        tris = self.tris[2:] if self.deleted_elements else self.tris
        vm = np.geomspace(1e2, 1e7, 9) * (1 + self.t)  # spans beyond both ends of the scale
        return SimpleNamespace(vertices=self.solver.x.copy(), triangles=tris, von_mises_pa=vm)

    def cut_triangles(self):
        return self.tris[:2] if self.deleted_elements else np.zeros((0, 3), np.int64)

    def blade_triangles(self):
        local = np.array([[0, 0, 0], [-1e-3, 5e-4, 0], [-1e-3, -5e-4, 0]])
        return self.tip + local @ self.rotation.T, np.array([[0, 1, 2]])

    def energies(self):
        return {"kinetic": 1e-9, "internal": 1e-6 * (self.t + 0.01)}


def _record(path, n=21, dt=0.005, **kw):
    s = FakeSession()
    with Recorder(path, **kw) as rec:
        for k in range(n):
            t = k * dt
            s.advance(t)
            w = np.array([-0.1 * t, 0, -0.05 * t, 0, 1e-4 * t, 0])
            rec.log_state(t, w, s)
    return rec


def test_contents_and_throttling(tmp_path):
    path = tmp_path / "fake.rrd"
    rec = _record(path, n=21, mesh_rate_hz=40.0)  # 0.1 s at 200 Hz, mesh every 0.025 s
    assert rec.error is None and path.exists()
    assert not list(tmp_path.glob(".tmp-*"))  # the temporary file was renamed into place
    import os
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # an ordinary file, not mkstemp's 0600
    d = read_rrd(path)
    assert set(recording.ENTITIES) - {"force/measured", "force/residual"} <= set(d)
    assert len(d["force/simulated"]["sim_time_s"]) == 21
    surf = d["eye/surface"]
    assert len(surf["sim_time_s"]) == 5  # t = 0, 0.025, ..., 0.1
    assert all(len(p) == 9 for p in surf["Mesh3D:vertex_positions"])
    tri_rows = [r for r in surf["Mesh3D:triangle_indices"] if r is not None]
    assert [len(r) for r in tri_rows] == [8, 6]  # logged again only when the cut changed them
    cut = d["eye/cut"]["Mesh3D:triangle_indices"]
    assert len(cut[0]) == 0 and len(cut[-1]) == 2  # empty before the first deletion
    # the axial force defaults to -F . blade axis
    np.testing.assert_allclose(d["force/simulated"]["Scalars:scalars"][-1], [0.1 * 0.1], rtol=1e-6)
    assert len(d["wrench/force"]["Scalars:scalars"][0]) == 3
    assert d["eye/iop"]["static"]["Points3D:labels"][0][0].startswith("IOP 15 mmHg")
    assert "1 kPa" in d["legend/stress_scale"]["static"]["TextDocument:text"][0][0]


def test_mesh_every_sample_and_last_state_kept(tmp_path):
    d = read_rrd(_record(tmp_path / "a.rrd", n=7, mesh_rate_hz=math.inf).path)
    assert len(d["eye/surface"]["sim_time_s"]) == 7
    d = read_rrd(_record(tmp_path / "b.rrd", n=7, mesh_rate_hz=1.0).path)
    np.testing.assert_allclose(d["eye/surface"]["sim_time_s"], [0.0, 0.03])  # first and last


def test_colours_on_the_scale(tmp_path):
    d = read_rrd(_record(tmp_path / "c.rrd", n=5).path)
    lut = {int(r) << 24 | int(g) << 16 | int(b) << 8 | 255 for r, g, b in colour_scale.LUT}
    cols = {c for row in d["eye/surface"]["Mesh3D:vertex_colors"] for c in row}
    assert cols <= lut and len(cols) > 3
    packed = lambda rgb: int(rgb[0]) << 24 | int(rgb[1]) << 16 | int(rgb[2]) << 8 | 255  # noqa: E731
    assert packed(colour_scale.LUT[0]) in cols and packed(colour_scale.LUT[-1]) in cols  # clipped


def test_measured_force_and_residual(tmp_path):
    path = tmp_path / "m.rrd"
    s = FakeSession()
    with Recorder(path) as rec:
        for k in range(11):
            t = 0.01 * k
            s.advance(t)
            rec.log_state(t, np.zeros(6), s, axial_force_n=2.0 * t)
            rec.log_measured(t + 0.005, 2.0 * (t + 0.005) + 0.01)  # ahead of the simulation
    d = read_rrd(path)
    assert len(d["force/measured"]["sim_time_s"]) == 11
    res = np.concatenate(d["force/residual"]["Scalars:scalars"])
    assert len(res) == 10  # the last one has no simulated sample after it
    np.testing.assert_allclose(res, 0.01, atol=1e-6)


def test_timestamps_increase(tmp_path):
    d = read_rrd(_record(tmp_path / "t.rrd", n=15).path)
    for ent in ("force/simulated", "eye/surface", "wrench/torque"):
        assert np.all(np.diff(d[ent]["sim_time_s"]) > 0)


def test_missing_folder_is_reported_not_raised(tmp_path):
    rec = _record(tmp_path / "missing" / "x.rrd", n=3)
    assert rec.error and "cannot write the rerun recording" in rec.error
    assert "missing" in rec.error and not rec.active


def test_full_disk_is_reported_not_raised(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_temp_path", lambda path: ("/dev/full", False))
    rec = _record(tmp_path / "x.rrd", n=5)
    assert rec.error and "No space left on device" in rec.error
    assert not (tmp_path / "x.rrd").exists()


def test_bad_arguments():
    with pytest.raises(recording.RecordingError, match="file path or spawn"):
        Recorder(None)
    with pytest.raises(recording.RecordingError, match="mesh_rate_hz must be positive"):
        Recorder("x.rrd", mesh_rate_hz=0)


def test_spawn_without_a_viewer_is_a_warning(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_viewer_problem", lambda: "no display")
    rec = _record(tmp_path / "s.rrd", n=3, spawn=True)
    assert rec.error is None and (tmp_path / "s.rrd").exists()
    assert "not spawning a rerun viewer: no display" in rec.warnings[0]


def test_rerun_missing_gives_a_clear_message(no_rerun, tmp_path, capsys):
    import importlib

    importlib.reload(recording)  # the module itself imports without rerun
    assert not recording.rerun_available()
    with pytest.raises(recording.RerunUnavailable, match="pip install 'rerun-sdk>=0.41'"):
        recording.Recorder(tmp_path / "x.rrd")
    from corneal_cut_sim.cli import main
    out = tmp_path / "run.csv"
    assert main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--out", str(out),
                 "--rerun", str(tmp_path / "x.rrd")]) == 2
    assert "rerun-sdk" in capsys.readouterr().err
    assert not out.exists()  # refused before the run: nothing half-done
