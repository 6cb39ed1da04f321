"""The Simulator: a scene on a device, stepped in substeps and run in frames.

It owns the run's state: two States swapped every substep, the Control, the grippers' run state
(gripper_state.py), and the worlds that failed (divergence.py); ``run`` records frames through
recording.py. The Model and the Scene it was built from are only read.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from ._output import check_device, compile_notice
from ._progress import frame_ticker
from ._validate import finite_points, particle_indices
from .colliders import set_collider_motion
from .collision import ContactPasses
from .divergence import check_divergence, freeze_world
from .errors import ConfigurationError
from .gripper_state import GripperDriver
from .health import HealthMonitor
from .kernels import diagnostics
from .model import Model, State
from .options import resolve as resolve_options
from .options import with_option_keywords
from .recording import FrameRecorder, RunResult, device_memory, world_metrics
from .scene import Scene
from .solver import INTEGRATORS, make_solver
from .stability import StableStep, stable_step
from .stability import auto_dt as auto_dt_for

__all__ = ["AUTO_DT_CONTACT_SPEED", "STEP_REFUSAL_FACTOR", "RunResult", "Simulator", "stable_dt"]

# An explicit integrator refuses a step more than this many times its stable-step estimate
# (Gershgorin's bound is conservative: the true limit is up to ~2x the estimate).
STEP_REFUSAL_FACTOR = 2.0
# dt="auto" with contact passes keeps a particle at this speed [m/s] within half a thickness per substep.
AUTO_DT_CONTACT_SPEED = 1.0


def stable_dt(scene: Scene, integrator: str = "symplectic_euler") -> StableStep:
    """The largest stable step [s] for ``integrator`` on ``scene``, and which particle and springs limit it."""
    if integrator not in INTEGRATORS:
        raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
    return stable_step(Model.from_scene(scene, "cpu"), integrator)


class Simulator:
    """Simulate a Scene, or a batch of scenes as independent worlds, with Provot strain limiting.

    Args:
        scene: the Scene, or a list of W scenes of one topology (``Model.from_scenes``): W worlds
            advanced by the same launches, each with its own positions, material, pins, grippers
            and colliders. ``positions(world=k)`` reads one; ``run`` reports each.
        options: a ``SimOptions``, one option group (``wc.options.SelfContactOptions(enabled=True)``),
            a list of groups, or a dict of flat or dotted names ({"self_contact.friction": 0.5}).
        device: Warp device ("cpu", "cuda", "cuda:0"); default: Warp's default device.
        **keywords: any option by its flat name, over ``options``: ``integrator``, ``dt`` (or "auto"),
            ``strain_limit`` (None: off), ``self_collision``, ... Each is a field of a group in
            warp_cloth.options, which gives its type, unit, range and meaning; ``help(Simulator)``
            lists them with their defaults and ``warp-cloth run --help`` explains each. An unknown
            name or a bad value raises ConfigurationError. ``sim.options`` holds what the run uses.

    With ``on_divergence="freeze"`` a world that goes bad is recorded in ``failed`` (world -> reason),
    stopped (its particles pinned where they started) and the other worlds go on.

    The scene's colliders (``scene.add_collider``, ``Scene(table=...)``) act in every substep;
    ``run`` moves those with a trajectory frame by frame.
    """

    @with_option_keywords
    def __init__(self, scene: Scene, *, options=None, device=None, **keywords):
        options = resolve_options(options, keywords)
        self.options = options
        """The options this simulator runs with (a warp_cloth.options.SimOptions)."""
        stepping, contact = options.time, options.self_contact
        integrator, dt_safety, force, cuda_graph = (stepping.integrator, stepping.dt_safety, stepping.force,
                                                    stepping.cuda_graph)
        scenes = [scene] if isinstance(scene, Scene) else list(scene) if isinstance(scene, (list, tuple)) else None
        if not scenes or not all(isinstance(sc, Scene) for sc in scenes):
            raise ConfigurationError(
                f"scene must be a warp_cloth.Scene or a non-empty list of them, got {type(scene).__name__}")
        self.on_divergence = options.divergence.policy
        self.failed: dict = {}
        """World -> why it was stopped (with on_divergence="freeze")."""
        auto_dt = self._auto_dt = stepping.dt == "auto"
        self.dt = 1.0 if auto_dt else stepping.dt
        self.max_speed = options.divergence.max_speed
        self.max_distance = options.divergence.max_distance
        self.device = check_device(device)
        self.scenes = scenes
        self.scene = scenes[0]
        """The first world's scene (the only one unless a batch was given)."""
        self.model = Model.from_scenes(scenes, self.device)
        self.world_count = self.model.world_count
        self.world_particles = self.model.world_particles
        self.contacts = ContactPasses(
            self.model, self_collision=contact.enabled, thickness=contact.thickness, friction=contact.friction,
            triangles=contact.triangles, triangle_search=contact.triangle_search,
            iterations=contact.iterations,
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
        springs, strain = options.springs, options.strain_limiting
        self.solver = make_solver(
            self.model, integrator=integrator, strain_limit=strain.tau, strain_limit_iterations=strain.iterations,
            spring_kernel=springs.kernel, serial=springs.serial, fast_math=springs.fast_math, fused=stepping.fused,
            cg_tolerance=options.implicit.cg_tolerance, cg_max_iterations=options.implicit.cg_max_iterations,
            xpbd_iterations=options.xpbd.iterations, contacts=self.contacts,
        )
        self._buffers = (self.model.state(), self.model.state())
        self._states = list(self._buffers)  # [current, next], swapped every substep
        for w, scene in enumerate(scenes[1:], start=1):  # one wind per Control: another would be dropped in silence
            if tuple(scene.wind) != tuple(scenes[0].wind):
                raise ConfigurationError(f"scene {w} of the batch has wind {tuple(scene.wind)}, world 0 has "
                                         f"{tuple(scenes[0].wind)}; the worlds of one Simulator share one wind "
                                         "(sim.control.set_wind): run the others in a Simulator of their own")
        self.control = self.model.control(scenes[0].wind)
        self._inv_mass_host = self.model.inv_mass_host.copy()  # host copy of control.inv_mass
        self._extremes = wp.zeros(2, dtype=float, device=self.device)
        self._use_graph = bool(cuda_graph) and self.device.is_cuda
        self._graphs: dict = {}
        self.steps = 0
        self.time = 0.0
        self._load_kernels()
        self._grippers = GripperDriver(self.scenes, self.model)
        """The grippers' run state (which particles each holds, per world) and driving."""
        self._auto_dt_value = self.dt
        self.health = HealthMonitor(self, options.health)
        """Each run's health measures per world and what a broken contract does (warp_cloth.health)."""

    # --- state access -------------------------------------------------------------------------
    @property
    def state(self) -> State:
        """The current State (its arrays live on the device)."""
        return self._states[0]

    @property
    def gripper_states(self) -> list:
        """The grippers' run state: ``gripper_states[w][k]`` is gripper k of ``scenes[w]`` in world w (a
        gripper_state.GripperState: the particles it holds, their offsets in the tool frame, released)."""
        return self._grippers.states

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
        return device_memory(self)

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
        self.solver.advance(self._states, self.control, self.dt, substeps)  # swaps self._states after each

    def check(self) -> None:
        """Raise SimulationDiverged if any particle is non-finite or running away (one readback).

        With ``on_divergence="freeze"`` a bad world is stopped and recorded in ``failed`` instead.
        """
        check_divergence(self)

    def _set_inverse_mass(self, indices: np.ndarray, inverse_mass) -> None:
        """Change particles' inverse mass [kg^-1] for the rest of the run (0 holds them), in the Control."""
        self._inv_mass_host[indices] = inverse_mass
        self.control.inv_mass.assign(self._inv_mass_host)

    def _freeze(self, world: int, reason: str) -> None:
        """Stop a failed world (divergence.freeze_world)."""
        freeze_world(self, world, reason)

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

        dt may not be longer than a frame (1 / fps) or the run; ``dt="auto"`` takes at most either.
        Every world's ``health`` (warp_cloth.health) is measured each frame and reported in its metrics;
        a broken contract warns, raises or freezes the world (``on_violation``).
        """
        recorder = FrameRecorder(self, duration, fps, usd, keep_frames, usd_world)
        self.health.begin()
        targets = recorder.targets
        has_grippers = self._grippers.active
        if has_grippers:
            # Every frame's time is known now: one batched FK per gripper instead of one per frame.
            self._grippers.cache_poses(recorder.frame_times)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=recorder.frame_count, unit="frame", desc="simulating")
        ticker = None if progress else frame_ticker(recorder.frame_count)  # a batch loop's bar, if any
        wall_start = time.perf_counter()
        for target in targets:
            if has_grippers:
                self._drive_grippers(target - self.steps)
            if self.model.colliders_moving and target > self.steps:
                set_collider_motion(self.model, self.state, self.control, self.time,
                                    self.time + (target - self.steps) * self.dt)
            self.step(target - self.steps)
            self.check()
            self.health.frame()
            recorder.frame_done()
            if bar is not None:
                bar.update(1)
            elif ticker is not None:
                ticker()
        wp.synchronize_device(self.device)
        wall = time.perf_counter() - wall_start
        self.health.finish()
        if bar is not None:
            bar.close()
        return recorder.result(wall)

    def export_mesh(self, path, world: int = 0) -> None:
        """Write world ``world``'s current frame as a mesh file (.obj, .ply, .glb, .stl, .off) through trimesh."""
        from .meshes import export_mesh

        export_mesh(path, self.scenes[world].cloth, self.positions(world))

    def _drive_grippers(self, substeps: int) -> None:
        """Close, open and move grippers for the coming frame (one readback of the positions)."""
        self._grippers.drive(self, substeps)

    def metrics(self, world: int = 0) -> dict:
        """Measures of a world's current state: max strain (structural and shear), lowest z [m], speeds."""
        return world_metrics(self, world)

    def _load_kernels(self) -> None:
        # Compile/load once here so the first step's timing does not include it.
        from .kernels import implicit, integrate, rk4, strain_limit, xpbd

        needed = {"rk4": rk4, "implicit_euler": implicit, "xpbd": xpbd}.get(self.solver.integrator, integrate)
        modules = (needed, strain_limit, diagnostics) + self.contacts.kernel_modules
        if getattr(self.solver, "fused", None) is not None:  # the fused CPU steps' own module
            from .kernels import fused_step

            modules += (fused_step,)
        compile_notice(modules, self.device)
        for module in modules:
            wp.load_module(module, device=self.device)
