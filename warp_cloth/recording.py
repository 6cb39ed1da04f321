"""What ``Simulator.run`` records and reports: its frame schedule, kept frames, the arms' and colliders'
poses for USD, per-world metrics, device memory, and the RunResult it returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from ._validate import positive_float
from .errors import ConfigurationError

__all__ = ["FrameRecorder", "RunResult", "device_memory", "world_metrics"]


@dataclass
class RunResult:
    """What ``Simulator.run`` returns.

    ``metrics`` (a dict), ``frames`` (frames simulated), ``usd`` (the file written, if any) and,
    with ``keep_frames=True``, ``positions``: frame k's particle positions [m], (W n, 3) each,
    k = 0..frames. ``world_metrics``: one dict per world; ``failed``: world -> reason.
    """

    metrics: dict
    frames: int
    usd: str | None = None
    positions: list = field(default_factory=list)
    cloth: object = None
    world_metrics: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    scene_frames: object = None  # with keep_frames=True: what ``preview`` draws (vision.shading.SceneFrames)

    def preview(self, path, **options):
        """Draw the run (kept with ``keep_frames=True``) as ``path``: .gif or .mp4, or a .png contact sheet.

        The options (``frames``, ``camera``, ``width``, ``height``, ``fps``, ...) are those of
        ``warp_cloth.vision.write_preview``. With several worlds it draws world ``usd_world`` of the run.
        Returns the path written.
        """
        from .vision.preview import write_preview

        return write_preview(self, path, **options)

    def export_mesh(self, path, frame: int = -1, world: int = 0) -> None:
        """Write frame ``frame`` (default the last) of world ``world`` as a mesh file (.obj, .ply, .glb, ...)."""
        if not self.positions:
            raise ConfigurationError("this run kept no frames: run it with keep_frames=True")
        from .meshes import export_mesh

        n = self.cloth.particle_count
        export_mesh(path, self.cloth, self.positions[frame][world * n:(world + 1) * n])


class FrameRecorder:
    """One run of a Simulator: when its frames end, what it keeps of them, and the RunResult.

    ``targets[k]``: the substep count at the end of frame k + 1 (the substep nearest (k + 1) / fps);
    ``frame_times``: the simulated time [s] at frame 0..frame_count, summed exactly as ``Simulator.step``
    advances ``time``, so the grippers' pose cache finds them.
    """

    def __init__(self, sim, duration: float, fps: float, usd, keep_frames: bool, usd_world: int):
        self.sim = sim
        self.shown = sim._world_rows(usd_world)
        self.scene = sim.scenes[usd_world]
        duration = positive_float("duration", duration)
        self.fps = fps = positive_float("fps", fps)
        self.frame_count = round(duration * fps)
        if self.frame_count < 1:
            raise ConfigurationError(
                f"duration * fps must give at least one frame, got {duration} s at {fps} fps"
            )
        _fit_dt_to_run(sim, duration, fps)
        if usd is not None and not Path(usd).parent.is_dir():
            raise ConfigurationError(f"usd: directory {Path(usd).parent} does not exist")
        self.usd, self.keep_frames = usd, keep_frames
        self.record = usd is not None or keep_frames
        self.frames = [sim.positions()] if self.record else []
        self.arms = {}  # distinct arms carrying grippers -> their joint frames at every video frame
        for gripper in sim._grippers.grippers[usd_world]:
            self.arms.setdefault(id(gripper.arm), (gripper, []))
        self.poses = usd is not None or keep_frames  # the arms' and colliders' too (USD, preview)
        self.collider_poses = [[] for _ in self.scene.colliders] if self.poses else []
        if self.poses:
            self._record_poses(every_collider=True)
        self.start_step = sim.steps
        self.targets = [self.start_step + round(frame / (fps * sim.dt)) for frame in range(1, self.frame_count + 1)]
        if self.targets[-1] == self.start_step:
            raise ConfigurationError(
                f"this run would take zero steps (dt = {sim.dt:g} s, duration = {duration:g} s, fps = {fps:g}): "
                "use a smaller dt or a longer duration")
        self.frame_times, t, steps = [sim.time], sim.time, sim.steps
        for target in self.targets:
            t += (target - steps) * sim.dt
            steps = target
            self.frame_times.append(t)

    def _record_poses(self, every_collider: bool) -> None:
        for gripper, arm_frames in self.arms.values():
            arm_frames.append(gripper.arm.frames(gripper.trajectory.q(self.sim.time)))
        for collider, poses in zip(self.scene.colliders, self.collider_poses, strict=True):
            if every_collider or collider.moving:
                poses.append(collider.pose_at(self.sim.time))

    def frame_done(self) -> None:
        """Keep what this run keeps of the frame just simulated."""
        if self.record:
            self.frames.append(self.sim.positions())
        if self.poses:
            self._record_poses(every_collider=False)

    def result(self, wall: float) -> RunResult:
        """The run's RunResult (``wall``: its wall time [s]); writes the USD file if one was asked for."""
        sim = self.sim
        steps = sim.steps - self.start_step
        world_metrics = [sim.metrics(world) for world in range(sim.world_count)]
        for world, entry in enumerate(world_metrics):
            entry["health"] = sim.health.report(world)
        metrics = dict(world_metrics[0]) if sim.world_count == 1 else {
            "worlds": sim.world_count, "particles": sim.model.particle_count, "springs": sim.model.spring_count,
            "failed_worlds": len(sim.failed)}
        metrics.update(
            steps=steps, frames=self.frame_count, wall_time_s=wall, time_per_step_s=wall / max(steps, 1),
            sim_time_s=steps * sim.dt, dt=sim.dt, integrator=sim.solver.integrator,
            strain_limit=sim.solver.strain_limit, device=str(sim.device),
            world_steps_per_s=steps * sim.world_count / wall if wall > 0 else float("inf"),
        )
        metrics.update({f"device_{k}": v for k, v in sim.device_memory().items()})
        cloth = self.scene.cloth
        if self.usd is not None:
            from .usd import write_cloth_usd

            robots = {gripper.arm.name if len(self.arms) == 1 else f"{gripper.arm.name}_{k}": arm_frames
                      for k, (gripper, arm_frames) in enumerate(self.arms.values())}
            write_cloth_usd(self.usd, name=cloth.name, faces=cloth.faces, frames=[f[self.shown] for f in self.frames],
                            fps=self.fps, thickness=cloth.material.thickness, robots=robots,
                            colliders=list(zip(self.scene.colliders, self.collider_poses, strict=True)),
                            ground=self.scene.ground_height if self.scene.ground else None)
        return RunResult(metrics=metrics, frames=self.frame_count, usd=None if self.usd is None else str(self.usd),
                         positions=self.frames if self.keep_frames else [], cloth=cloth, world_metrics=world_metrics,
                         failed=dict(sim.failed), scene_frames=self._scene_frames() if self.keep_frames else None)

    def _scene_frames(self):
        """The shown world's frames, arms and colliders for ``RunResult.preview``."""
        from .vision.shading import SceneFrames, arm_names

        scene = self.scene
        return SceneFrames(faces=scene.cloth.faces, positions=[f[self.shown] for f in self.frames],
                           arms=arm_names(list(self.arms.values())),
                           colliders=list(zip(scene.colliders, self.collider_poses, strict=True)),
                           ground=scene.ground_height if scene.ground else None, fps=self.fps,
                           cloth_name=scene.cloth.name)


