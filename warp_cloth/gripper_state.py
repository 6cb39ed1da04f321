"""Grippers' run state, and driving them frame by frame: what a run changes about each gripper.

A ``Gripper`` (warp_cloth.grippers) is a description: its arm, path, closing and opening times and
how it picks particles. Which particles it holds in each world, their offsets in its tool frame and
whether it has let go are run state: a ``GripperState`` per (world, gripper), kept by the Simulator
(``sim.gripper_states[world][k]`` for gripper k of ``sim.scenes[world]``). So one Scene or Task run
twice, or by two Simulators, or as several worlds of one batch, gives the same run each time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GripperDriver", "GripperState"]


def _no_particles() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


def _no_offsets() -> np.ndarray:
    return np.zeros((0, 3))


@dataclass
class GripperState:
    """One gripper's run state in one world (host-side numpy).

    held: the particles it holds now, indices into its world's particles, shape (k,), int64;
        empty while open.
    offsets: the held particles' positions in the tool frame when it closed [m], shape (k, 3),
        float64 (row form of ``R^T (x - p)`` for the tool pose (R, p)).
    released: True once it has opened; a gripper closes once and opens once.
    """

    held: np.ndarray = field(default_factory=_no_particles)
    offsets: np.ndarray = field(default_factory=_no_offsets)
    released: bool = False

    @property
    def closed(self) -> bool:
        """Whether it holds particles now."""
        return self.held.size > 0


class GripperDriver:
    """Every world's grippers in one Simulator: their GripperStates, and the tool poses of the run under way.

    The grippers are those of each scene when the Simulator was built. ``drive`` closes, opens and
    moves them before each frame: a closed gripper's particles get inverse mass 0 (in
    ``sim.control.inv_mass``) and the pin velocity that carries them along the chord to their place in
    the tool frame at the frame's end; opening restores their free inverse mass (particles the scene
    pins stay pinned) and leaves them with the gripper's last velocity.
    """

    def __init__(self, scenes: list, model):
        self.grippers = [list(scene.grippers) for scene in scenes]
        """Gripper k of world w: ``grippers[w][k]`` (descriptions, read, never written)."""
        self.states = [[GripperState() for _ in grippers] for grippers in self.grippers]
        """``states[w][k]``: the run state of gripper k in world w."""
        self.active = any(self.grippers)
        self._pinned = np.zeros(model.particle_count, dtype=bool)  # pinned by the scenes, for release
        self._pinned[model.pinned] = True
        self._poses: dict = {}  # id(gripper) -> {time [s]: tool pose (4, 4)} for this run's frame times

    def cache_poses(self, times) -> None:
        """Compute each gripper's tool pose at these times [s] (a run's frame times) in one batched pass."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        self._poses = {}
        for grippers in self.grippers:
            for gripper in grippers:
                if id(gripper) not in self._poses:
                    poses = gripper.tool_poses(times)
                    self._poses[id(gripper)] = dict(zip(times.tolist(), poses, strict=True))

    def tool_pose(self, gripper, t: float) -> np.ndarray:
        """``gripper``'s tip pose (4x4) at time t [s], from the cache when t is a frame time."""
        pose = self._poses.get(id(gripper), {}).get(float(t))
        return pose if pose is not None else gripper.tool_pose(t)

    def drive(self, sim, substeps: int) -> None:
        """Close, open and move the grippers for the coming ``substeps`` of ``sim`` (one readback of the positions)."""
        if substeps <= 0:
            return
        now, later = sim.time, sim.time + substeps * sim.dt
        x_all = sim.positions().astype(np.float64)
        velocities = sim.control.pin_velocity.numpy().copy()
        n = sim.world_particles
        for world, grippers in enumerate(self.grippers):
            if world in sim.failed or not grippers:
                continue
            offset = world * n
            x = x_all[offset:offset + n]
            for gripper, state in zip(grippers, self.states[world], strict=True):
                if state.closed and gripper.open_at is not None and gripper.open_at <= now + 0.5 * sim.dt:
                    held = offset + state.held
                    freed = held[~self._pinned[held]]
                    sim._set_inverse_mass(freed, sim.model.free_inv_mass[freed])
                    state.held, state.offsets, state.released = _no_particles(), _no_offsets(), True
                    continue
                if not state.closed and not state.released and gripper.close_at <= now + 0.5 * sim.dt:
                    pose = self.tool_pose(gripper, now)
                    state.held = gripper.choose(sim.scenes[world].cloth, x, now, pose=pose)
                    state.offsets = (x[state.held] - pose[:3, 3]) @ pose[:3, :3]  # R^T (x - p), row form
                    sim._set_inverse_mass(offset + state.held, 0.0)
                if state.closed:
                    pose = self.tool_pose(gripper, later)
                    targets = state.offsets @ pose[:3, :3].T + pose[:3, 3]
                    velocities[offset + state.held] = (targets - x[state.held]) / (later - now)
        sim.control.pin_velocity.assign(velocities.astype(np.float32))
