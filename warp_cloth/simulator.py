"""The Simulator: a scene on a device, stepped in substeps and run in frames."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from ._validate import finite_points, particle_indices, positive_float
from .collision import ContactPasses, set_collider_motion
from .errors import ConfigurationError, SimulationDiverged
from .kernels import diagnostics
from .model import Model, State
from .scene import Scene
from .solver import INTEGRATORS, make_solver
from .stability import StableStep, stable_step
from .stability import auto_dt as auto_dt_for

# An explicit integrator refuses a step more than this many times its stable-step estimate
# (Gershgorin's bound is conservative: the true limit is up to ~2x the estimate).
STEP_REFUSAL_FACTOR = 2.0
# dt="auto" with contact passes keeps a particle at this speed [m/s] within half a thickness per substep.
AUTO_DT_CONTACT_SPEED = 1.0


def _device_arrays(objects, depth: int = 0):
    """Every wp.array reachable from these objects' attributes, lists and Warp structs (a few levels deep)."""
    for obj in objects:
        if isinstance(obj, wp.array):
            yield obj
        elif depth < 3 and isinstance(obj, (list, tuple)):
            yield from _device_arrays(obj, depth + 1)
        elif depth < 3 and hasattr(obj, "__dict__") and not callable(obj):
            yield from _device_arrays(list(vars(obj).values()), depth + 1)


def stable_dt(scene: Scene, integrator: str = "symplectic_euler") -> StableStep:
    """The largest stable step [s] for ``integrator`` on ``scene``, and which particle and springs limit it."""
    if integrator not in INTEGRATORS:
        raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
    return stable_step(Model.from_scene(scene, "cpu"), integrator)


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

    def export_mesh(self, path, frame: int = -1, world: int = 0) -> None:
        """Write frame ``frame`` (default the last) of world ``world`` as a mesh file (.obj, .ply, .glb, ...)."""
        if not self.positions:
            raise ConfigurationError("this run kept no frames: run it with keep_frames=True")
        from .meshes import export_mesh

        n = self.cloth.particle_count
        export_mesh(path, self.cloth, self.positions[frame][world * n:(world + 1) * n])


