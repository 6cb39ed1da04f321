"""Pickers: virtual points that pick a cloth particle, carry it and let it go, in every world at once.

SoftGym's ``Picker.step`` (softgym/action_space/action_space.py) teleports the picked particle by
the picker's displacement and gives it infinite mass. Here a picked particle gets inverse mass 0 in
``sim.control.inv_mass`` and, for each frame, the pin velocity that carries it by the picker's
displacement over that frame's substeps; letting go restores its free inverse mass (it keeps the
picker's last velocity). Nothing else changes, so a Simulator is built once per environment and
pickers act in any world without touching another.

The per-frame work runs on the Simulator's device (kernels/pickers.py): a frame writes only the held
particles' pin velocities, a pick searches every world's particles in two launches per picker and
reads back (W,) arrays, and a grasp or release writes only the particles it changes (the host copy
of ``Control.inv_mass`` is kept as the Simulator keeps it). No (W n) array crosses to the host.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels import pickers as kernels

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
        device = sim.device
        self._held = wp.zeros((worlds, count), dtype=wp.int32, device=device)  # the kernels' copies of held
        self._holding = wp.zeros((worlds, count), dtype=wp.int32, device=device)
        self._velocity = wp.zeros((worlds, count), dtype=wp.vec3, device=device)
        self._looking = wp.zeros(worlds, dtype=wp.int32, device=device)
        self._picker = wp.zeros(worlds, dtype=wp.vec3d, device=device)
        self._best = wp.zeros(worlds, dtype=wp.float64, device=device)
        self._not_a_number = wp.zeros(worlds, dtype=wp.int32, device=device)
        self._index = wp.zeros(worlds, dtype=wp.int32, device=device)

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
            self._set_inverse_mass(particles, sim.model.free_inv_mass[particles])

    def hold(self, worlds, pickers, particles) -> None:
        """Picker ``pickers[i]`` of world ``worlds[i]`` holds its world-local ``particles[i]`` (inverse mass 0)."""
        worlds, pickers, particles = (np.asarray(a, dtype=np.int64).reshape(-1) for a in (worlds, pickers, particles))
        if worlds.size:
            self.held[worlds, pickers] = particles
            self._set_inverse_mass(worlds * self.sim.world_particles + particles, 0.0)

    def _set_inverse_mass(self, particles: np.ndarray, inverse_mass) -> None:
        """``sim._set_inverse_mass`` writing only ``particles`` on the device (the rest already equals the
        host copy, which every change goes through)."""
        sim = self.sim
        sim._inv_mass_host[particles] = inverse_mass
        device = sim.device
        kernels.scatter_floats_launch(wp.array(particles.astype(np.int32), dtype=wp.int32, device=device),
                                      wp.array(sim._inv_mass_host[particles], dtype=float, device=device),
                                      sim.control.inv_mass)

    def pick_nearest(self, wants: np.ndarray) -> None:
        """Pickers that want to pick (W, P) and hold nothing take their nearest particle within reach.

        As SoftGym's ``Picker.step``, picker by picker: a particle another picker of that world
        holds is not taken. The search runs on the device over every world's particles (the distance
        and tie rule of ``np.linalg.norm`` and ``np.argmin``: kernels/pickers.py).
        """
        worlds = np.arange(self.worlds)
        sim = self.sim
        for k in range(self.count):
            looking = wants[:, k] & (self.held[:, k] < 0) & self._live()[:, 0]
            if not looking.any():
                continue
            self._looking.assign(looking.astype(np.int32))
            self._picker.assign(np.ascontiguousarray(self.position[:, k]))  # a column: copy it to one block
            self._held.assign(self.held.astype(np.int32))
            self._best.fill_(np.inf)
            self._not_a_number.zero_()
            self._index.fill_(kernels.NO_INDEX)
            kernels.nearest_launch(sim.state.x, sim.world_particles, self._looking, self._picker, self._held,
                                   self._best, self._not_a_number, self._index)
            close = looking & (self._not_a_number.numpy() == 0) & (self._best.numpy() <= self.reach)
            nearest = self._index.numpy().astype(np.int64)
            self.hold(worlds[close], np.full(int(close.sum()), k), nearest[close])

    def carry(self, velocity: np.ndarray) -> None:
        """Give every held particle of a running world its picker's ``velocity`` (W, P, 3) [m/s] as pin
        velocity (one launch; the other particles' pin velocities are left as they are)."""
        holding = (self.held >= 0) & self._live()
        if not np.any(holding):
            return
        self._holding.assign(np.where(holding, self.held, -1).astype(np.int32))
        self._velocity.assign(np.asarray(velocity, dtype=np.float64).astype(np.float32))
        kernels.held_velocities_launch(self._holding, self._velocity, self.sim.world_particles,
                                       self.sim.control.pin_velocity)

    def move(self, end: np.ndarray, frames: int, wants: np.ndarray | None = None, on_frame=None) -> None:
        """Move every picker in a straight line to ``end`` (W, P, 3) [m] over ``frames`` frames, carrying
        what it holds; where ``wants`` (W, P) is True a picker holding nothing picks on the way (checked
        at the start of each frame, as SoftGym's ``PickerPickPlace.step`` does at each of its moves)."""
        sim = self.sim
        start = self.position.copy()
        for frame in range(frames):
            here = start + (end - start) * (frame / frames)
            there = start + (end - start) * ((frame + 1) / frames)
            self.position = here
            if wants is not None and np.any(wants & (self.held < 0)):
                self.pick_nearest(wants)
            self.carry((there - here) / self.frame_time)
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
        self.carry(np.zeros(self.position.shape))

    def settle(self, frames: int) -> None:
        """Let the cloth move for ``frames`` frames with the pickers still."""
        self.stop()
        for _ in range(frames):
            self.sim.step(self.frame_substeps)
        self.sim.check()
