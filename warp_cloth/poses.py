"""Rotations and poses on the host: quaternions, rotation vectors, 4x4 transforms and the frames built from them.

Poses are 4x4 homogeneous numpy matrices (float64); quaternions are (x, y, z, w), as Warp's
``wp.quat``. The robot layer (``warp_cloth.robots``, which may not import this package) keeps the
helpers its kinematics need (``rotation_about``, ``rotation_error``, ``rpy_pose``); what is here
builds on them rather than copying them.

    wc.poses.down_pose((0.3, 0.1, 0.7))                  # a tool pose pointing straight down
    wc.poses.rotation_vector(np.diag([-1.0, -1.0, 1.0])) # (0, 0, pi): axis times angle [rad]
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import ConfigurationError
from .robots.chain import rotation_about

__all__ = [
    "base_pose",
    "down_pose",
    "matrix_to_quaternion",
    "pose_matrix",
    "pose_to_transform",
    "quaternion_to_matrix",
    "rotation_from_vector",
    "rotation_matrix",
    "rotation_vector",
    "segment_frame",
]


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(m)
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        k = int(np.argmax(np.diag(m)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[k, k] - m[i, i] - m[j, j])
        q = [0.0, 0.0, 0.0, (m[j, i] - m[i, j]) / s]
        q[k] = 0.25 * s
        q[i] = (m[i, k] + m[k, i]) / s
        q[j] = (m[j, k] + m[k, j]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def quaternion_to_matrix(quaternion) -> np.ndarray:
    """The 3x3 rotation of a quaternion (x, y, z, w), normalised first; refuses a zero or non-finite one."""
    array = np.asarray(quaternion, dtype=np.float64)
    norm = np.linalg.norm(array)
    if not np.isfinite(norm) or norm == 0.0:
        raise ConfigurationError(f"rotation quaternion must be finite and non-zero, got {tuple(array)}")
    x, y, z, w = array / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_matrix(rotation) -> np.ndarray:
    """A checked 3x3 rotation from a 3x3 matrix or a quaternion (x, y, z, w); None is the identity."""
    if rotation is None:
        return np.eye(3)
    array = np.asarray(rotation, dtype=np.float64)
    if array.shape == (4,):
        return quaternion_to_matrix(array)
    if array.shape != (3, 3) or not np.all(np.isfinite(array)):
        raise ConfigurationError(f"rotation must be a 3x3 matrix or a quaternion (x, y, z, w), got shape {array.shape}")
    if not np.allclose(array @ array.T, np.eye(3), atol=1e-6) or np.linalg.det(array) < 0.0:
        raise ConfigurationError("rotation must be a proper rotation matrix (orthonormal, determinant +1)")
    return array


def pose_matrix(name: str, pose) -> np.ndarray:
    """A checked 4x4 homogeneous transform (finite, with a proper rotation); ``name`` goes in the error."""
    array = np.asarray(pose, dtype=np.float64)
    if array.shape != (4, 4) or not np.all(np.isfinite(array)):
        raise ConfigurationError(f"{name} must be a finite 4x4 homogeneous transform, got shape {array.shape}")
    rotation_matrix(array[:3, :3])
    return array


def pose_to_transform(pose: np.ndarray) -> wp.transform:
    """A 4x4 homogeneous transform as a wp.transform (translation, quaternion)."""
    return wp.transform(wp.vec3(*pose[:3, 3]), wp.quat(*matrix_to_quaternion(pose[:3, :3])))


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis times angle [rad] of a 3x3 rotation matrix, shape (3,).

    Through the quaternion, so it keeps full precision for the small turns of one video frame
    (the robots' ``rotation_error`` takes an arccos of the trace, which loses them; IK can afford that).
    """
    q = matrix_to_quaternion(rotation)
    if q[3] < 0.0:
        q = -q
    sine = np.linalg.norm(q[:3])
    if sine < 1e-12:
        return 2.0 * q[:3]
    return q[:3] / sine * 2.0 * np.arctan2(sine, q[3])


def rotation_from_vector(vector) -> np.ndarray:
    """The 3x3 rotation of an axis-angle vector [rad] (Rodrigues; the robots' ``rotation_about``)."""
    vector = np.asarray(vector, dtype=np.float64)
    angle = np.linalg.norm(vector)
    return np.eye(3) if angle < 1e-12 else rotation_about(vector / angle, angle)[:3, :3]


def base_pose(value) -> np.ndarray:
    """An arm base pose (4x4) from a 4x4 pose or (x, y, z, yaw) [m, m, m, rad]: a turn by yaw about z."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape == (4, 4) and np.all(np.isfinite(array)):
        return array
    if array.shape == (4,) and np.all(np.isfinite(array)):
        x, y, z, yaw = array
        pose = np.eye(4)
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        pose[:3, 3] = [x, y, z]
        return pose
    raise ConfigurationError(f"an arm base must be a 4x4 pose or [x, y, z, yaw], got {value!r}")


def down_pose(position) -> np.ndarray:
    """A tool pose pointing straight down (tool z along world -z) at ``position`` (3,) [m]."""
    pose = np.diag([1.0, -1.0, -1.0, 1.0])
    pose[:3, 3] = position
    return pose


def segment_frame(p0, p1) -> np.ndarray:
    """The 4x4 frame centred between p0 and p1 whose z axis runs from p0 to p1."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    z = (p1 - p0) / np.linalg.norm(p1 - p0)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    frame = np.eye(4)
    frame[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    frame[:3, 3] = 0.5 * (p0 + p1)
    return frame
