"""Rigid kinematic chains: joints from DH rows or URDF-style origins, forward kinematics, Jacobians, IK.

Each joint's transform from its parent frame is ``pre @ motion(q) @ post``. ``motion`` rotates
about (revolute) or slides along (prismatic) the unit ``axis``. A standard Denavit-Hartenberg row
(a, alpha, d, theta offset) is ``pre = I``, axis z, ``post = Rz(offset) Tz(d) Tx(a) Rx(alpha)``.
A URDF joint is ``pre = origin(xyz, rpy)``, its axis, ``post = I``. Lengths in metres, angles in
radians; poses are 4x4 homogeneous matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..kernels import kinematics

__all__ = [
    "JOINT_KINDS", "Joint", "KinematicChain", "KinematicsError", "UnreachableTarget", "cross3", "rot_x", "rot_z",
    "rotation_about", "rotation_error", "rpy_pose", "translation",
]

JOINT_KINDS = ("revolute", "prismatic")


class KinematicsError(ValueError):
    """A chain description or kinematics input that cannot be used (bad shape, NaN, unknown joint)."""


class UnreachableTarget(KinematicsError):
    """Inverse kinematics found no joint vector reaching the target.

    ``position_error`` [m] and ``rotation_error`` [rad] are how far off the best solution was;
    ``best_q`` is that joint vector.
    """

    def __init__(self, message: str, *, position_error: float, rotation_error: float, best_q: np.ndarray):
        super().__init__(message)
        self.position_error = position_error
        self.rotation_error = rotation_error
        self.best_q = best_q


def _holds_bool(value) -> bool:
    """Whether a value, or a nested list or tuple, holds a bool (numpy would read True as 1)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value)


def _number(name: str, value, *, low: float | None = None, strict: bool = False, integer: bool = False):
    """A finite number (an int where ``integer``) >= low (> low where ``strict``); never a bool or a string."""
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, kinds) or not np.isfinite(value):
        raise KinematicsError(f"{name} must be a finite {'integer' if integer else 'number'}, got {value!r}")
    if low is not None and (value <= low if strict else value < low):
        raise KinematicsError(f"{name} must be {'>' if strict else '>='} {low:g}, got {value!r}")
    return int(value) if integer else float(value)


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=np.float64)


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)


def translation(xyz) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = xyz
    return pose


def cross3(a, b) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs ~30 us a call; IK calls it for every joint and iteration)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """4x4 rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    if x == 0.0 and y == 0.0 and z == 1.0:  # every DH joint: the cheap form
        return rot_z(angle)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    pose = np.eye(4)
    pose[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    return pose


def rpy_pose(xyz, rpy) -> np.ndarray:
    """URDF origin: translation xyz, then fixed-axis roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    pose = translation(xyz)
    pose[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                    [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                    [-sp, cp * sr, cp * cr]]
    return pose


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) [rad] of the rotation taking ``current`` (3x3) to ``target`` (3x3), world frame."""
    r = target @ current.T
    angle = np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis
    if np.pi - angle < 1e-6:  # 180 degrees: the axis is the eigenvector of r for eigenvalue 1
        values, vectors = np.linalg.eigh(0.5 * (r + r.T))
        return angle * vectors[:, np.argmax(values)]
    return angle * axis / (2.0 * np.sin(angle))


def _finite(name: str, value, shape) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (None: any); strings and booleans are refused."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise KinematicsError(f"{name} must be an array of numbers, got {value!r}") from None
    if raw.dtype.kind not in "iuf" or _holds_bool(value):
        raise KinematicsError(f"{name} must hold numbers (not strings, booleans or None), got {value!r}")
    array = raw.astype(np.float64)
    if shape is not None and array.shape != shape:
        raise KinematicsError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise KinematicsError(f"{name} holds NaN or inf")
    return array


@dataclass(frozen=True)
class Joint:
    """One joint: ``pre @ motion(q) @ post``; limits [rad or m], velocity limit [rad/s or m/s]."""

    kind: str
    axis: tuple
    pre: np.ndarray
    post: np.ndarray
    lower: float
    upper: float
    velocity_limit: float
    name: str = ""

    def __post_init__(self):
        if self.kind not in JOINT_KINDS:
            raise KinematicsError(f"joint {self.name!r}: unknown joint type {self.kind!r}; use one of {JOINT_KINDS}")
        axis = _finite(f"joint {self.name!r} axis", self.axis, (3,))
        if np.linalg.norm(axis) < 1e-12:
            raise KinematicsError(f"joint {self.name!r}: axis must not be zero")
        object.__setattr__(self, "axis", tuple(axis / np.linalg.norm(axis)))
        object.__setattr__(self, "pre", _finite(f"joint {self.name!r} pre", self.pre, (4, 4)))
        object.__setattr__(self, "post", _finite(f"joint {self.name!r} post", self.post, (4, 4)))
        if not (self.lower <= self.upper) or not self.velocity_limit > 0:
            raise KinematicsError(f"joint {self.name!r}: need lower <= upper and velocity_limit > 0")

    def motions(self, values) -> np.ndarray:
        """The joint's motion for many values, (T,) -> (T, 4, 4)."""
        values = np.asarray(values, dtype=np.float64)
        axis = np.asarray(self.axis)
        out = np.broadcast_to(np.eye(4), (len(values), 4, 4)).copy()
        if self.kind != "revolute":
            out[:, :3, 3] = values[:, None] * axis
            return out
        x, y, z = axis
        if x == 0.0 and y == 0.0 and z == 1.0:  # the same numbers rot_z gives
            c, s = np.cos(values), np.sin(values)
            out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
            return out
        for row, value in enumerate(values):  # rare (URDF axes): exactly rotation_about's arithmetic
            out[row] = rotation_about(axis, value)
        return out

    def transform(self, q: float) -> np.ndarray:
        axis = np.asarray(self.axis)
        motion = rotation_about(axis, q) if self.kind == "revolute" else translation(axis * q)
        return self.pre @ motion @ self.post


