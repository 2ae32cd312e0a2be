"""The frame logic of the node without ROS: transforms from parameters, poses into the eye
frame, the wrench in the blade-tip frame (numbers checked by hand in the docstrings)."""
import math

import numpy as np
import pytest

from corneal_cut_sim.errors import InputError
from corneal_cut_sim.frames import (IDENTITY, FrameTable, Transform, frame_parameter_names,
                                    quaternion_multiply, wrench_in_tip_frame)
from corneal_cut_sim.scenario.keratome import quaternion_to_matrix

S2 = math.sqrt(0.5)
#: base in eye: origin at (10, 0, 2) mm, axes turned +90 deg about z
BASE = (0.01, 0.0, 0.002, 0.0, 0.0, S2, S2)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_a_known_rotation_by_hand():
    """(1, 2, 3) mm in base: turned 90 deg about z it is (-2, 1, 3) mm, plus the origin
    (10, 0, 2) mm: (8, 1, 5) mm in the eye frame."""
    tf = Transform.from_values(BASE)
    np.testing.assert_allclose(tf.rotation, RZ90, atol=1e-15)
    p, q = tf.apply_pose([1e-3, 2e-3, 3e-3], IDENTITY[3:])
    np.testing.assert_allclose(p, [8e-3, 1e-3, 5e-3], atol=1e-15)
    np.testing.assert_allclose(q, [0, 0, S2, S2], atol=1e-15)


def test_orientation_composes_as_the_matrices_do():
    tf = Transform.from_values(BASE)
    q_b = np.array([0.0, S2, 0.0, S2])  # blade tip down in base
    _, q = tf.apply_pose(np.zeros(3), q_b)
    np.testing.assert_allclose(quaternion_to_matrix(q), RZ90 @ quaternion_to_matrix(q_b),
                               atol=1e-15)
    # the norm is carried through for the pose gate's unit check
    _, q2 = tf.apply_pose(np.zeros(3), 1.01 * q_b)
    assert np.linalg.norm(q2) == pytest.approx(1.01, rel=1e-12)


def test_round_trips():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        tf = Transform.from_values([*rng.normal(size=3) * 0.01, *q])
        p, pq = rng.normal(size=3) * 0.01, rng.normal(size=4)
        pq /= np.linalg.norm(pq)
        p2, q2 = tf.inverse().apply_pose(*tf.apply_pose(p, pq))
        np.testing.assert_allclose(p2, p, atol=1e-15)
        np.testing.assert_allclose(quaternion_to_matrix(q2), quaternion_to_matrix(pq),
                                   atol=1e-12)
        ident = tf @ tf.inverse()
        np.testing.assert_allclose(ident.translation, 0, atol=1e-15)
        np.testing.assert_allclose(ident.rotation, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(Transform.from_values(tf.values()).rotation, tf.rotation)


def test_composition_applies_right_then_left():
    a, b = Transform.from_values(BASE), Transform.from_values((0, 0.001, 0, S2, 0, 0, S2))
    p = np.array([1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose((a @ b).apply_pose(p, IDENTITY[3:])[0],
                               a.apply_pose(b.apply_pose(p, IDENTITY[3:])[0], IDENTITY[3:])[0],
                               atol=1e-15)
    np.testing.assert_allclose(quaternion_multiply([0, 0, 0, 1], b.quaternion), b.quaternion)


@pytest.mark.parametrize("values, match", [
    ((0, 0, 0, 0, 0, 0), "7"), ((0, 0, math.nan, 0, 0, 0, 1), "finite"),
    ((0, 0, 0, 0, 0, 0.5, 0.5), "not unit"), (("a",) * 7, "7 numbers")])
def test_bad_transform_parameter_is_named(values, match):
    with pytest.raises(InputError, match=rf"frames\.base\.to_eye.*{match}|{match}"):
        FrameTable.from_parameters("eye", {"base": values})


def test_table_knows_its_frames_only():
    table = FrameTable.from_parameters("eye", {"PSM1_base": BASE})
    assert "eye" in table and "PSM1_base" in table and table.lookup("base") is None
    np.testing.assert_allclose(table.lookup("eye").rotation, np.eye(3))
    assert frame_parameter_names(["frames.base.to_eye", "frames.PSM1_base.to_eye", "frame_id",
                                  "frames..to_eye", "frames.x.to_world"]) == \
        {"base": "frames.base.to_eye", "PSM1_base": "frames.PSM1_base.to_eye"}


def test_wrench_in_the_tip_frame_by_hand():
    """Blade tip down (+x_blade = -z_eye, +y_blade = +y_eye, +z_blade = +x_eye): an eye-frame
    force (1, 2, 3) N reads (-3, 2, 1) N in the blade frame; the moment about the tip turns
    the same way and is not shifted (the tip is that frame's origin)."""
    rot = quaternion_to_matrix([0.0, S2, 0.0, S2])
    np.testing.assert_allclose(rot[:, 0], [0, 0, -1], atol=1e-15)
    w = wrench_in_tip_frame([1.0, 2.0, 3.0, 0.1, 0.2, 0.3], rot)
    np.testing.assert_allclose(w, [-3.0, 2.0, 1.0, -0.3, 0.2, 0.1], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(w[:3]), math.sqrt(14))