class Simulator:
    """Simulate a Scene, or a batch of scenes as independent worlds, with Provot strain limiting.

    Args:
        scene: the Scene, or a list of W scenes of one topology (``Model.from_scenes``): W worlds
            advanced by the same launches, each with its own positions, material, pins, grippers
            and colliders. ``positions(world=k)`` reads one; ``run`` reports each.
        integrator: "symplectic_euler" (the seed paper's equation 3), "explicit_euler", "rk4" or
            "implicit_euler" (backward Euler, Baraff-Witkin, solved by CG) or "xpbd" (springs as
            compliant constraints, Macklin et al. 2016).
        dt: substep [s], or "auto": ``dt_safety`` times the integrator's stable-step estimate
            (implicit Euler and XPBD: 10x the symplectic estimate, at most 1/30 s). With colliders
            or self-collision it is also at most half the thickness per 1 m/s of motion (contact
            is discrete: a particle must not cross a layer within one substep).
        dt_safety: the fraction of the estimate that ``dt="auto"`` takes (0 < dt_safety <= 1).
        strain_limit: Provot's tau (0.1 in his paper); None turns it off.
        strain_limit_iterations: Gauss-Seidel sweeps per substep.
        device: Warp device ("cpu", "cuda", "cuda:0"); default: Warp's default device.
        spring_kernel: "auto", "lattice" or "csr" (see EulerSolver).
        serial: one-thread in-order spring pass (None: on the CPU) or one thread per particle.
        lattice_rows_per_thread: rows of a lattice column one parallel Euler thread advances
            (see EulerSolver); None picks the measured default.
        fast_math: Euler spring pass with CUDA fast math (approximate sqrt and division): faster
            on a GPU, results differ at float rounding; no effect on the CPU.
        cg_tolerance, cg_max_iterations: the conjugate-gradient solve of "implicit_euler".
        xpbd_iterations: constraint sweeps per step of "xpbd".
        cuda_graph: on CUDA, capture each frame's substeps as a graph and replay it.
        force: run even when dt is more than twice the stable-step estimate of an explicit integrator
            (by default that raises before running).
        max_speed: a particle faster than this [m/s] counts as a runaway state.
        max_distance: a particle farther than this from the origin [m] counts as runaway.
        self_collision: keep the cloth from passing through itself (hash grid of particles, plus
            the cloth's triangles unless ``self_collision_triangles=False``).
        collision_thickness: distance [m] kept between layers; default the material's thickness.
        self_collision_friction: Coulomb coefficient between layers.
        self_collision_triangles: also test particles against triangles (needed when the lattice
            spacing is larger than the thickness, or a layer slips through between particles);
            "auto" turns them on exactly then.
        self_collision_triangle_search: "auto" (default), "grid" or "bvh": how particles find the
            triangles near them (see collision.ContactPasses; "auto" picks by device and size, as measured).
        self_collision_iterations: self-collision passes per substep.
        self_collision_grids: "grouped" (one hash grid, a group per world) or "per_world" (one grid
            each): how several worlds' particle searches keep apart (see collision.ContactPasses).
        on_divergence: "raise" (SimulationDiverged) or "freeze": a world that goes bad is recorded
            in ``failed`` (world -> reason), stopped (its particles pinned where they started)
            and the other worlds go on.

    The scene's colliders (``scene.add_collider``, ``Scene(table=...)``) act in every substep;
    ``run`` moves those with a trajectory frame by frame.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        integrator: str = "symplectic_euler",
        dt: float | str = 1.0e-3,
        dt_safety: float = 0.5,
        strain_limit: float | None = 0.1,
        strain_limit_iterations: int = 8,
        device=None,
        spring_kernel: str = "auto",
        serial: bool | None = None,
        lattice_rows_per_thread: int | None = None,
        fast_math: bool = False,
        cg_tolerance: float = 1.0e-5,
        cg_max_iterations: int = 100,
        xpbd_iterations: int = 8,
        cuda_graph: bool = True,
        force: bool = False,
        max_speed: float = 500.0,
        max_distance: float = 1.0e4,
        self_collision: bool = False,
        collision_thickness: float | None = None,
        self_collision_friction: float = 0.3,
        self_collision_triangles: bool | str = "auto",
        self_collision_triangle_search: str = "auto",
        self_collision_iterations: int = 1,
        self_collision_grids: str = "grouped",
        on_divergence: str = "raise",
    ):
        scenes = [scene] if isinstance(scene, Scene) else list(scene) if isinstance(scene, (list, tuple)) else None
        if not scenes or not all(isinstance(sc, Scene) for sc in scenes):
            raise ConfigurationError(
                f"scene must be a warp_cloth.Scene or a non-empty list of them, got {type(scene).__name__}")
        if on_divergence not in ("raise", "freeze"):
            raise ConfigurationError(f'on_divergence must be "raise" or "freeze", got {on_divergence!r}')
        self.on_divergence = on_divergence
        self.failed: dict = {}
        """World -> why it was stopped (with on_divergence="freeze")."""
        auto_dt = isinstance(dt, str)
        if auto_dt and dt != "auto":
            raise ConfigurationError(f'dt must be a number [s] or "auto", got {dt!r}')
        self.dt = 1.0 if auto_dt else positive_float("dt", dt)
        dt_safety = positive_float("dt_safety", dt_safety)
        if dt_safety > 1.0:
            raise ConfigurationError(f"dt_safety must be <= 1 (a fraction of the stable step), got {dt_safety}")
        self.max_speed = positive_float("max_speed", max_speed)
        self.max_distance = positive_float("max_distance", max_distance)
        try:
            self.device = wp.get_device(device)
        except Exception as error:  # Warp raises plain RuntimeError/ValueError for unknown devices
            raise ConfigurationError(f"device {device!r} is not available: {error}") from None
        self.scenes = scenes
        self.scene = scenes[0]
        """The first world's scene (the only one unless a batch was given)."""
        self.model = Model.from_scenes(scenes, self.device)
        self.world_count = self.model.world_count
        self.world_particles = self.model.world_particles
        if integrator not in INTEGRATORS:
            raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
        self.contacts = ContactPasses(
            self.model, self_collision=self_collision, thickness=collision_thickness,
            friction=self_collision_friction, triangles=self_collision_triangles,
            triangle_search=self_collision_triangle_search,
            iterations=self_collision_iterations, grids=self_collision_grids,
        )
        """The self-collision and collider passes at the end of each substep (collision.ContactPasses)."""
        self.stability = stable_step(self.model, integrator)
        """The integrator's stable-step estimate for this model (a StableStep)."""
        if auto_dt:
            self.dt = auto_dt_for(self.model, integrator, dt_safety)
            if self.contacts.active:
                # Discrete contact: a particle must not cross half the thickness in one substep, or it
                # tunnels through a layer or an obstacle. Bound the step for speeds up to 1 m/s.
                self.dt = min(self.dt, 0.5 * self.contacts.thickness / AUTO_DT_CONTACT_SPEED)
        elif self.dt > STEP_REFUSAL_FACTOR * self.stability.dt and not force:
            raise ConfigurationError(
                f"dt = {self.dt:g} s is more than {STEP_REFUSAL_FACTOR:g}x the stable step estimated for "
                f"{integrator} ({self.stability.dt:.3g} s; {self.stability.note}); it would diverge. Use "
                f'dt <= {self.stability.dt:.3g}, dt="auto", an implicit integrator, or force=True to try anyway'
            )
        self.solver = make_solver(
            self.model, integrator=integrator, strain_limit=strain_limit,
            strain_limit_iterations=strain_limit_iterations, spring_kernel=spring_kernel,
            serial=serial, lattice_rows_per_thread=lattice_rows_per_thread, fast_math=fast_math,
            cg_tolerance=cg_tolerance, cg_max_iterations=cg_max_iterations,
            xpbd_iterations=xpbd_iterations, contacts=self.contacts,
        )
        self._buffers = (self.model.state(), self.model.state())
        self._states = list(self._buffers)  # [current, next], swapped every substep
        self.control = self.model.control(scenes[0].wind)
        self._inv_mass_host = self.model.inv_mass_host.copy()  # host copy of control.inv_mass
        self._extremes = wp.zeros(2, dtype=float, device=self.device)
        self._use_graph = bool(cuda_graph) and self.device.is_cuda
        self._graphs: dict = {}
        self.steps = 0
        self.time = 0.0
        self._load_kernels()

    # --- state access -------------------------------------------------------------------------
    @property
    def state(self) -> State:
        """The current State (its arrays live on the device)."""
        return self._states[0]

    def _world_rows(self, world) -> slice:
        if world is None:
            return slice(0, self.model.particle_count)
        if isinstance(world, bool) or not isinstance(world, (int, np.integer)) or not 0 <= world < self.world_count:
            raise ConfigurationError(f"world must be an integer in 0..{self.world_count - 1}, got {world!r}")
        n = self.world_particles
        return slice(int(world) * n, (int(world) + 1) * n)

    def positions(self, world: int | None = None) -> np.ndarray:
        """Current particle positions [m], a numpy copy: world ``world``'s (n, 3), or every world's (W n, 3)."""
        # On the CPU .numpy() is a view of the live buffer: copy, or later steps would change it.
        return self._states[0].x.numpy()[self._world_rows(world)].copy()

    def velocities(self, world: int | None = None) -> np.ndarray:
        """Current particle velocities [m/s], a numpy copy, like ``positions``."""
        return self._states[0].v.numpy()[self._world_rows(world)].copy()

    def set_positions(self, positions, world: int | None = None) -> None:
        """Set positions [m]: one world's (n, 3), or all (W n, 3); pinned particles are then held there."""
        rows = self._world_rows(world)
        x = finite_points("positions", positions, rows.stop - rows.start)
        current = self._states[0].x.numpy().copy()
        current[rows] = x
        self._states[0].x.assign(current)

    def set_velocities(self, velocities, world: int | None = None) -> None:
        """Set velocities [m/s] like ``set_positions``; pinned particles keep theirs at zero."""
        rows = self._world_rows(world)
        v = finite_points("velocities", velocities, rows.stop - rows.start)
        current = self._states[0].v.numpy().copy()
        current[rows] = v
        current[self.model.pinned] = 0.0
        self._states[0].v.assign(current)

    def set_pin_velocity(self, particles, velocity, world: int = 0) -> None:
        """Move pinned particles (indices or point names) with ``velocity`` [m/s] from the next step on.

        A gripper holding the cloth drives it this way; velocity (0, 0, 0) holds them still.
        The particles must be pinned in the scene. Takes one velocity (3,) or one per particle (k, 3).
        """
        rows = self._world_rows(world)
        indices = rows.start + particle_indices("particles", self.scenes[world].cloth.indices(particles),
                                                self.world_particles)
        free = indices[self._inv_mass_host[indices] != 0.0]
        if free.size:
            raise ConfigurationError(
                f"particles {free[:5].tolist()} are not pinned: pin them in the scene (scene.pin) to drive them"
            )
        velocity = np.asarray(velocity, dtype=np.float64)
        velocity = np.broadcast_to(velocity, (len(indices), 3)) if velocity.shape == (3,) else velocity
        velocity = finite_points("velocity", velocity, len(indices))
        current = self.control.pin_velocity.numpy()
        current[indices] = velocity
        self.control.pin_velocity.assign(current)

    def device_memory(self) -> dict:
        """Bytes this simulator holds on its device: model, states, solver and contact scratch.

        ``bytes_per_particle`` counts per-particle arrays (states, masses, scratch), ``bytes_per_spring``
        the spring arrays (pairs, coefficients, both CSR layouts, strain-limit sets), each over its count.
        """
        seen, total, per_spring = set(), 0, 0
        spring_lengths = {self.model.spring_count, 2 * self.model.spring_count, self.model.limit_count}
        for array in _device_arrays([self.model, self.solver, self.contacts, self._buffers, self.control]):
            if array.ptr is None or array.ptr in seen:
                continue
            seen.add(array.ptr)
            size = array.size * wp.types.type_size_in_bytes(array.dtype)
            total += size
            if array.shape[0] in spring_lengths and array.shape[0] != self.model.particle_count:
                per_spring += size
        out = {"total_bytes": total, "bytes_per_particle": (total - per_spring) / self.model.particle_count,
               "bytes_per_spring": per_spring / max(self.model.spring_count, 1)}
        if self.device.is_cuda and wp.is_mempool_enabled(self.device):
            out["peak_mempool_bytes"] = int(wp.get_mempool_used_mem_high(self.device))
        return out

    def stable_dt(self) -> float:
        """Estimated largest stable substep [s] for this simulator's integrator (inf for implicit Euler)."""
        return self.stability.dt

    # --- stepping -----------------------------------------------------------------------------
    def step(self, substeps: int = 1) -> None:
        """Advance ``substeps`` substeps of ``dt``. Asynchronous on CUDA; allocates nothing once warm."""
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 0:
            raise ConfigurationError(f"substeps must be an integer >= 0, got {substeps!r}")
        substeps = int(substeps)
        if substeps == 0:
            return
        if self._use_graph:
            # A graph holds fixed buffer addresses: one per (substeps, which buffer is current).
            key = (substeps, self._states[0] is self._buffers[0])
            graph = self._graphs.get(key)
            if graph is None:
                with wp.ScopedCapture(device=self.device) as capture:
                    self._launch_substeps(substeps)
                graph = self._graphs[key] = capture.graph
                if substeps % 2:  # capturing swapped the buffers as if it had run: undo that
                    self._states.reverse()
            wp.capture_launch(graph)
            if substeps % 2:
                self._states.reverse()
        else:
            self._launch_substeps(substeps)
        self.steps += substeps
        self.time += substeps * self.dt

    def _launch_substeps(self, substeps: int) -> None:
        for _ in range(substeps):
            self.solver.step(self._states[0], self._states[1], self.control, self.dt)
            self._states.reverse()

    def check(self) -> None:
        """Raise SimulationDiverged if any particle is non-finite or running away (one readback).

        With ``on_divergence="freeze"`` a bad world is stopped and recorded in ``failed`` instead.
        """
        self._extremes.zero_()
        state = self._states[0]
        wp.launch(diagnostics.measure_state_extremes, dim=self.model.particle_count,
                  inputs=[state.x, state.v], outputs=[self._extremes], device=self.device)
        distance, speed = self._extremes.numpy()
        if distance <= self.max_distance and speed <= self.max_speed:
            return
        x, v = self.positions(), self.velocities()
        with np.errstate(invalid="ignore", over="ignore"):
            badness = np.linalg.norm(v, axis=1) / self.max_speed + np.linalg.norm(x, axis=1) / self.max_distance
        badness = np.where(np.isfinite(badness), badness, np.inf)
        estimate = self.stability.dt
        suggested = min(0.5 * self.dt, 0.5 * estimate) if estimate > 0 else 0.5 * self.dt
        bad_worlds = np.unique(self.model.world_of(np.flatnonzero(badness > 1.0)))
        messages = {}
        for world in bad_worlds.tolist():
            rows = self._world_rows(world)
            worst = rows.start + int(np.argmax(badness[rows]))
            with np.errstate(invalid="ignore", over="ignore"):
                speed, distance = float(np.linalg.norm(v[worst])), float(np.linalg.norm(x[worst]))
            what = "non-finite" if not np.all(np.isfinite(x[worst])) or not np.all(np.isfinite(v[worst])) \
                else f"running away (|v| = {speed:.3g} m/s, |x| = {distance:.3g} m)"
            where = f" in world {world}" if self.world_count > 1 else ""
            messages[world] = (worst, (
                f"simulation diverged at step {self.steps} (t = {self.time:.6g} s): particle {worst}{where} is "
                f"{what}. The step dt = {self.dt:g} s is too large or the scene is unstable; the stability estimate "
                f"for {self.solver.integrator} on this model is {estimate:.3g} s ({self.stability.note}); "
                f"try dt = {suggested:.3g} s."))
        if self.on_divergence == "raise":
            worst, message = messages[min(messages)]
            raise SimulationDiverged(message, step=self.steps, time=self.time, particle=worst,
                                     suggested_dt=suggested)
        for world, (_, message) in messages.items():
            self._freeze(world, message)

    def _set_inverse_mass(self, indices: np.ndarray, inverse_mass) -> None:
        """Change particles' inverse mass [kg^-1] for the rest of the run (0 holds them), in the Control."""
        self._inv_mass_host[indices] = inverse_mass
        self.control.inv_mass.assign(self._inv_mass_host)

    def _freeze(self, world: int, reason: str) -> None:
        """Stop a failed world: its particles pinned at their starting places, still, its grippers idle."""
        self.failed[world] = reason
        rows = self._world_rows(world)
        indices = np.arange(rows.start, rows.stop)
        self._set_inverse_mass(indices, 0.0)
        for buffer in self._buffers:
            for array, values in ((buffer.x, self.scenes[world].cloth.positions), (buffer.v, 0.0)):
                current = array.numpy().copy()
                current[rows] = values
                array.assign(current)
        pin_velocity = self.control.pin_velocity.numpy().copy()
        pin_velocity[rows] = 0.0
        self.control.pin_velocity.assign(pin_velocity)

    def run(self, duration: float, fps: float = 30.0, *, usd=None, progress: bool = False,
            keep_frames: bool = False, usd_world: int = 0) -> RunResult:
        """Simulate ``duration`` seconds, checking the state once per frame.

        Frame 0 is the state at the start; frame k is the state at the substep nearest k / fps
        (dt need not divide the frame time). With ``usd`` a file is written holding frames
        0..round(duration * fps); ``keep_frames`` keeps them in ``result.positions`` (for mesh
        export). Returns a RunResult whose metrics hold ``max_strain``,
        ``lowest_z``, ``steps``, ``wall_time_s``, ``time_per_step_s`` and more.

        With several worlds, ``result.world_metrics[k]`` holds world k's measures, ``metrics`` the
        run's (steps, times, world-steps per second), ``positions`` every world's particles, and
        the USD file shows world ``usd_world``.
        """
        shown = self._world_rows(usd_world)
        shown_scene = self.scenes[usd_world]
        duration = positive_float("duration", duration)
        fps = positive_float("fps", fps)
        frame_count = round(duration * fps)
        if frame_count < 1:
            raise ConfigurationError(
                f"duration * fps must give at least one frame, got {duration} s at {fps} fps"
            )
        if usd is not None and not Path(usd).parent.is_dir():
            raise ConfigurationError(f"usd: directory {Path(usd).parent} does not exist")
        record = usd is not None or keep_frames
        frames = [self.positions()] if record else []
        arms = {}  # distinct arms carrying grippers -> their joint frames at every video frame
        for gripper in shown_scene.grippers:
            arms.setdefault(id(gripper.arm), (gripper, []))
        collider_poses = [[] for _ in shown_scene.colliders] if usd is not None else []
        if usd is not None:
            for gripper, arm_frames in arms.values():
                arm_frames.append(gripper.arm.frames(gripper.trajectory.q(self.time)))
            for collider, poses in zip(shown_scene.colliders, collider_poses, strict=True):
                poses.append(collider.pose_at(self.time))
        has_grippers = any(sc.grippers for sc in self.scenes)
        start_step = self.steps
        # The substep count at the end of each frame.
        targets = [start_step + round(frame / (fps * self.dt)) for frame in range(1, frame_count + 1)]
        if has_grippers:
            # Every frame's time is known now: one batched FK per gripper instead of one per frame.
            # The times are summed exactly as step() advances self.time, so the lookups hit.
            frame_times, t, steps = [self.time], self.time, self.steps
            for target in targets:
                t += (target - steps) * self.dt
                steps = target
                frame_times.append(t)
            for scene in self.scenes:
                for gripper in scene.grippers:
                    gripper.cache_poses(frame_times)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=frame_count, unit="frame", desc="simulating")
        wall_start = time.perf_counter()
        for target in targets:
            if has_grippers:
                self._drive_grippers(target - self.steps)
            if self.model.colliders_moving and target > self.steps:
                set_collider_motion(self.model, self.state, self.control, self.time,
                                    self.time + (target - self.steps) * self.dt)
            self.step(target - self.steps)
            self.check()
            if record:
                frames.append(self.positions())
            if usd is not None:
                for gripper, arm_frames in arms.values():
                    arm_frames.append(gripper.arm.frames(gripper.trajectory.q(self.time)))
                for collider, poses in zip(shown_scene.colliders, collider_poses, strict=True):
                    if collider.moving:
                        poses.append(collider.pose_at(self.time))
            if bar is not None:
                bar.update(1)
        wp.synchronize_device(self.device)
        wall = time.perf_counter() - wall_start
        if bar is not None:
            bar.close()
        steps = self.steps - start_step
        world_metrics = [self.metrics(world) for world in range(self.world_count)]
        metrics = dict(world_metrics[0]) if self.world_count == 1 else {
            "worlds": self.world_count, "particles": self.model.particle_count, "springs": self.model.spring_count,
            "failed_worlds": len(self.failed)}
        metrics.update(
            steps=steps, frames=frame_count, wall_time_s=wall, time_per_step_s=wall / max(steps, 1),
            sim_time_s=steps * self.dt, dt=self.dt, integrator=self.solver.integrator,
            strain_limit=self.solver.strain_limit, device=str(self.device),
            world_steps_per_s=steps * self.world_count / wall if wall > 0 else float("inf"),
        )
        metrics.update({f"device_{k}": v for k, v in self.device_memory().items()})
        cloth = shown_scene.cloth
        if usd is not None:
            from .usd import write_cloth_usd

            robots = {gripper.arm.name if len(arms) == 1 else f"{gripper.arm.name}_{k}": arm_frames
                      for k, (gripper, arm_frames) in enumerate(arms.values())}
            write_cloth_usd(usd, name=cloth.name, faces=cloth.faces, frames=[f[shown] for f in frames], fps=fps,
                            thickness=cloth.material.thickness, robots=robots,
                            colliders=list(zip(shown_scene.colliders, collider_poses, strict=True)))
        return RunResult(metrics=metrics, frames=frame_count, usd=None if usd is None else str(usd),
                         positions=frames if keep_frames else [], cloth=cloth, world_metrics=world_metrics,
                         failed=dict(self.failed))

    def export_mesh(self, path, world: int = 0) -> None:
        """Write world ``world``'s current frame as a mesh file (.obj, .ply, .glb, .stl, .off) through trimesh."""
        from .meshes import export_mesh

        export_mesh(path, self.scenes[world].cloth, self.positions(world))

    def _drive_grippers(self, substeps: int) -> None:
        """Close, open and move grippers for the coming frame (one readback of the positions)."""
        if substeps <= 0:
            return
        now, later = self.time, self.time + substeps * self.dt
        x_all = self.positions().astype(np.float64)
        velocities = self.control.pin_velocity.numpy().copy()
        n = self.world_particles
        for world, scene in enumerate(self.scenes):
            if world in self.failed or not scene.grippers:
                continue
            offset = world * n
            x = x_all[offset:offset + n]
            for gripper in scene.grippers:
                closed = gripper.held.size > 0
                if closed and gripper.open_at is not None and gripper.open_at <= now + 0.5 * self.dt:
                    freed = offset + gripper.held[~scene._pinned[gripper.held]]
                    self._set_inverse_mass(freed, self.model.free_inv_mass[freed])
                    gripper.held = np.zeros(0, dtype=np.int64)
                    gripper.released = True
                    continue
                if not closed and not gripper.released and gripper.close_at <= now + 0.5 * self.dt:
                    gripper.close(scene.cloth, x, now)
                    self._set_inverse_mass(offset + gripper.held, 0.0)
                if gripper.held.size:
                    velocities[offset + gripper.held] = (gripper.targets(later) - x[gripper.held]) / (later - now)
        self.control.pin_velocity.assign(velocities.astype(np.float32))

    def metrics(self, world: int = 0) -> dict:
        """Measures of a world's current state: max strain (structural and shear), lowest z [m], speeds."""
        x = self.positions(world).astype(np.float64)
        v = self.velocities(world).astype(np.float64)
        strain = self.scenes[world].cloth.strain(x)
        return {
            "max_strain": float(strain.max()) if strain.size else 0.0,
            "mean_strain": float(strain.mean()) if strain.size else 0.0,
            "lowest_z": float(x[:, 2].min()),
            "highest_z": float(x[:, 2].max()),
            "max_speed": float(np.linalg.norm(v, axis=1).max()),
            "particles": self.world_particles,
            "springs": self.model.world_springs,
            "failed": world in self.failed,
        }

    def _load_kernels(self) -> None:
        # Compile/load once here so the first step's timing does not include it.
        from .kernels import implicit, integrate, rk4, strain_limit, xpbd

        needed = {"rk4": rk4, "implicit_euler": implicit, "xpbd": xpbd}.get(self.solver.integrator, integrate)
        modules = (needed, strain_limit, diagnostics) + self.contacts.kernel_modules
        for module in modules:
            wp.load_module(module, device=self.device)
