"""Grippers on robot arms: close on cloth particles, carry them with the tool, release them.

A Gripper is a description; what a run changes (the particles it holds, their offsets, whether it
has opened) is a ``GripperState`` per world kept by the Simulator (warp_cloth.gripper_state), so one
Gripper may be run any number of times.

A closed gripper holds particles kinematically (inverse mass 0). Between two frames each held
particle moves at constant velocity, so at every frame it sits exactly at its grasp offset in the
tool frame (``tool_pose(q(t)) @ offset``); within a frame it follows the chord. Opening restores
the particles' masses and leaves them with the gripper's velocity.
"""

from __future__ import annotations

import numpy as np

from ._validate import check_int, check_text, positive_float
from .errors import ConfigurationError
from .robots import JointTrajectory, KinematicChain

__all__ = ["Gripper"]


class Gripper:
    """A gripper at ``arm``'s tool frame, moving along ``trajectory`` (a JointTrajectory): a description.

    Args:
        arm: the KinematicChain carrying it (its ``tool`` transform is the gripper's length).
        trajectory: the arm's joint motion; time 0 is the start of the run.
        close_at, open_at: times [s] it closes and opens (None: never opens).
        radius: it takes the particles within this distance [m] of the tool tip, or
        particles: these particles (indices or the cloth's point names) instead, or
        nearest: the ``nearest`` particles to the tip.
    """

    def __init__(self, arm: KinematicChain, trajectory: JointTrajectory, *, close_at: float = 0.0,
                 open_at: float | None = None, radius: float = 0.02, particles=None, nearest: int | None = None,
                 name: str = "gripper"):
        if not isinstance(arm, KinematicChain):
            raise ConfigurationError(f"arm must be a KinematicChain (wc.robots.UR5(), ...), got {type(arm).__name__}")
        if not isinstance(trajectory, JointTrajectory) or trajectory.joint_values.shape[1] != arm.dof:
            raise ConfigurationError(f"trajectory must be a JointTrajectory of the arm's {arm.dof} joints")
        self.arm = arm
        self.trajectory = trajectory
        self.close_at = positive_float("close_at", close_at, allow_zero=True)
        self.open_at = None if open_at is None else positive_float("open_at", open_at)
        if self.open_at is not None and self.open_at <= self.close_at:
            raise ConfigurationError(f"open_at ({open_at}) must come after close_at ({close_at})")
        self.radius = positive_float("radius", radius)
        self.particles = particles
        self.nearest = None if nearest is None else check_int("nearest", nearest, low=1)
        if particles is not None and nearest is not None:
            raise ConfigurationError("give particles or nearest, not both (the gripper takes one or the other)")
        if particles is not None:
            self._check_particles(particles)
        self.name = check_text("name", name)

    @staticmethod
    def _check_particles(particles) -> None:
        """Point names or integer indices, at least one (the cloth checks the range when it closes)."""
        items = [particles] if isinstance(particles, (str, int, float, bool, np.generic)) else list(
            np.asarray(particles, dtype=object).reshape(-1))
        if not items:
            raise ConfigurationError("particles is empty: name at least one particle (an index or a point name)")
        for item in items:
            if isinstance(item, (bool, np.bool_)) or not isinstance(item, (str, int, np.integer)) or (
                    not isinstance(item, str) and item < 0):
                raise ConfigurationError(f"particles must be point names or integer indices >= 0, got {item!r}")

    def __getattr__(self, name: str):
        # Only reached for attributes it does not have: point the old run-state names at their new home.
        if name in ("held", "offsets", "released"):
            raise AttributeError(f"a Gripper is a description and has no {name!r}: its run state is in the "
                                 "Simulator, sim.gripper_states[world][k] (gripper k of that world's scene)")
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def tool_pose(self, t: float) -> np.ndarray:
        """The gripper tip's world pose (4x4) at time t [s]."""
        return self.arm.tool_pose(self.trajectory.q(t))

    def tool_poses(self, times) -> np.ndarray:
        """The tip's world poses at many times [s] in one batched pass, shape (T, 4, 4)."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        return self.arm.tool_poses(self.trajectory.q_many(times))

    def choose(self, cloth, positions: np.ndarray, t: float, pose: np.ndarray | None = None) -> np.ndarray:
        """The particles it closes on at time t: named, nearest, or within its radius of the tip.

        ``positions``: the cloth's particles [m], (n, 3); ``pose``: its tool pose at t (default ``tool_pose(t)``).
        """
        tip = (self.tool_pose(t) if pose is None else pose)[:3, 3]
        if self.particles is not None:
            chosen = cloth.indices(self.particles, f"{self.name} particles")
            if chosen.size == 0 or chosen.min() < 0 or chosen.max() >= cloth.particle_count:
                raise ConfigurationError(f"{self.name}: particles {self.particles!r} are not on the cloth")
            return chosen
        distance = np.linalg.norm(positions - tip, axis=1)
        if self.nearest is not None:
            return np.argsort(distance)[: self.nearest]
        chosen = np.flatnonzero(distance <= self.radius)
        if chosen.size == 0:
            raise ConfigurationError(
                f"{self.name} closes on no particle: the nearest is {distance.min():.4g} m from its tip at t = {t:g} s "
                f"(radius {self.radius} m); move the arm, raise the radius, or name the particles"
            )
        return chosen
