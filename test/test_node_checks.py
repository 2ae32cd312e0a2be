"""The cutting node's pure logic, without rclpy.init: pose gate, wrench reference, markers, the
parameter file."""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from corneal_cut_sim.node_checks import (REASONS, LatencyWindow, PoseGate, PoseRejected,
                                         PoseSample, rotation_angle, stamp_to_ns, wrench_about)

ROOT = Path(__file__).resolve().parents[1]
S2 = math.sqrt(0.5)
Q_DOWN = np.array([0.0, S2, 0.0, S2])  # blade +x pointing down -z (rotation +90 deg about y)
MS = 1_000_000  # ns


def sample(k_ms, z=2e-3, q=Q_DOWN, frame="eye", x=0.0):
    return PoseSample(int(round(k_ms * MS)), frame, np.array([x, 0.0, z]), np.asarray(q, float))


def reason(gate, s):
    with pytest.raises(PoseRejected) as info:
        gate.check(s)
    assert str(info.value)  # a message that names the problem
    return info.value.reason


def test_first_pose_is_placed_then_model_time_follows_stamps():
    g = PoseGate(max_speed_m_s=0.01)
    a = g.check(sample(1000.0))
    assert a.first and a.t_s == 0.0
    np.testing.assert_allclose(a.rotation, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    g.commit(a)
    b = g.check(sample(1001.5, z=2e-3 - 1e-6))
    assert not b.first and b.t_s == pytest.approx(1.5e-3)
    g.commit(b)
    g.reset()
    assert g.check(sample(5.0, z=9.0)).first  # after a reset any outside pose is a first pose


@pytest.mark.parametrize("bad, expected", [
    (sample(1, z=math.nan), "non_finite"),
    (sample(1, q=[0, math.inf, 0, 1]), "non_finite"),
    (sample(1, q=[0, 0, 0, 1.1]), "non_unit_quaternion"),
    (sample(1, q=[0, 0, 0, 0]), "non_unit_quaternion"),
    (sample(1, frame="world"), "wrong_frame"),
    (sample(1, frame=""), "wrong_frame"),
])
def test_static_checks(bad, expected):
    g = PoseGate()
    assert reason(g, bad) == expected
    with pytest.raises(PoseRejected):
        g.check_static(bad)
    assert g.last is None  # nothing committed


def test_stamps_must_strictly_increase_and_speed_is_capped():
    g = PoseGate(max_speed_m_s=0.01, max_angular_speed_rad_s=1.0)
    g.commit(g.check(sample(10.0)))
    assert reason(g, sample(10.0)) == "stamp_not_increasing"      # repeat
    assert reason(g, sample(9.0)) == "stamp_not_increasing"       # backwards
    assert reason(g, sample(11.0, z=2e-3 - 11e-6)) == "too_fast"  # 11 mm/s
    g.check(sample(11.0, z=2e-3 - 9e-6))                          # 9 mm/s is fine
    th = 0.5 * math.pi + 5e-4                                     # 0.5 rad/s about y: fine
    g.check(sample(11.0, q=[0.0, math.sin(th / 2), 0.0, math.cos(th / 2)]))
    th = 0.5 * math.pi + 2e-3                                     # 2 rad/s: too fast
    q = [0.0, math.sin(th / 2), 0.0, math.cos(th / 2)]
    assert reason(g, sample(11.0, q=q)) == "rotation_too_fast"
    assert g.last.sample.stamp_ns == 10 * MS                      # the rejects left no trace


def test_long_pause_is_clamped_and_speed_checked_over_the_model_interval():
    g = PoseGate(max_speed_m_s=0.01, max_time_gap_s=0.1)
    g.commit(g.check(sample(0.0)))
    a = g.check(sample(5000.0))  # 5 s later, blade still
    assert a.t_s == pytest.approx(0.1)
    g.commit(a)
    assert g.skipped_s == pytest.approx(4.9)
    # 2 mm over a 5 s pause is 0.4 mm/s in wall time but 20 mm/s over the 0.1 s model interval
    assert reason(g, sample(10000.0, z=0.0)) == "too_fast"


def test_gate_refuses_bad_settings():
    from corneal_cut_sim.fe.errors import FEInputError
    for kw in ({"max_speed_m_s": 0.0}, {"quaternion_tol": -1.0}, {"max_time_gap_s": math.inf}):
        with pytest.raises(FEInputError, match=next(iter(kw))):
            PoseGate(**kw)


def test_stamp_to_ns():
    assert stamp_to_ns(3, 5) == 3_000_000_005
    assert stamp_to_ns(-1, 500_000_000) == -500_000_000
    with pytest.raises(PoseRejected) as info:
        stamp_to_ns(1, 1_000_000_000)
    assert info.value.reason == "bad_stamp"


def test_rejection_reasons_are_closed():
    with pytest.raises(AssertionError):
        PoseRejected("something_else", "x")
    assert len(set(REASONS)) == len(REASONS)


def test_wrench_about_frame_origin_is_tip_moment_plus_r_cross_f():
    w = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    tip = np.array([0.01, -0.02, 0.005])
    o = wrench_about(w, tip)
    np.testing.assert_allclose(o[:3], w[:3])
    # r x F = (r_y F_z - r_z F_y, r_z F_x - r_x F_z, r_x F_y - r_y F_x)
    #       = (-0.06 - 0.01, 0.005 - 0.03, 0.02 + 0.02) = (-0.07, -0.025, 0.04) N m, by hand
    np.testing.assert_allclose(o[3:], [0.1 - 0.07, 0.2 - 0.025, 0.3 + 0.04], rtol=1e-12)
    # the moment about the origin of a force through the origin is the tip moment
    np.testing.assert_allclose(wrench_about(w, [0, 0, 0]), w)
    np.testing.assert_allclose(wrench_about(w, tip, "blade_tip"), w)
    with pytest.raises(Exception, match="frame_origin"):
        wrench_about(w, tip, "centre")


def test_rotation_angle():
    r = np.eye(3)
    c, s = math.cos(0.3), math.sin(0.3)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert rotation_angle(r, rz) == pytest.approx(0.3)
    assert rotation_angle(rz, rz) == pytest.approx(0.0, abs=1e-7)


def test_latency_window():
    w = LatencyWindow()
    assert math.isnan(w.take()[1])
    for v in np.linspace(0.001, 0.1, 100):
        w.add(v)
    n, p50, p99, pmax = w.take()
    assert n == 100 and p50 == pytest.approx(0.0505) and pmax == pytest.approx(0.1)
    assert w.take()[0] == 0


def test_stress_colours_fixed_log_scale():
    from corneal_cut_sim.markers import stress_colors
    rgb = stress_colors([0.0, 1e3, 10 ** 4.5, 1e6, 1e9])
    np.testing.assert_allclose(rgb[0], [0, 0, 1], atol=0.01)    # blue at and below 1 kPa
    np.testing.assert_allclose(rgb[1], [0, 0, 1], atol=0.01)
    np.testing.assert_allclose(rgb[2], [0, 1, 0], atol=0.01)    # green half way in log10
    np.testing.assert_allclose(rgb[3], [1, 0, 0], atol=0.01)    # red at the failure stress
    np.testing.assert_allclose(rgb[4], [1, 0, 0], atol=0.01)
    with pytest.raises(ValueError):
        stress_colors([1.0], 1e6, 1e3)


def test_marker_conversion_namespaces_and_points():
    from visualization_msgs.msg import Marker
    from std_msgs.msg import Header
    from corneal_cut_sim import markers
    from corneal_cut_sim.scenario.session import Surface
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    surf = Surface(verts, np.array([[0, 1, 2], [1, 3, 2]]), np.array([1e3, 1e4, 1e5, 1e6]))
    blade = (verts, np.array([[0, 1, 3]]))
    arr = markers.tissue_markers(Header(frame_id="eye"), surf, np.zeros((0, 3), int), blade)
    assert [m.ns for m in arr.markers] == ["cornea_surface", "cornea_cut", "keratome"]
    assert all(m.type == Marker.TRIANGLE_LIST and m.id == 0 for m in arr.markers)
    s = arr.markers[0]
    assert len(s.points) == 6 and len(s.colors) == 6
    assert (s.points[4].x, s.points[4].y) == (1.0, 1.0)
    assert (s.colors[4].r, s.colors[4].b) == (1.0, 0.0)   # vertex 3 at 1 MPa is red
    assert len(arr.markers[1].points) == 0 and len(arr.markers[2].points) == 3
    d = markers.delete_all(Header(frame_id="eye"))
    assert [m.action for m in d.markers] == [Marker.DELETEALL]


def test_parameter_file_matches_the_declared_parameters():
    from corneal_cut_sim.node import PARAMETERS
    data = yaml.safe_load((ROOT / "config" / "cutting_node.yaml").read_text())
    params = data["/**"]["ros__parameters"]
    assert params.pop("use_sim_time") is False
    assert set(params) == set(PARAMETERS)
    for name, value in params.items():
        default = PARAMETERS[name][0]
        assert type(value) is type(default) and value == default, name
    for name, (default, description, bounds, _) in PARAMETERS.items():
        assert description and bounds != (), name


def _fields(arr):
    """A MarkerArray as comparable plain values (float32 where the wire has float32)."""
    out = []
    for m in arr.markers:
        out.append((m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.ns, m.id,
                    m.type, m.action, m.pose.position.x, m.pose.orientation.w,
                    (m.scale.x, m.scale.y, m.scale.z), (m.color.r, m.color.g, m.color.b, m.color.a),
                    m.lifetime.sec, m.frame_locked, m.texture_resource, m.texture.format,
                    len(m.texture.data), len(m.uv_coordinates), m.text, m.mesh_resource,
                    m.mesh_file.filename, m.mesh_use_embedded_materials,
                    np.array([[p.x, p.y, p.z] for p in m.points]).tolist(),
                    np.array([[c.r, c.g, c.b, c.a] for c in m.colors]).tolist()))
    return out


def test_marker_cdr_equals_the_rclpy_serialisation():
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header
    from visualization_msgs.msg import MarkerArray
    from corneal_cut_sim import markers
    from corneal_cut_sim.scenario.session import Surface
    rng = np.random.default_rng(1)
    verts = rng.normal(size=(40, 3)) * 1e-3
    surf = Surface(verts, rng.integers(0, 40, size=(25, 3)), 10 ** rng.uniform(2, 7, 40))
    cut = rng.integers(0, 40, size=(7, 3))
    blade = (rng.normal(size=(10, 3)), rng.integers(0, 10, size=(16, 3)))
    for frame, cut_ in (("eye", cut), ("a_longer_frame_name", np.zeros((0, 3), int))):
        header = Header(frame_id=frame)
        header.stamp.sec, header.stamp.nanosec = 1234, 567
        ref = serialize_message(markers.tissue_markers(header, surf, cut_, blade))
        mine = markers.tissue_markers_cdr(1234_000_000_567, frame, surf, cut_, blade)
        assert len(mine) == len(ref)
        assert _fields(deserialize_message(mine, MarkerArray)) == \
            _fields(deserialize_message(ref, MarkerArray))
