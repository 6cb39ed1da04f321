"""Gripper paths: Cartesian lines and arcs at given speeds, turned into joint trajectories.

A path starts at the tool's pose for the start joints and is a sequence of segments, each
travelled at its speed [m/s]. The tool keeps the start orientation along the path (a 5-axis arm
such as the RV-M1 follows the position alone). The joint trajectory samples the path every
``sample_length`` metres, solves IK at each sample from the previous solution, then times each
interval by the slower of the path speed and every joint's velocity limit. So no joint ever
exceeds its limit; ``q(t)`` interpolates linearly in time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chain import KinematicChain, KinematicsError, _finite, _number

__all__ = ["Arc", "JointTrajectory", "Line"]


@dataclass(frozen=True)
class Line:
    """A straight segment to ``end`` (3,) [m] at ``speed`` [m/s]."""

    end: tuple
    speed: float

    def __post_init__(self):
        _finite("Line end", self.end, (3,))
        _number("Line speed", self.speed, low=0.0, strict=True)

    def points(self, start: np.ndarray, count: int) -> np.ndarray:
        t = np.linspace(0.0, 1.0, count + 1)[1:, None]
        return start + t * (np.asarray(self.end) - start)

    def length(self, start: np.ndarray) -> float:
        return float(np.linalg.norm(np.asarray(self.end) - start))


@dataclass(frozen=True)
class Arc:
    """A circular arc about ``center`` (3,) [m] to ``end`` (3,), the shorter way unless ``turn`` [rad] is set.

    The arc lies in the plane of start, centre and end; ``end`` must be as far from the centre as
    the start is. ``turn`` (0 < turn < 2 pi) sets the angle swept, for arcs of pi or more, with
    ``normal`` (3,) giving the plane and direction (right hand) when start, centre, end are in line.
    """

    center: tuple
    end: tuple
    speed: float
    turn: float | None = None
    normal: tuple | None = None

    def __post_init__(self):
        _finite("Arc center", self.center, (3,))
        _finite("Arc end", self.end, (3,))
        _number("Arc speed", self.speed, low=0.0, strict=True)
        if self.turn is not None and not 0.0 < _number("Arc turn", self.turn) < 2.0 * np.pi:
            raise KinematicsError(f"Arc turn must be in (0, 2 pi) rad, got {self.turn!r}")
        if self.normal is not None:
            _finite("Arc normal", self.normal, (3,))

    def _geometry(self, start: np.ndarray):
        c = np.asarray(self.center, dtype=np.float64)
        u, w = start - c, np.asarray(self.end, dtype=np.float64) - c
        radius = np.linalg.norm(u)
        if radius < 1e-9 or abs(np.linalg.norm(w) - radius) > 1e-6 * max(radius, 1.0):
            raise KinematicsError("an arc's end must be as far from its centre as its start (and not at the centre)")
        normal = np.cross(u, w) if self.normal is None else np.asarray(self.normal, dtype=np.float64)
        if np.linalg.norm(normal) < 1e-12:
            raise KinematicsError("start, centre and end of the arc are in line: give its normal")
        normal = normal / np.linalg.norm(normal)
        cosine = np.clip(np.dot(u, w) / (radius * radius), -1.0, 1.0)
        angle = self.turn if self.turn is not None else float(np.arccos(cosine))
        if np.dot(np.cross(u, w), normal) < 0 and self.turn is None:
            angle = 2 * np.pi - angle
        return c, u, normal, radius, angle

    def points(self, start: np.ndarray, count: int) -> np.ndarray:
        c, u, normal, _, angle = self._geometry(start)
        v = np.cross(normal, u)
        t = np.linspace(0.0, angle, count + 1)[1:, None]
        return c + np.cos(t) * u + np.sin(t) * v

    def length(self, start: np.ndarray) -> float:
        _, _, _, radius, angle = self._geometry(start)
        return float(radius * angle)


class JointTrajectory:
    """Joint values ``q`` (k, dof) at times ``t`` (k,) [s]; ``q(t)`` interpolates linearly, holding the ends."""

    def __init__(self, times, joint_values, arm: KinematicChain | None = None):
        self.times = _finite("times", times, None)
        self.joint_values = _finite("joint_values", joint_values, None)
        if self.joint_values.ndim != 2:
            raise KinematicsError(f"joint_values must have shape (k, dof), got {self.joint_values.shape}")
        self.arm = arm
        if self.times.ndim != 1 or np.any(np.diff(self.times) <= 0) or len(self.times) != len(self.joint_values):
            raise KinematicsError("a trajectory needs strictly increasing times, one per joint vector")

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def q(self, t: float) -> np.ndarray:
        """Joint vector at time t [s]."""
        t = float(np.clip(t, self.times[0], self.times[-1]))
        return np.array([np.interp(t, self.times, column) for column in self.joint_values.T])

    def q_many(self, times) -> np.ndarray:
        """Joint vectors at many times [s], shape (T, dof)."""
        t = np.clip(np.asarray(times, dtype=np.float64).reshape(-1), self.times[0], self.times[-1])
        return np.stack([np.interp(t, self.times, column) for column in self.joint_values.T], axis=1)

    def joint_speeds(self) -> np.ndarray:
        """Joint speed [rad/s or m/s] on each interval, (k - 1, dof)."""
        return np.diff(self.joint_values, axis=0) / np.diff(self.times)[:, None]

    @classmethod
    def from_path(cls, arm: KinematicChain, q_start, segments: list, *, sample_length: float = 0.005,
                  orientation: bool = True) -> JointTrajectory:
        """Follow ``segments`` (Line, Arc) from the tool pose at ``q_start``; see the module docstring.

        ``orientation=False`` follows the position only (the default for arms with fewer than 6 joints).
        """
        q = _finite("q_start", q_start, (arm.dof,))
        _number("sample_length", sample_length, low=0.0, strict=True)
        if not segments:
            raise KinematicsError("a path needs at least one segment")
        keep_orientation = orientation and arm.dof >= 6
        start_pose = arm.tool_pose(q)
        position = start_pose[:3, 3]
        points, nominal = [], []
        for segment in segments:
            if not segment.speed > 0:
                raise KinematicsError(f"segment speed must be > 0 m/s, got {segment.speed}")
            length = segment.length(position)
            count = max(1, int(np.ceil(length / sample_length)))
            points.append(segment.points(position, count))
            nominal += [(length / count) / segment.speed] * count
            position = np.asarray(segment.points(position, 1)[-1])
        # One kernel launch solves every sample in order, each from the previous solution.
        solved = arm.follow(np.concatenate(points), start_pose[:3, :3] if keep_orientation else None, q0=q)
        values = np.concatenate([q[None], solved])
        needed = np.max(np.abs(np.diff(values, axis=0)) / arm.velocity_limits, axis=1)
        times = np.concatenate([[0.0], np.cumsum(np.maximum(np.maximum(nominal, needed), 1e-9))])
        return cls(times, values, arm)