class KinematicChain:
    """A serial chain of joints from a base pose to the flange, with a separate tool transform.

    ``fk(q)`` is the flange (last joint frame) in the world; ``tool_pose(q) = fk(q) @ tool``
    is the gripper tip, whose length the ``tool`` transform holds.
    """

    def __init__(self, joints: list, *, base=None, tool=None, name: str = "arm"):
        if not joints:
            raise KinematicsError("a chain needs at least one joint")
        self.joints = list(joints)
        self.base = np.eye(4) if base is None else _finite("base", base, (4, 4))
        self.tool = np.eye(4) if tool is None else _finite("tool", tool, (4, 4))
        self.name = name
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        self.velocity_limits = np.array([j.velocity_limit for j in self.joints])

    @classmethod
    def from_dh(cls, rows, *, kinds=None, lower=None, upper=None, velocity_limits=None, base=None, tool=None,
                name: str = "arm") -> KinematicChain:
        """A chain from standard DH rows (n, 4): a [m], alpha [rad], d [m], theta offset [rad]."""
        table = np.asarray(rows, dtype=np.float64)
        if table.ndim != 2 or table.shape[1] != 4 or len(table) == 0:
            raise KinematicsError(f"a DH table must have shape (n, 4) (a, alpha, d, theta offset), got {table.shape}")
        _finite("DH table", table, None)
        n = len(table)
        kinds = kinds or ["revolute"] * n
        lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
        upper = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
        velocity_limits = np.full(n, np.inf) if velocity_limits is None else np.asarray(velocity_limits, float)
        if not (len(kinds) == len(lower) == len(upper) == len(velocity_limits) == n):
            raise KinematicsError(f"kinds and limits must have one entry per DH row ({n})")
        joints = []
        for k, (a, alpha, d, offset) in enumerate(table):
            post = rot_z(offset) @ translation((0, 0, d)) @ translation((a, 0, 0)) @ rot_x(alpha)
            joints.append(Joint(kinds[k], (0.0, 0.0, 1.0), np.eye(4), post, float(lower[k]), float(upper[k]),
                                float(velocity_limits[k]), name=f"joint{k + 1}"))
        return cls(joints, base=base, tool=tool, name=name)

    @property
    def dof(self) -> int:
        return len(self.joints)

    def _check_q(self, q) -> np.ndarray:
        return _finite("q", q, (self.dof,))

    def frames(self, q) -> list:
        """World poses (4x4) of the base and of every joint frame after its motion, length dof + 1."""
        q = self._check_q(q)
        poses = [self.base]
        for joint, value in zip(self.joints, q, strict=True):
            poses.append(poses[-1] @ joint.transform(value))
        return poses

    def tool_poses(self, qs) -> np.ndarray:
        """Tool poses for many joint vectors at once, (T, dof) -> (T, 4, 4): one batched product per joint."""
        qs = _finite("qs", qs, None)
        if qs.ndim != 2 or qs.shape[1] != self.dof:
            raise KinematicsError(f"qs must have shape (T, {self.dof}), got {qs.shape}")
        poses = np.broadcast_to(self.base, (len(qs), 4, 4)).copy()
        for joint, values in zip(self.joints, qs.T, strict=True):
            poses = poses @ ((joint.pre @ joint.motions(values)) @ joint.post)  # as transform() associates
        return poses @ self.tool

    def fk(self, q) -> np.ndarray:
        """Flange pose in the world frame (4x4)."""
        return self.frames(q)[-1]

    def tool_pose(self, q) -> np.ndarray:
        """Tool (gripper tip) pose in the world frame: ``fk(q) @ tool``."""
        return self.fk(q) @ self.tool

    def jacobian(self, q, *, tool: bool = True) -> np.ndarray:
        """Geometric Jacobian (6, dof): rows 0-2 linear [m], 3-5 angular [rad] velocity of the tool (or flange)."""
        q = self._check_q(q)
        pose = self.base
        end = self.tool_pose(q) if tool else self.fk(q)
        point = end[:3, 3]
        columns = []
        for joint, value in zip(self.joints, q, strict=True):
            moving = pose @ joint.pre  # the frame the joint moves in
            axis = moving[:3, :3] @ np.asarray(joint.axis)
            if joint.kind == "revolute":
                columns.append(np.concatenate([cross3(axis, point - moving[:3, 3]), axis]))
            else:
                columns.append(np.concatenate([axis, np.zeros(3)]))
            pose = pose @ joint.transform(value)
        return np.stack(columns, axis=1)

    def ik(self, target, q0=None, *, restarts: int = 8, position_tolerance: float = 1e-4,
           rotation_tolerance: float = 1e-3, iterations: int = 200, damping: float = 0.05, seed: int = 0,
           tool: bool = True) -> np.ndarray:
        """Joint angles placing the tool (or flange) at ``target``: a 4x4 pose or a position (3,).

        Damped least squares (damping ``damping`` far from the target, shrinking with the error),
        joint limits respected (steps are clipped to them), from ``q0`` and
        then ``restarts`` random starts within the limits. Raises UnreachableTarget with the best
        solution's distance when no start reaches the tolerances.
        """
        target = _finite("target", target, None)
        if target.shape not in ((4, 4), (3,)):
            raise KinematicsError(f"target must be a 4x4 pose or a position (3,), got shape {target.shape}")
        _finite("target", target, None)
        full_pose = target.shape == (4, 4)
        goal = target[:3, 3] if full_pose else target
        return self.follow(goal[None], target[:3, :3] if full_pose else None, q0, restarts=restarts,
                           position_tolerance=position_tolerance, rotation_tolerance=rotation_tolerance,
                           iterations=iterations, damping=damping, seed=seed, tool=tool)[0]

    def follow(self, positions, rotation=None, q0=None, *, restarts: int = 0, position_tolerance: float = 1e-4,
               rotation_tolerance: float = 1e-3, iterations: int = 200, damping: float = 0.05, seed: int = 0,
               tool: bool = True) -> np.ndarray:
        """IK for a sequence of tool positions (S, 3) [m], each solve from the previous solution: (S, dof).

        ``rotation`` (3x3) is the tool orientation held at every target (None: position only). The
        first solve starts from ``q0`` (default mid-range); each target then also tries ``restarts``
        random starts within the limits (seeded by ``seed``) if that fails. One Warp kernel launch on
        the CPU walks all targets (the solves are sequential). Raises UnreachableTarget for the first
        target no start reaches, with the best solution's distance.
        """
        _number("restarts", restarts, low=0, integer=True)
        _number("iterations", iterations, low=1, integer=True)
        _number("position_tolerance", position_tolerance, low=0.0, strict=True)
        _number("rotation_tolerance", rotation_tolerance, low=0.0, strict=True)
        _number("damping", damping, low=0.0)
        _number("seed", seed, low=0, integer=True)
        positions = _finite("positions", positions, None)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
            raise KinematicsError(f"positions must have shape (S, 3) with S >= 1, got {positions.shape}")
        full_pose = rotation is not None
        rotation = np.eye(3) if rotation is None else _finite("rotation", rotation, (3, 3))
        if self.dof > kinematics.MAX_DOF:
            raise KinematicsError(f"{self.name}: IK handles chains of up to {kinematics.MAX_DOF} joints, "
                                  f"this one has {self.dof}")
        rng = np.random.default_rng(seed)
        low = np.where(np.isfinite(self.lower), self.lower, -np.pi)
        high = np.where(np.isfinite(self.upper), self.upper, np.pi)
        q_start = self._check_q(q0) if q0 is not None else 0.5 * (low + high)
        starts = np.array([rng.uniform(low, high) for _ in range(restarts)]).reshape(restarts, self.dof)
        settings = kinematics.Settings()
        settings.position_tolerance = float(position_tolerance)
        settings.rotation_tolerance = float(rotation_tolerance)
        settings.iterations = int(iterations)
        settings.damping = float(damping)
        settings.full_pose = int(full_pose)
        device = "cpu"  # a few hundred sequential 6x6 solves: host planning, not worth a GPU launch
        q_out = wp.zeros((len(positions), self.dof), dtype=wp.float64, device=device)
        failed_at = wp.zeros(1, dtype=wp.int32, device=device)
        best_errors = wp.zeros(2, dtype=wp.float64, device=device)
        best_q = wp.zeros(self.dof, dtype=wp.float64, device=device)
        wp.launch(kinematics.follow_targets, dim=1,
                  inputs=[self._kernel_chain(tool), settings, wp.array(q_start, dtype=wp.float64, device=device),
                          wp.array(starts, dtype=wp.float64, device=device),
                          wp.array(positions, dtype=wp.vec3d, device=device), wp.mat33d(*rotation.reshape(-1))],
                  outputs=[q_out, failed_at, best_errors, best_q], device=device)
        failed = int(failed_at.numpy()[0])
        if failed < 0:
            return q_out.numpy()
        p_err, r_err = (float(e) for e in best_errors.numpy())
        what = f"{p_err:.4g} m" + (f" and {r_err:.4g} rad" if full_pose else "")
        where = f"target {failed} of {len(positions)}: " if len(positions) > 1 else ""
        raise UnreachableTarget(
            f"{self.name}: {where}no joint vector within its limits reaches the target; the best found is {what} "
            f"away (tolerances {position_tolerance} m, {rotation_tolerance} rad)",
            position_error=p_err, rotation_error=r_err if full_pose else 0.0, best_q=best_q.numpy(),
        )

    def _kernel_chain(self, tool: bool):
        """This chain as the IK kernel's struct (on the CPU); joints are fixed, base and tool read now."""
        joints = getattr(self, "_kernel_joints", None)
        if joints is None or joints[0] is not self.joints:
            def array(values, dtype):
                return wp.array(np.asarray(values), dtype=dtype, device="cpu")

            joints = (self.joints, {
                "pre": array([j.pre for j in self.joints], wp.mat44d),
                "post": array([j.post for j in self.joints], wp.mat44d),
                "axis": array([j.axis for j in self.joints], wp.vec3d),
                "revolute": array([int(j.kind == "revolute") for j in self.joints], wp.int32),
                "lower": array(self.lower, wp.float64),
                "upper": array(self.upper, wp.float64),
            })
            self._kernel_joints = joints
        chain = kinematics.Chain()
        chain.dof = self.dof
        for name, value in joints[1].items():
            setattr(chain, name, value)
        chain.base = wp.mat44d(*np.asarray(self.base, dtype=np.float64).reshape(-1))
        chain.tool = wp.mat44d(*(np.asarray(self.tool if tool else np.eye(4), dtype=np.float64).reshape(-1)))
        return chain
