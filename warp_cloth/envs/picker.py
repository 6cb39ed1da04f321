"""Pickers: virtual points that pick a cloth particle, carry it and let it go, in every world at once.

SoftGym's ``Picker.step`` (softgym/action_space/action_space.py) teleports the picked particle by
the picker's displacement and gives it infinite mass. Here a picked particle gets inverse mass 0 in
``sim.control.inv_mass`` and, for each frame, the pin velocity that carries it by the picker's
displacement over that frame's substeps; letting go restores its free inverse mass (it keeps the
picker's last velocity). Nothing else changes, so a Simulator is built once per environment and
pickers act in any world without touching another.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Pickers"]


class Pickers:
    """P pickers in each of W worlds of one Simulator (host-side run state).

    position: (W, P, 3) float64 [m]; held: (W, P) int64, the world-local particle each holds, -1 none.
    ``reach`` [m]: a picker picks the nearest particle within this distance (SoftGym: picker
    threshold + picker radius + particle radius).
    """

    def __init__(self, sim, count: int, reach: float, frame_substeps: int):
        self.sim = sim
        self.count = count
        self.reach = float(reach)
        self.frame_substeps = int(frame_substeps)
        self.frame_time = self.frame_substeps * sim.dt
        worlds = sim.world_count
        self.position = np.zeros((worlds, count, 3))
        self.held = np.full((worlds, count), -1, dtype=np.int64)

    @property
    def worlds(self) -> int:
        return self.position.shape[0]

    def reset_world(self, world: int, positions: np.ndarray) -> None:
        """Let go of world ``world``'s particles and park its pickers at ``positions`` (P, 3) [m]."""
        self.release(world, np.ones(self.count, dtype=bool))
        self.position[world] = positions

    def release(self, world: int, which: np.ndarray) -> None:
        """Let go of the particles held by world ``world``'s pickers where ``which`` (P,) is True."""
        sim = self.sim
        n = sim.world_particles
        for k in np.flatnonzero(which & (self.held[world] >= 0)):
            particle = world * n + int(self.held[world, k])
            self.held[world, k] = -1
            if world not in sim.failed:  # a frozen world keeps its particles pinned
                sim._set_inverse_mass(np.array([particle]), sim.model.free_inv_mass[particle])

    def pick(self, world: int, picker: int, particle: int) -> None:
        """Hold world-local ``particle`` with ``picker`` (inverse mass 0 from now on)."""
        self.held[world, picker] = particle
        self.sim._set_inverse_mass(np.array([world * self.sim.world_particles + particle]), 0.0)

    def pick_nearest(self, wants: np.ndarray, positions: np.ndarray) -> None:
        """Pickers that want to pick (W, P) and hold nothing take their nearest particle within reach.

        As SoftGym's ``Picker.step``: a particle another picker of that world holds is not taken.
        ``positions``: every world's particles (W n, 3) [m].
        """
        n = self.sim.world_particles
        for world, k in zip(*np.nonzero(wants & (self.held < 0)), strict=True):
            if world in self.sim.failed:
                continue
            x = positions[world * n:(world + 1) * n]
            distance = np.linalg.norm(x - self.position[world, k], axis=1)
            distance[self.held[world][self.held[world] >= 0]] = np.inf
            nearest = int(np.argmin(distance))
            if distance[nearest] <= self.reach:
                self.pick(world, k, nearest)

    def move(self, end: np.ndarray, frames: int, wants: np.ndarray | None = None, on_frame=None) -> None:
        """Move every picker in a straight line to ``end`` (W, P, 3) [m] over ``frames`` frames, carrying
        what it holds; where ``wants`` (W, P) is True a picker holding nothing picks on the way (checked
        at the start of each frame, as SoftGym's ``PickerPickPlace.step`` does at each of its moves)."""
        sim = self.sim
        start = self.position.copy()
        n = sim.world_particles
        rows = np.arange(self.worlds)[:, None] * n
        for frame in range(frames):
            here = start + (end - start) * (frame / frames)
            there = start + (end - start) * ((frame + 1) / frames)
            self.position = here
            if wants is not None and np.any(wants & (self.held < 0)):
                self.pick_nearest(wants, sim.positions())
            velocity = sim.control.pin_velocity.numpy().copy()
            holding = (self.held >= 0) & self._live()
            if np.any(holding):
                particles = (rows + self.held)[holding]
                velocity[particles] = ((there - here) / self.frame_time)[holding]
            sim.control.pin_velocity.assign(velocity)
            sim.step(self.frame_substeps)
            if on_frame is not None:
                on_frame()
        self.position = end.copy()
        self.stop()
        sim.check()

    def _live(self) -> np.ndarray:
        """(W, 1) True for worlds still running (a frozen world's particles stay where it froze them)."""
        live = np.ones((self.worlds, 1), dtype=bool)
        live[list(self.sim.failed)] = False
        return live

    def stop(self) -> None:
        """Zero the pin velocity of every held particle (they stay where they are until moved)."""
        velocity = self.sim.control.pin_velocity.numpy().copy()
        holding = (self.held >= 0) & self._live()
        if np.any(holding):
            rows = np.arange(self.worlds)[:, None] * self.sim.world_particles
            velocity[(rows + self.held)[holding]] = 0.0
        self.sim.control.pin_velocity.assign(velocity)

    def settle(self, frames: int) -> None:
        """Let the cloth move for ``frames`` frames with the pickers still."""
        self.stop()
        for _ in range(frames):
            self.sim.step(self.frame_substeps)
        self.sim.check()