def _fit_dt_to_run(sim, duration: float, fps: float) -> None:
    """dt="auto" takes at most a frame (1 / fps) and the run; a given dt longer than either is refused."""
    frame = 1.0 / fps
    if sim._auto_dt:
        sim.dt = min(sim._auto_dt_value, frame, duration)
        return
    if sim.dt > frame:
        raise ConfigurationError(
            f"dt = {sim.dt:g} s is longer than a frame (1 / fps = {frame:g} s at fps = {fps:g}): frames would be "
            f"rounded to whole steps or take none; use dt <= {frame:g}, a lower fps, or dt=\"auto\"")
    if sim.dt > duration:
        raise ConfigurationError(
            f"dt = {sim.dt:g} s is longer than the run (duration = {duration:g} s): use dt <= {duration:g} "
            "or a longer duration")


def world_metrics(sim, world: int) -> dict:
    """Measures of a world's current state: max strain (structural and shear), lowest z [m], speeds."""
    x = sim.positions(world).astype(np.float64)
    v = sim.velocities(world).astype(np.float64)
    strain = sim.scenes[world].cloth.strain(x)
    return {
        "max_strain": float(strain.max()) if strain.size else 0.0,
        "mean_strain": float(strain.mean()) if strain.size else 0.0,
        "lowest_z": float(x[:, 2].min()),
        "highest_z": float(x[:, 2].max()),
        "max_speed": float(np.linalg.norm(v, axis=1).max()),
        "particles": sim.world_particles,
        "springs": sim.model.world_springs,
        "failed": world in sim.failed,
    }


def _device_arrays(objects, depth: int = 0):
    """Every wp.array reachable from these objects' attributes, lists and Warp structs (a few levels deep)."""
    for obj in objects:
        if isinstance(obj, wp.array):
            yield obj
        elif depth < 3 and isinstance(obj, (list, tuple)):
            yield from _device_arrays(obj, depth + 1)
        elif depth < 3 and hasattr(obj, "__dict__") and not callable(obj):
            yield from _device_arrays(list(vars(obj).values()), depth + 1)


def device_memory(sim) -> dict:
    """Bytes ``sim`` holds on its device: model, states, solver, contact scratch and control (see Simulator)."""
    model = sim.model
    seen, total, per_spring = set(), 0, 0
    spring_lengths = {model.spring_count, 2 * model.spring_count, model.limit_count}
    for array in _device_arrays([model, sim.solver, sim.contacts, sim._buffers, sim.control]):
        if array.ptr is None or array.ptr in seen:
            continue
        seen.add(array.ptr)
        size = array.size * wp.types.type_size_in_bytes(array.dtype)
        total += size
        if array.shape[0] in spring_lengths and array.shape[0] != model.particle_count:
            per_spring += size
    out = {"total_bytes": total, "bytes_per_particle": (total - per_spring) / model.particle_count,
           "bytes_per_spring": per_spring / max(model.spring_count, 1)}
    if sim.device.is_cuda and wp.is_mempool_enabled(sim.device):
        out["peak_mempool_bytes"] = int(wp.get_mempool_used_mem_high(sim.device))
    return out
