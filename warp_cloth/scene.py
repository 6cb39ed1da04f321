"""A scene: one cloth, the world around it (gravity, ground/table plane, wind) and its pins."""

from __future__ import annotations

import numpy as np

from ._validate import check_bool, check_number, finite_vector, particle_indices, positive_float
from .cloth import Cloth
from .errors import ConfigurationError

__all__ = ["Scene"]


class Scene:
    """What is simulated: a cloth, gravity [m s^-2], an optional ground plane, wind, pinned particles.

    Args:
        cloth: the Cloth.
        gravity: acceleration [m s^-2], 3 numbers.
        ground: add the plane ``z = ground_height`` (a floor or a table top) with Coulomb friction.
        ground_height: height of that plane [m].
        ground_friction: Coulomb friction coefficient (dimensionless, >= 0).
        wind: air velocity [m s^-1]; it pulls the cloth through ``Material.air_damping``.
        table: a collider (usually ``colliders.Box``) standing for the table, so the cloth can hang
            over its edge; it is the first of ``colliders``.
        colliders: further obstacles (``warp_cloth.colliders``); more with ``add_collider``.
    """

    def __init__(
        self,
        cloth: Cloth,
        *,
        gravity=(0.0, 0.0, -9.81),
        ground: bool = False,
        ground_height: float = 0.0,
        ground_friction: float = 0.5,
        wind=(0.0, 0.0, 0.0),
        table=None,
        colliders=(),
    ):
        if not isinstance(cloth, Cloth):
            raise ConfigurationError(f"cloth must be a warp_cloth.Cloth, got {type(cloth).__name__}")
        self.cloth = cloth
        self.gravity = finite_vector("gravity", gravity)
        self.ground = check_bool("ground", ground)
        self.ground_height = check_number("ground_height", ground_height)
        self.ground_friction = positive_float("ground_friction", ground_friction, allow_zero=True)
        self.wind = finite_vector("wind", wind)
        self._pinned = np.zeros(cloth.particle_count, dtype=bool)
        self.grippers = []
        """Grippers on robot arms (warp_cloth.grippers.Gripper), driven by Simulator.run."""
        self.colliders = []
        """Obstacles (warp_cloth.colliders), read when a Simulator is built."""
        self.table = table
        if isinstance(colliders, (str, bytes)) or not hasattr(colliders, "__iter__"):
            raise ConfigurationError(f"colliders must be a list of warp_cloth.colliders objects, got {colliders!r}")
        for collider in ([] if table is None else [table]) + list(colliders):
            self._check_collider("table" if collider is table else "colliders", collider)
            self.colliders.append(collider)

    def add_collider(self, collider) -> Scene:
        """Add an obstacle (a ``warp_cloth.colliders`` Sphere, Box, Capsule or Mesh). Returns the scene."""
        self._check_collider("add_collider", collider)
        self.colliders.append(collider)
        return self

    @staticmethod
    def _check_collider(name: str, collider) -> None:
        from .colliders import Collider

        if not isinstance(collider, Collider):
            raise ConfigurationError(
                f"{name} takes a warp_cloth.colliders Sphere, Box, Capsule or Mesh, got {type(collider).__name__}"
            )

    def add_gripper(self, gripper) -> Scene:
        """Add a Gripper; it closes, carries and releases particles during ``Simulator.run``."""
        from .grippers import Gripper

        if not isinstance(gripper, Gripper):
            raise ConfigurationError(f"add_gripper takes a warp_cloth.grippers.Gripper, got {type(gripper).__name__}")
        self.grippers.append(gripper)
        return self

    def pin(self, indices) -> Scene:
        """Hold these particles fixed where they are (inverse mass 0). Returns the scene.

        ``indices``: particle indices and/or the cloth's point names (``scene.pin(["left_shoulder"])``).
        Pins are read when a Simulator is built from the scene.
        """
        self._pinned[self._chosen("pin indices", indices)] = True
        return self

    def unpin(self, indices) -> Scene:
        self._pinned[self._chosen("unpin indices", indices)] = False
        return self

    def _chosen(self, name: str, indices) -> np.ndarray:
        """Integer indices or point names, at least one; floats, booleans and unknown names are refused."""
        chosen = particle_indices(name, self.cloth.indices(indices, name), self.cloth.particle_count)
        if chosen.size == 0:
            raise ConfigurationError(f"{name} is empty: name at least one particle (an index or a point name)")
        return chosen

    @property
    def pinned(self) -> np.ndarray:
        """Indices of pinned particles, shape (p,)."""
        return np.flatnonzero(self._pinned)
