"""Rotation and pose helpers (warp_cloth.poses) against rotations written out by hand."""

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import poses


def turn_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_quaternions_of_known_turns_and_back():
    half = np.sqrt(0.5)
    np.testing.assert_allclose(poses.matrix_to_quaternion(turn_z(np.pi / 2)), [0, 0, half, half], atol=1e-15)
    np.testing.assert_allclose(poses.matrix_to_quaternion(np.diag([1.0, -1.0, -1.0])), [1, 0, 0, 0], atol=1e-15)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = poses.matrix_to_quaternion(poses.quaternion_to_matrix(q))
        np.testing.assert_allclose(back * np.sign(back @ q), q, atol=1e-12)
    np.testing.assert_allclose(poses.quaternion_to_matrix([0, 0, 1, 1]), turn_z(np.pi / 2), atol=1e-15)


def test_rotation_vectors_small_and_large_and_their_inverse():
    for angle in (1e-7, 0.3, 3.0):
        np.testing.assert_allclose(poses.rotation_vector(turn_z(angle)), [0, 0, angle], rtol=1e-9, atol=1e-18)
        np.testing.assert_allclose(poses.rotation_from_vector([0, 0, angle]), turn_z(angle), atol=1e-15)
    np.testing.assert_array_equal(poses.rotation_from_vector([0.0, 0.0, 0.0]), np.eye(3))


def test_pose_to_transform_moves_a_point_as_the_matrix_does():
    pose = np.eye(4)
    pose[:3, :3] = turn_z(0.7)
    pose[:3, 3] = [0.1, -0.2, 0.3]
    transform = poses.pose_to_transform(pose)
    moved = np.array(wp.transform_point(transform, wp.vec3(1.0, 2.0, 3.0)))
    np.testing.assert_allclose(moved, pose[:3, :3] @ [1.0, 2.0, 3.0] + pose[:3, 3], atol=1e-6)


def test_checked_rotations_and_poses_refuse_bad_input():
    np.testing.assert_array_equal(poses.rotation_matrix(None), np.eye(3))
    with pytest.raises(wc.ConfigurationError, match="non-zero"):
        poses.rotation_matrix([0, 0, 0, 0])
    with pytest.raises(wc.ConfigurationError, match="proper rotation"):
        poses.rotation_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(wc.ConfigurationError, match="pose must be a finite 4x4"):
        poses.pose_matrix("pose", np.full((4, 4), np.nan))


def test_down_pose_and_segment_frame():
    pose = poses.down_pose((0.3, 0.1, 0.7))
    np.testing.assert_array_equal(pose[:3, 2], [0, 0, -1])  # the tool's z points down
    np.testing.assert_array_equal(pose[:3, 3], [0.3, 0.1, 0.7])
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    frame = poses.segment_frame([0, 0, 0], [0, 2, 0])
    np.testing.assert_allclose(frame[:3, 2], [0, 1, 0])
    np.testing.assert_allclose(frame[:3, 3], [0, 1, 0])
    np.testing.assert_allclose(frame[:3, :3] @ frame[:3, :3].T, np.eye(3), atol=1e-15)


def test_base_pose_from_a_position_and_a_yaw():
    pose = poses.base_pose([0.5, -0.2, 0.7, np.pi / 2])
    np.testing.assert_allclose(pose[:3, :3], turn_z(np.pi / 2), atol=1e-15)
    np.testing.assert_array_equal(pose[:3, 3], [0.5, -0.2, 0.7])
    np.testing.assert_array_equal(poses.base_pose(np.eye(4)), np.eye(4))
    with pytest.raises(wc.ConfigurationError, match="arm base must be"):
        poses.base_pose([1.0, 2.0])
