"""A differentiable run's fixed data and parameters: the Model's topology, per-world parameter arrays, one step.

``Problem`` takes the topology, masses and strain-limit colouring from ``Model.from_scenes`` (so
the physics is the Simulator's) and adds what a tape needs: every differentiable quantity as its
own array with ``requires_grad`` (one entry per world), the colour sets as per-particle maps
(``shorten_colour`` writes each particle once), and ``step``, which reads one State and writes
fresh arrays (``StepArrays``) that a tape keeps for the backward pass.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
import warp as wp

from ..errors import ConfigurationError
from ..kernels import diff_step
from ..materials import SPRING_TYPES
from ..model import Model
from ..scene import Scene
from .contact import ContactStages, collider_friction_gradient
from .drive import GripperSchedule, waypoint_parameter
from .replay import Replayed

__all__ = ["CONTACT_PARAMETERS", "MATERIAL_FIELDS", "PARAMETERS", "Problem", "StepArrays"]

# Per-spring-type material coefficients, in the kernels' type order (stitches use the structural ones).
_TYPES = ("structural", "shear", "bending")
_COEFFICIENT_OF_TYPE = {"structural": 0, "shear": 1, "bending": 2, "stitch": 0}
MATERIAL_FIELDS = ("k_structural", "k_shear", "k_bending", "d_structural", "d_shear", "d_bending", "density",
                   "air_damping", "thickness")
CONTACT_PARAMETERS = ("gripper_waypoints", "collider_friction")
"""Parameters of a scene's grippers and colliders (a scene without them has none)."""
PARAMETERS = (*MATERIAL_FIELDS, "ground_friction", "initial_positions", "initial_velocities", "wind",
              *CONTACT_PARAMETERS)
"""The names ``value_and_grad`` differentiates with respect to."""
PARAMETER_ARRAYS = ("stiffness", "damping", "density", "air_damping", "thickness", "ground_friction", "wind",
                    "initial_positions", "initial_velocities", "gripper_waypoints", "collider_friction")
"""``Problem.parameters``' arrays, in their order."""


class StepArrays:
    """The arrays one step keeps (each element written once), as rows of one (rows, N) array of vec3.

    Rows: 0 spring forces [N], 1 velocities and 2 positions after the Euler update, 3 and 4 the
    positions and velocities after strain limiting (without it rows 2 and 1); then four rows per
    self-contact pass (its position and velocity sums, then x and v after it; its contact counts
    in ``counts``), and two per collider pass (one pass per collider of a world); the last pair is
    the step's end (x, v). The strain limiter's sweeps are not kept: they go to the Problem's one
    scratch array, which the backward pass fills again for each step before differentiating them.
    With ``requires_grad`` a gradient array of the same size comes with it (what a tape needs).
    """

    def __init__(self, count: int, limiting: bool, device, requires_grad: bool, collider_passes: int = 0,
                 pair_passes: int = 0):
        self.rows = wp.zeros((self.row_count(limiting, collider_passes, pair_passes), count), dtype=wp.vec3,
                             device=device, requires_grad=requires_grad)
        self.force, self.v_predicted, self.x_predicted = self.rows[0], self.rows[1], self.rows[2]
        self.x, self.v = (self.rows[3], self.rows[4]) if limiting else (self.x_predicted, self.v_predicted)
        self.x_limited_end, self.v_limited_end = self.x, self.v
        first = 5 if limiting else 3
        self.pair_rows = [tuple(self.rows[first + 4 * k + m] for m in range(4)) for k in range(pair_passes)]
        """(dx sums, dv sums, x, v) of each self-contact pass."""
        self.counts = wp.zeros((pair_passes, count), dtype=float, device=device) if pair_passes else None
        first += 4 * pair_passes
        self.collided = [(self.rows[first + 2 * k], self.rows[first + 2 * k + 1]) for k in range(collider_passes)]
        """(x, v) after each collider pass."""
        self.x_before_colliders, self.v_before_colliders = self.pair_rows[-1][2:] if pair_passes else (self.x, self.v)
        self.x, self.v = self.collided[-1] if collider_passes else (self.x_before_colliders, self.v_before_colliders)

    def clear(self) -> None:
        """Zero what the next step adds into (forces, self-contact sums), for a reused buffer."""
        self.force.zero_()
        for dx, dv, _, _ in self.pair_rows:
            dx.zero_()
            dv.zero_()
        if self.counts is not None:
            self.counts.zero_()

    @staticmethod
    def row_count(limiting: bool, collider_passes: int = 0, pair_passes: int = 0) -> int:
        return (5 if limiting else 3) + 4 * pair_passes + 2 * collider_passes

    @staticmethod
    def nbytes(count: int, limiting: bool, requires_grad: bool, collider_passes: int = 0, pair_passes: int = 0) -> int:
        """Bytes one step's arrays hold (values and, with ``requires_grad``, gradients; counts once)."""
        rows = StepArrays.row_count(limiting, collider_passes, pair_passes) * count * 12 * (2 if requires_grad else 1)
        return rows + pair_passes * count * 4


