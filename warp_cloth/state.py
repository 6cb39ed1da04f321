"""State (what a step changes) and Control (what the outside world imposes), built by ``model.state()``
and ``model.control()``; every field is a device array, so a captured CUDA graph sees updates."""

from __future__ import annotations

import numpy as np
import warp as wp

from ._validate import finite_vector
from .errors import ConfigurationError
from .kernels.particles import ControlInputs

__all__ = ["Control", "State"]


class State:
    """What a step changes: particle positions and velocities, and the colliders' poses.

    Build with ``model.state()``, which places the colliders too.
    Two States are swapped every substep: a step reads one and writes the other.
    """

    def __init__(self, positions: np.ndarray, device, collider_poses=None):
        self.x = wp.array(positions, dtype=wp.vec3, device=device)
        """Particle positions [m], shape [particle_count], vec3."""
        self.v = wp.zeros(len(positions), dtype=wp.vec3, device=device)
        """Particle velocities [m s^-1], shape [particle_count], vec3."""
        self.collider_pose = None
        """Each collider's pose (world from body), shape [collider_count], transform; None without colliders."""
        if collider_poses is not None and len(collider_poses):
            self.collider_pose = wp.array(collider_poses, dtype=wp.transform, device=device)


class Control:
    """What the outside world imposes this step, kept in device arrays so a captured graph sees updates.

    Build with ``model.control(wind)``, which starts from the Model's inverse masses and colliders.
    """

    def __init__(self, wind, particle_count: int, device, *, inv_mass, collider_count: int = 0):
        self.wind = wp.array([wind], dtype=wp.vec3, device=device)
        """Air velocity [m s^-1], shape [1], vec3."""
        self.pin_velocity = wp.zeros(particle_count, dtype=wp.vec3, device=device)
        """Velocity [m s^-1] of each pinned particle (grippers moving them), shape [particle_count], vec3."""
        inv_mass = np.asarray(inv_mass, dtype=np.float32)
        if inv_mass.shape != (particle_count,):
            raise ConfigurationError(f"inv_mass must have shape ({particle_count},), got {inv_mass.shape}")
        self.inv_mass = wp.array(np.asarray(inv_mass, dtype=np.float32), dtype=float, device=device)
        """Inverse masses this step [kg^-1], shape [particle_count], float: the Model's, with 0 for particles
        a gripper holds or a frozen world's; the solver reads these, never the Model's."""
        self.collider_linear_velocity = None
        """Each collider's linear velocity this frame [m s^-1], shape [collider_count], vec3; None without colliders."""
        self.collider_angular_velocity = None
        """Each collider's angular velocity this frame [rad s^-1], shape [collider_count], vec3."""
        if collider_count:
            self.collider_linear_velocity = wp.zeros(collider_count, dtype=wp.vec3, device=device)
            self.collider_angular_velocity = wp.zeros(collider_count, dtype=wp.vec3, device=device)
        self.inputs = ControlInputs()
        """The same arrays as the struct the kernels take."""
        self.inputs.wind = self.wind
        self.inputs.pin_velocity = self.pin_velocity
        self.inputs.inv_mass = self.inv_mass

    def set_wind(self, wind) -> None:
        """Change the air velocity [m s^-1] from the next step on (captured graphs see it too)."""
        self.wind.assign(np.asarray([finite_vector("wind", wind)], dtype=np.float32))
