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

    def release(self, which: np.ndarray) -> None:
        """Let go of the particles held by the pickers where ``which`` (W, P) is True (one Control update)."""
        sim = self.sim
        letting_go = which & (self.held >= 0)
        if not letting_go.any():
            return
        rows = np.arange(self.worlds)[:, None] * sim.world_particles
        live = letting_go & self._live()  # a frozen world keeps its particles pinned
        particles = (rows + self.held)[live]
        self.held[letting_go] = -1
        if particles.size:
            sim._set_inverse_mass(particles, sim.model.free_inv_mass[particles])

    def hold(self, worlds, pickers, particles) -> None:
        """Picker ``pickers[i]`` of world ``worlds[i]`` holds its world-local ``particles[i]`` (inverse mass 0)."""
        worlds, pickers, particles = (np.asarray(a, dtype=np.int64).reshape(-1) for a in (worlds, pickers, particles))
        if worlds.size:
            self.held[worlds, pickers] = particles
            self.sim._set_inverse_mass(worlds * self.sim.world_particles + particles, 0.0)

    def pick_nearest(self, wants: np.ndarray, positions: np.ndarray) -> None:
        """Pickers that want to pick (W, P) and hold nothing take their nearest particle within reach.

        As SoftGym's ``Picker.step``, picker by picker: a particle another picker of that world
        holds is not taken. ``positions``: every world's particles (W n, 3) [m].
        """
        x = positions.reshape(self.worlds, -1, 3)
        worlds = np.arange(self.worlds)
        for k in range(self.count):
            looking = wants[:, k] & (self.held[:, k] < 0) & self._live()[:, 0]
            if not looking.any():
                continue
            distance = np.linalg.norm(x[looking] - self.position[looking, k][:, None, :], axis=2)
            for other in range(self.count):  # not a particle another picker holds
                held = self.held[looking, other]
                mine = held >= 0
                distance[np.flatnonzero(mine), held[mine]] = np.inf
            nearest = np.argmin(distance, axis=1)
            close = distance[np.arange(len(nearest)), nearest] <= self.reach
            self.hold(worlds[looking][close], np.full(int(close.sum()), k), nearest[close])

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
