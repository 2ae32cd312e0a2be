"""`replay --rerun` without the FE: the recording built from what a replay received (wrenches,
/cornea/markers as the node serialises them, a measured force), read back with RrdReader; the
CLI's order of outputs (bag and CSV first) and its messages. The real node's replay with
--rerun is in test_replay.py (its module fixture)."""
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from deps import require

require("rclpy")
require("rerun")

from corneal_cut_sim import colour_scale, markers  # noqa: E402
from corneal_cut_sim.bags.reading import read_pose_bag  # noqa: E402
from corneal_cut_sim.bags.summary import ReplayResult, Wrench  # noqa: E402
from corneal_cut_sim.bags.to_rerun import marker_list, record_replay  # noqa: E402
from corneal_cut_sim.recording import Recorder, read_rrd  # noqa: E402
from rrd_helpers import assert_entities, assert_force_matches_trace  # noqa: E402

BAG_2 = Path(__file__).parent / "fixtures" / "mcap" / "insertion_2mm_s"


def _surface(n=6, z=0.55e-3):
    g = np.linspace(-1e-3, 1e-3, n)
    xx, yy = np.meshgrid(g, g)
    verts = np.column_stack([xx.ravel(), yy.ravel(), z - (xx.ravel() ** 2 + yy.ravel() ** 2)])
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [(a, a + 1, a + n), (a + 1, a + n + 1, a + n)]
    vm = np.logspace(2.5, 6.5, len(verts))  # beyond both ends of the scale
    return SimpleNamespace(vertices=verts, triangles=np.array(tris), von_mises_pa=vm)


@pytest.fixture(scope="module")
def replayed():
    bag = read_pose_bag(BAG_2)
    res = ReplayResult(bag, "fast")
    rng = np.random.default_rng(0)
    res.wrenches = [Wrench(int(s), "eye", rng.normal(size=3) * 0.01, rng.normal(size=3) * 1e-5)
                    for s in bag.stamp_ns]
    sf = _surface()
    blade = (np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0.0]]), np.array([[0, 1, 2]]))
    msgs = []
    for k in range(0, len(bag), 5):  # markers at a quarter of the pose rate, stamped by pose
        cut = sf.triangles[:k // 5]
        msgs.append((int(bag.log_ns[k]), markers.tissue_markers_cdr(
            int(bag.stamp_ns[k]), "eye", sf, cut, blade)))
    measured = [(int(s), np.array([0.0, 0.0, 0.0]) + 0.02) for s in bag.stamp_ns[::3]]
    return res, msgs, measured, sf


def test_marker_list_round_trip(replayed):
    _res, msgs, _m, sf = replayed
    stamp, ml = marker_list(msgs[1][1])
    assert stamp is not None
    assert [ns for ns, _c, _col in ml] == ["cornea_surface", "cornea_cut", "keratome"]
    corners, cols = ml[0][1], ml[0][2]
    assert corners.shape == (3 * len(sf.triangles), 3) and cols.shape == (len(corners), 4)


def test_recording_of_a_replay(replayed, tmp_path):
    res, msgs, measured, sf = replayed
    path = tmp_path / "replay.rrd"
    with Recorder(path, mesh_rate_hz=1e3, iop_pa=2000.0) as rec:
        n = record_replay(rec, res, msgs, measured)
    assert rec.error is None and path.stat().st_size > 0
    trace = res.trace()
    assert n == len(trace) == len(res.bag)
    rrd = read_rrd(path)
    assert_entities(rrd, ("eye/surface", "eye/cut", "eye/blade", "eye/iop", "legend/stress_scale",
                          "force/simulated", "force/measured", "force/residual", "wrench/force",
                          "wrench/torque"))
    assert_force_matches_trace(rrd, trace, force_atol=1e-12)
    np.testing.assert_allclose(np.array(rrd["wrench/force"]["Scalars:scalars"]), trace.force_n,
                               rtol=1e-6, atol=1e-12)
    surf = rrd["eye/surface"]
    assert len(surf["sim_time_s"]) == len(msgs) and np.all(np.diff(surf["sim_time_s"]) > 0)
    # every mesh vertex of the surface once (corners merged), colours on the scale
    assert all(len(p) == len(sf.vertices) for p in surf["Mesh3D:vertex_positions"])
    scale = {tuple(c) for c in colour_scale.stress_colours(np.logspace(2, 7, 4000)).tolist()}
    cols = np.array(surf["Mesh3D:vertex_colors"][0])
    assert cols.shape == (len(sf.vertices),)  # packed RGBA u32
    rgb = {((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255) for c in cols.tolist()}
    near = [min(sum(abs(a - b) for a, b in zip(c, s)) for s in scale) for c in rgb]
    assert max(near) <= 3  # float32 round trip of the marker colours
    # the measured force: axial -F . axis; the residual once a simulated sample exists
    m = rrd["force/measured"]
    assert len(m["sim_time_s"]) == len(measured)
    assert len(rrd["force/residual"]["sim_time_s"]) == len(measured)
    axis = res.insertion_frame()[1]
    np.testing.assert_allclose(np.concatenate(m["Scalars:scalars"]), -0.02 * axis.sum())


def test_replay_without_rerun_says_so_and_starts_nothing(tmp_path, monkeypatch, capsys):
    from corneal_cut_sim import recording
    from corneal_cut_sim.cli import main

    def missing():
        raise recording.RerunUnavailable("rerun recording needs rerun-sdk >= 0.41, which is "
                                         "not installed")
    monkeypatch.setattr(recording, "import_rerun", missing)
    out = tmp_path / "out"
    code = main(["replay", str(BAG_2), "--out", str(out), "--fast", "--rerun",
                 str(tmp_path / "r.rrd")])
    assert code == 2
    assert "rerun-sdk" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "r.rrd").exists()


def test_read_measured_from_a_bag(tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from corneal_cut_sim.bags.to_rerun import MEASURED_TOPIC, MEASURED_TYPE, read_measured
    from corneal_cut_sim.bags.writer import AtomicBag, typestore
    path = tmp_path / "measured"
    with AtomicBag(path, "mcap") as w:
        c = w.add_connection(MEASURED_TOPIC, MEASURED_TYPE, typestore=typestore())
        for k in range(4):
            m = WrenchStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = 10, k * 1000
            m.wrench.force.z = -0.01 * k
            w.write(c, 10**10 + k * 1000, serialize_message(m))
    got = read_measured(path)
    assert [s for s, _f in got] == [10**10 + k * 1000 for k in range(4)]
    np.testing.assert_allclose([f[2] for _s, f in got], [-0.01 * k for k in range(4)])
    assert read_measured(BAG_2) == []  # the fixture has none