class Problem:
    """W scenes of one topology as one differentiable system on ``device``.

    Args:
        scenes: the worlds (grippers; colliders of every kind, static or moving).
        dt: step [s]; strain_limit: Provot's tau or None; iterations: strain-limit sweeps per step.
        initial_velocities: (W n, 3) [m s^-1] or None (at rest).
        duration, fps: the run [s] and its frame rate [1/s] (grippers move frame by frame, as in
            ``Simulator.run``); gripper_waypoints: one (K, 3) array per gripper of every world in
            order [m], or None (the joint paths' own, ``default_waypoints``).
        self_collision: a ``contact.SelfCollision`` (particle pairs) or None.
    """

    def __init__(self, scenes: list, *, dt: float, strain_limit: float | None, iterations: int, device,
                 initial_velocities=None, duration: float | None = None, fps: float = 30.0, gripper_waypoints=None,
                 self_collision=None):
        # without the Simulator's spring layouts, and the limiter's colouring only where it limits
        model = Model.from_scenes(scenes, device, spring_layouts=False, strain_limit_sets=strain_limit is not None)
        self.model = model
        self.scenes = scenes
        self.device = model.device
        self.dt = float(dt)
        self.world_count, self.world_particles = model.world_count, model.world_particles
        count = self.count = model.particle_count
        self.free = wp.array((model.inv_mass_host > 0).astype(np.int32), dtype=int, device=self.device)
        self.free_host = model.inv_mass_host > 0
        self.scene_mass = wp.array(np.concatenate([sc.cloth.masses for sc in scenes]), dtype=float, device=self.device)
        self.area = wp.array(np.concatenate([sc.cloth.areas for sc in scenes]), dtype=float, device=self.device)
        self.scene_density = wp.array([sc.cloth.material.density for sc in scenes], dtype=float, device=self.device)
        self._spring_arrays(scenes)
        self._strain_limit_maps(strain_limit, iterations)
        self.pin_velocity = wp.zeros(count, dtype=wp.vec3, device=self.device)
        self.inv_mass = self._zeros(count, float)
        self.grippers = None if not any(sc.grippers for sc in scenes) else GripperSchedule(
            scenes, model, model.initial_positions, duration=duration if duration is not None else dt, dt=self.dt,
            fps=fps)
        """The grippers' frame-by-frame driving (drive.GripperSchedule), or None."""
        self.colliding = model.colliders is not None
        self.parameters = self._parameter_arrays(scenes, initial_velocities, gripper_waypoints)
        self.contact = ContactStages(self, self_collision, duration=duration if duration is not None else dt, fps=fps)
        """Self-collision and collider passes after strain limiting (contact.ContactStages)."""
        self.drag = self._zeros(count, float)
        self.floor = self._zeros(self.world_count, float)
        self._replays = None  # the step's launches, recorded on its first call
        self.serial_strain_limit = self.device.is_cpu
        """Strain-limit sweeps in one thread (the CPU's way) or one launch per colour (the GPU's); same arithmetic."""
        self.fuse_steps = True
        """With the serial limiter and no grippers or contact, the whole run in one forward and one reverse launch
        (``fused_run.FusedRun``): the same positions, bitwise; False: a tape of launches per step."""
        self.fused_run = None
        """The last run's ``fused_run.FusedRun`` (its LossPlan and steps): a fit's next run of them reuses it."""

    # --- construction -------------------------------------------------------------------------
    def _zeros(self, count, dtype):
        return wp.zeros(count, dtype=dtype, device=self.device, requires_grad=True)

    def _spring_arrays(self, scenes):
        model = self.model
        counts = [c // self.world_count for c in model.spring_type_counts]
        kinds = np.concatenate([np.full(c, _COEFFICIENT_OF_TYPE[t]) for c, t in zip(counts, SPRING_TYPES, strict=True)])
        world = np.repeat(np.arange(self.world_count), model.world_springs)
        self.spring_count = model.spring_count
        self.spring_coefficient = wp.array((3 * world + np.tile(kinds, self.world_count)).astype(np.int32),
                                           dtype=int, device=self.device)

    def _strain_limit_maps(self, strain_limit, iterations):
        model = self.model
        self.max_stretch = None if strain_limit is None else 1.0 + float(strain_limit)
        starts = model.limit_color_starts if self.max_stretch is not None and model.limit_count else [0]
        self.colour_count = len(starts) - 1
        self.iterations = int(iterations) if self.colour_count else 0
        self.sweeps = self.colour_count * self.iterations

    @functools.cached_property
    def colour_spring(self):
        """Colour c's spring at particle p is ``colour_spring[c * N + p]`` (-1: none), an index into limit_indices
        (the taped path's; made on first use)."""
        model = self.model
        starts = model.limit_color_starts if self.colour_count else [0]
        pairs = model.limit_indices.numpy() if self.colour_count else np.zeros((0, 2), dtype=np.int32)
        maps = np.full((max(self.colour_count, 1), self.count), -1, dtype=np.int32)
        for c, (begin, end) in enumerate(itertools.pairwise(starts)):
            rows = np.arange(begin, end, dtype=np.int32)
            maps[c, pairs[begin:end, 0]] = rows
            maps[c, pairs[begin:end, 1]] = rows
        return wp.array(maps.reshape(-1), dtype=int, device=self.device)

    @functools.cached_property
    def sweep_rows(self):
        """The taped path's strain-limit scratch: row 0 the positions to limit, row k + 1 those after sweep-colour
        k; shared by every step (made on first use: the CPU's fused run does not need it)."""
        return wp.zeros((self.sweeps + 1, self.count), dtype=wp.vec3, device=self.device,
                        requires_grad=True) if self.sweeps else None

    @property
    def x_limited(self):
        return self.sweep_rows[self.sweeps] if self.sweeps else None

    def _parameter_arrays(self, scenes, initial_velocities, gripper_waypoints) -> dict:
        """name -> array with requires_grad: per world (scalars), (W, 3) per type, or per particle; views of one
        float and one vec3 array (two allocations, not one and its gradient's per name), the same float32s."""
        materials = [sc.cloth.material for sc in scenes]
        velocities = np.zeros((self.count, 3), dtype=np.float32) if initial_velocities is None \
            else np.asarray(initial_velocities, dtype=np.float32)
        scalars = {
            "stiffness": np.array([[m.stiffness(t) for t in _TYPES] for m in materials]).reshape(-1),
            "damping": np.array([[m.damping(t) for t in _TYPES] for m in materials]).reshape(-1),
            "density": [m.density for m in materials],
            "air_damping": [m.air_damping for m in materials],
            "thickness": [m.thickness for m in materials],
            "ground_friction": [sc.ground_friction for sc in scenes],
            "collider_friction": [c.friction for c in self.model.collider_list],
        }
        vectors = {"wind": np.array([sc.wind for sc in scenes], dtype=np.float32),
                   "initial_positions": self.model.initial_positions, "initial_velocities": velocities,
                   "gripper_waypoints": waypoint_parameter(self.grippers, gripper_waypoints)}
        views = {**self._views(scalars, float, ()), **self._views(vectors, wp.vec3, (0, 3))}
        return {name: views[name] for name in PARAMETER_ARRAYS}

    def _views(self, values: dict, dtype, empty: tuple) -> dict:
        """name -> a view of one array (with requires_grad) holding every entry of ``values`` (float32) in turn
        (and one spare entry at the end: Warp refuses an empty slice that starts at the end)."""
        parts = [np.asarray(v, dtype=np.float32).reshape(-1, *empty[1:]) for v in values.values()]
        spare = np.zeros((1, *empty[1:]), dtype=np.float32)
        whole = wp.array(np.concatenate([*parts, spare]), dtype=dtype, device=self.device, requires_grad=True)
        starts = np.cumsum([0] + [len(part) for part in parts]).tolist()
        return {name: whole[begin:end] for name, begin, end in zip(values, starts, starts[1:], strict=False)}

    # --- running ------------------------------------------------------------------------------
    def derive(self, x0: wp.array, v0: wp.array) -> None:
        """Per-particle inverse mass and drag and per-world floor from the parameters; the first State into x0, v0."""
        p = self.parameters
        model = self.model
        wp.launch(diff_step.derive_particle_parameters, self.count,
                  [self.world_particles, self.scene_mass, self.scene_density, self.area, self.free,
                   float(model.ground_height), p["density"], p["air_damping"], p["thickness"]],
                  [self.inv_mass, self.drag, self.floor], device=self.device)
        wp.launch(diff_step.start_state, self.count, [self.free, p["initial_positions"], p["initial_velocities"]],
                  [x0, v0], device=self.device)
        if self.grippers is not None:
            self.grippers.derive(self.inv_mass)

    def step_arrays(self, requires_grad: bool) -> StepArrays:
        return StepArrays(self.count, bool(self.sweeps), self.device, requires_grad, self.contact.collider_passes,
                          self.contact.pair_passes)

    def before_step(self, step: int, x: wp.array):
        """What the grippers do from ``step`` to ``step + 1`` (launched at a frame's start, on the active tape):
        the step's (free, inverse mass, pin velocity) arrays, or None without grippers."""
        self.contact.before_step(step)  # moving colliders: this step's poses
        if self.grippers is None:
            return None
        return self.grippers.before_step(step, x, self.parameters["gripper_waypoints"])

    def step(self, x: wp.array, v: wp.array, out: StepArrays, tape=None, control=None) -> StepArrays:
        """One symplectic-Euler step from (x, v) into ``out`` (its force row must be zero). Returns ``out``.

        With ``tape`` each launch's adjoint is recorded on it (``replay.Replayed``); ``control`` is
        ``before_step``'s (free, inverse mass, pin velocity) for a run with grippers.
        """
        if self._replays is None:
            self._replays = self._record_step(x, v, out)
        kernels = self._replays
        driven = {} if control is None else {"free": control[0], "inv_mass": control[1], "pin_velocity": control[2]}
        kernels["springs"](tape, x=x, v=v, force=out.force)
        kernels["integrate"](tape, x_in=x, v_in=v, force=out.force, x_out=out.x_predicted, v_out=out.v_predicted,
                             **driven)
        if self.sweeps:
            self._limit(kernels, out, tape, driven)
        if self.contact.active:
            self.contact(tape, out, driven.get("inv_mass", self.inv_mass))
        return out

    def _limit(self, kernels, out: StepArrays, tape, driven: dict) -> None:
        masses = {"inv_mass": driven["inv_mass"]} if driven else {}
        free = {"free": driven["free"]} if driven else {}
        kernels["limit"](tape, x_predicted=out.x_predicted, **masses)
        if tape is None:
            kernels["correct"](None, x_predicted=out.x_predicted, v_predicted=out.v_predicted,
                               x_out=out.x_limited_end, v_out=out.v_limited_end, **free)
            return

        def sweep_again():
            # The scratch rows hold a later step's sweeps: run this step's again, with zero gradients.
            kernels["limit"](None, x_predicted=out.x_predicted, **masses)
            self.sweep_rows.grad.zero_()

        kernels["correct"](tape, before_backward=sweep_again, x_predicted=out.x_predicted,
                           v_predicted=out.v_predicted, x_out=out.x_limited_end, v_out=out.v_limited_end, **free)

    def _record_step(self, x, v, out) -> dict:
        """The step's launches, recorded once with this step's arrays (later steps change only those)."""
        p = self.parameters
        model, device, count = self.model, self.device, self.count
        kernels = {
            "springs": Replayed(diff_step.spring_forces, self.spring_count,
                                [model.spring_indices, model.spring_rest_length, self.spring_coefficient, x, v,
                                 p["stiffness"], p["damping"]], [out.force], device),
            "integrate": Replayed(diff_step.integrate_particles, count,
                                  [self.world_particles, self.free, model.gravity, model.ground_enabled, x, v,
                                   p["wind"], self.pin_velocity, out.force, self.inv_mass, self.drag, self.floor,
                                   p["ground_friction"], self.dt], [out.x_predicted, out.v_predicted], device),
        }
        if not self.sweeps:
            return kernels
        limit = [model.limit_indices, model.limit_rest_length, self.colour_spring]
        rows = self.sweep_rows
        if self.serial_strain_limit:  # every sweep in one thread: one launch instead of one per colour and sweep
            kernels["limit"] = Replayed(diff_step.shorten_all_colours, 1,
                                        [*limit, self.colour_count, out.x_predicted, self.inv_mass, self.max_stretch,
                                         self.sweeps], [rows], device)
        else:
            first = Replayed(diff_step.copy_positions, count, [out.x_predicted], [rows[0]], device)
            colours = [Replayed(diff_step.shorten_colour, count,
                                [*limit, (k % self.colour_count) * count, rows[k], self.inv_mass, self.max_stretch],
                                [rows[k + 1]], device) for k in range(self.sweeps)]
            kernels["limit"] = _Sequence(first, colours)
        kernels["correct"] = Replayed(diff_step.correct_velocities, count,
                                      [self.world_particles, self.free, model.ground_enabled, out.x_predicted,
                                       out.v_predicted, self.x_limited, self.floor, p["ground_friction"],
                                       1.0 / self.dt], [out.x, out.v], device)
        return kernels

    def copy_state(self, x_in, v_in, x_out, v_out) -> None:
        """x_out, v_out = x_in, v_in (a checkpoint), recorded on a tape if one is active."""
        wp.launch(diff_step.copy_state, self.count, [x_in, v_in], [x_out, v_out], device=self.device)

    def _slot(self, name: str):
        """(array, indices of that name's entries): a scalar field is one entry per world."""
        W = self.world_count
        if name[:2] in ("k_", "d_") and name in MATERIAL_FIELDS:
            table = self.parameters["stiffness" if name[0] == "k" else "damping"]
            return table, np.arange(W) * 3 + _TYPES.index(name[2:])
        return self.parameters[name], np.arange(W)

    def value(self, name: str) -> np.ndarray:
        """A scalar parameter's current value per world, (W,)."""
        array, rows = self._slot(name)
        return array.numpy()[rows].astype(np.float64)

    def set_value(self, name: str, values) -> None:
        """Set a scalar parameter (a float for every world, or one per world) for the next run."""
        array, rows = self._slot(name)
        current = array.numpy().copy()
        current[rows] = values
        array.assign(current)

    def zero_gradients(self) -> None:
        """Zero every parameter's and derived array's gradient (before a run that reuses this Problem)."""
        for array in (*self.parameters.values(), self.inv_mass, self.drag, self.floor):
            array.grad.zero_()
        if self.grippers is not None:
            self.grippers.zero_gradients()

    def gradients(self, names, world_axis: bool) -> dict:
        """name -> the parameter's gradient, shaped as the field: a float per world (W,) or scalar, (n, 3), (3,)."""
        p = self.parameters
        W, n = self.world_count, self.world_particles
        out = {}
        for name in names:
            if name in ("initial_positions", "initial_velocities"):
                grad = p[name].grad.numpy().reshape(W, n, 3)
            elif name == "wind":
                grad = p[name].grad.numpy().reshape(W, 3)
            elif name in ("gripper_waypoints", "collider_friction"):
                out[name] = self._contact_gradient(name, world_axis)
                continue
            elif name[:2] in ("k_", "d_"):
                table = p["stiffness" if name[0] == "k" else "damping"].grad.numpy().reshape(W, 3)
                grad = table[:, _TYPES.index(name[2:])]
            else:
                grad = p[name].grad.numpy().reshape(W)
            grad = np.array(grad, dtype=np.float64 if grad.ndim == 1 else np.float32)
            out[name] = grad if world_axis else (float(grad[0]) if grad.ndim == 1 else grad[0])
        return out

    def _contact_gradient(self, name: str, world_axis: bool):
        """gripper_waypoints: a list per gripper of (K, 3) float32 (a list of such lists per world);
        collider_friction: (C,) float64 per world's colliders ((W, C) for a batch)."""
        if name == "collider_friction":
            return collider_friction_gradient(self, world_axis)
        grad = self.parameters[name].grad.numpy()
        per_world = [[] for _ in range(self.world_count)]
        for slot in ([] if self.grippers is None else self.grippers.slots):
            per_world[slot.world].append(grad[slot.start:slot.start + len(slot.times)].astype(np.float32))
        return per_world if world_axis else per_world[0]


class _Sequence:
    """The GPU's strain limiter: the first row's copy, then one launch per sweep and colour (fixed rows)."""

    def __init__(self, first: Replayed, colours: list):
        self.first, self.colours = first, colours

    def __call__(self, tape, x_predicted, **masses) -> None:
        self.first(tape, x_in=x_predicted)
        for colour in self.colours:
            colour(tape, **masses)


def scenes_of(scene, name: str = "scene") -> list:
    """A Scene or a non-empty list of Scenes as a list, else ConfigurationError naming ``name``."""
    scenes = [scene] if isinstance(scene, Scene) else list(scene) if isinstance(scene, (list, tuple)) else None
    if not scenes or not all(isinstance(sc, Scene) for sc in scenes):
        raise ConfigurationError(f"{name} must be a warp_cloth.Scene or a non-empty list of them, "
                                 f"got {type(scene).__name__}")
    return scenes
