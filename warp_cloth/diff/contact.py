"""The contact stages that end a differentiable step: self-collision (particle pairs and particle-triangle
contact), then static colliders.

``ContactStages`` records their launches once (``replay.Replayed``) and runs them each step from the
strain limiter's output into the step's rows (``StepArrays.pair_rows``, ``collided``), as the
Simulator's ``ContactPasses`` does after strain limiting: ``self_collision_iterations`` passes of
self-contact (particle pairs, then particle-triangle contacts into the same sums; one Jacobi mean),
then one pass per collider of a world. Kernels: ``kernels/diff_contact.py``, ``kernels/diff_triangles.py``.

Self-collision is the Simulator's (``self_collision_triangles`` as there: True, False, or "auto":
on when some face edge is longer than the thickness), over fixed candidate lists built once from
the rest shape: every pair of a world whose rest distance is at least the exclusion distance, and
every (particle, triangle) of a world where the particle is no corner of the triangle and at least
the exclusion distance from each corner at rest (as the Simulator's lists exclude). The contact
test runs on every candidate each pass, so the lists decide nothing but the cost (pairs ~ n^2 / 2,
particle-triangle candidates ~ n T per world; refused beyond ``MAX_CANDIDATE_PAIRS`` and
``MAX_CANDIDATE_TRIANGLES``), and no derivative treats a candidate set as constant: the contact
switch is the distance test itself. The collision thickness and friction are constants, not parameters.

Colliders: spheres, boxes, capsules and triangle meshes, static or moving (a trajectory, the arm
links of ``arm_colliders=True``). A moving collider follows ``Simulator.run(duration, fps)``: at
each frame's start its pose at that time and the twist that reaches the next frame's pose
(``colliders.set_collider_motion``), advanced each step by ``advance_collider_poses``; those poses
and twists are worked out once, without a tape (``ColliderMotion``: a path is given, not a parameter),
and each step's contact reads its row (``before_step``).
"""

from __future__ import annotations

import itertools

import numpy as np
import warp as wp

from .._validate import check_number
from ..colliders import set_collider_motion
from ..collision import REST_EXCLUSION_THICKNESSES, longest_edge
from ..errors import ConfigurationError
from ..kernels import colliders as collider_kernels
from ..kernels import diff_contact, diff_triangles
from ..meshes import triangles as face_triangles
from .drive import frame_targets
from .replay import Replayed

__all__ = ["MAX_CANDIDATE_PAIRS", "MAX_CANDIDATE_TRIANGLES", "ColliderMotion", "ContactStages", "SelfCollision",
           "triangle_candidates"]

MAX_CANDIDATE_PAIRS = 2_000_000
"""The most particle pairs a differentiable self-collision tests (all pairs of a world: ~2000 particles)."""
MAX_CANDIDATE_TRIANGLES = 2_000_000
"""The most (particle, triangle) candidates it tests per pass (all of a world: a 30 x 30 lattice has 1.5e6)."""


class SelfCollision:
    """The Simulator's self-contact settings: thickness [m] (None: the cloth's), friction, passes per step,
    and particle-triangle contact (True, False or "auto") (its ``collision_thickness``,
    ``self_collision_friction``, ``self_collision_iterations``, ``self_collision_triangles``)."""

    def __init__(self, thickness: float | None = None, friction: float = 0.3, iterations: int = 1,
                 triangles: bool | str = "auto"):
        if not isinstance(triangles, bool) and triangles != "auto":
            raise ConfigurationError(f'self_collision_triangles must be True, False or "auto", got {triangles!r}')
        self.thickness, self.friction, self.iterations = thickness, float(friction), int(iterations)
        self.triangles = triangles


class ColliderMotion:
    """Every step's collider poses (at the step's end) and twists, as ``Simulator.run(duration, fps)`` sets
    and advances them, for ``steps`` steps of ``dt`` [s]: ``poses``, ``linear``, ``angular``, each (steps, C)."""

    def __init__(self, model, *, steps: int, dt: float, duration: float, fps: float):
        fps = check_number("fps", fps, low=0.0, low_open=True, unit="1/s")
        if dt > 1.0 / fps:
            raise ConfigurationError(f"dt = {dt:g} s is longer than a frame (1 / fps = {1.0 / fps:g} s): moving "
                                     f"colliders move frame by frame; use dt <= {1.0 / fps:g} or a lower fps")
        targets, times = frame_targets(duration, dt, fps)
        frame_of_start = {}
        for f, start in enumerate([0, *targets[:-1]]):
            frame_of_start.setdefault(start, f)
        states, control = [model.state(), model.state()], model.control()
        count = model.collider_count
        poses = np.zeros((steps, count, 7), dtype=np.float32)
        linear, angular = np.zeros((2, steps, count, 3), dtype=np.float32)
        for t in range(steps):  # the Simulator's arithmetic: its own host code and kernel
            f = frame_of_start.get(t)
            if f is not None and targets[f] > t:
                set_collider_motion(model, states[0], control, times[f], times[f] + (targets[f] - t) * dt)
            wp.launch(collider_kernels.advance_collider_poses, count,
                      [states[0].collider_pose, control.collider_linear_velocity, control.collider_angular_velocity,
                       dt], [states[1].collider_pose], device=model.device)
            poses[t] = states[1].collider_pose.numpy().reshape(count, 7)
            linear[t] = control.collider_linear_velocity.numpy()
            angular[t] = control.collider_angular_velocity.numpy()
            states.reverse()
        self.poses = wp.array(poses, dtype=wp.transform, device=model.device)
        self.linear = wp.array(linear, dtype=wp.vec3, device=model.device)
        self.angular = wp.array(angular, dtype=wp.vec3, device=model.device)


def triangle_candidates(model, exclusion: float) -> np.ndarray:
    """Every (p, a, b, c) of one world, (a, b, c) a triangle of the cloth (quads split as the Simulator
    splits them), p none of its corners and at least ``exclusion`` [m] from each at rest, (P, 4) int32.

    The rest distances are compared in float32 as ``triangle_contact.particle_triangle`` compares them."""
    n = model.world_particles
    tris = face_triangles(model.world_faces).astype(np.int64)
    rest = np.asarray(model.rest_positions, dtype=np.float32)
    limit = np.float32(exclusion) * np.float32(exclusion)
    rows = []
    for w in range(model.world_count):
        points = rest[w * n:(w + 1) * n]
        nearest = np.full((n, len(tris)), np.inf, dtype=np.float32)
        for k in range(3):
            d = points[:, None, :] - points[tris[:, k]][None, :, :]
            nearest = np.minimum(nearest, (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])
        p, t = np.nonzero(nearest >= limit)  # a corner is at distance 0: never its own triangle
        rows.append(np.concatenate([p[:, None], tris[t]], axis=1) + w * n)
    return np.concatenate(rows).astype(np.int32) if rows else np.zeros((0, 4), dtype=np.int32)


def use_triangles(model, self_collision: SelfCollision, thickness: float) -> bool:
    """Whether particle-triangle contact is on, as ``ContactPasses`` decides it (``self_collision_triangles``)."""
    if self_collision.triangles == "auto":
        return model.faces is not None and longest_edge(model.rest_positions, model.world_faces) > thickness
    if self_collision.triangles and model.faces is None:
        raise ConfigurationError("self_collision_triangles=True needs a cloth with faces; pass faces= or use "
                                 "self_collision_triangles=False (particle pairs only)")
    return bool(self_collision.triangles)


def candidate_pairs(model, exclusion: float) -> np.ndarray:
    """Every (i, j), i < j, of one world whose rest distance is at least ``exclusion`` [m], (P, 2) int32."""
    n, rest = model.world_particles, np.asarray(model.rest_positions, dtype=np.float64)
    pairs = []
    for w in range(model.world_count):
        i, j = np.triu_indices(n, k=1)
        far = np.linalg.norm(rest[w * n + i] - rest[w * n + j], axis=1) >= exclusion
        pairs.append(np.stack([i[far], j[far]], axis=1) + w * n)
    return np.concatenate(pairs).astype(np.int32) if pairs else np.zeros((0, 2), dtype=np.int32)


class ContactStages:
    """A Problem's contact launches after strain limiting: ``pair_passes`` self-contact passes, then
    ``collider_passes`` collider passes (the most colliders a world has)."""

    def __init__(self, problem, self_collision: SelfCollision | None, *, duration: float, fps: float):
        model = problem.model
        self.problem = problem
        colliders = model.colliders
        self.collider_passes = 0 if colliders is None else int(np.diff(colliders.world_start.numpy()).max())
        self.collider_pose = model.state().collider_pose if self.collider_passes else None
        self.still = wp.zeros(model.collider_count, dtype=wp.vec3, device=problem.device)
        """A static collider's twist (zero)."""
        self.motion = None if not model.colliders_moving else ColliderMotion(
            model, steps=max(1, round(duration / problem.dt)), dt=problem.dt, duration=duration, fps=fps)
        self._step = 0
        self.pair_passes, self.pairs, self.triangles = 0, None, None
        if self_collision is not None:
            self.thickness = model.thickness if self_collision.thickness is None else self_collision.thickness
            self.friction = self_collision.friction
            exclusion = REST_EXCLUSION_THICKNESSES * self.thickness
            pairs = candidate_pairs(model, exclusion)
            if len(pairs) > MAX_CANDIDATE_PAIRS:
                raise ConfigurationError(
                    f"self_collision would test {len(pairs):,} particle pairs per pass (more than "
                    f"{MAX_CANDIDATE_PAIRS:,}): value_and_grad tests every pair of a world; use a coarser cloth")
            self.pairs = wp.array(pairs, dtype=wp.vec2i, device=problem.device)
            if use_triangles(model, self_collision, self.thickness):
                self._triangle_candidates(model, exclusion)
            self.rest = wp.array(model.rest_positions, dtype=wp.vec3, device=problem.device)
            self.pair_passes = self_collision.iterations
        self._kernels = None

    def _triangle_candidates(self, model, exclusion: float) -> None:
        size = model.world_count * model.world_particles * len(face_triangles(model.world_faces))
        if size > MAX_CANDIDATE_TRIANGLES:  # checked before the (n, T) distance table is made
            raise ConfigurationError(
                f"self_collision_triangles would test up to {size:,} particle-triangle candidates per pass (more "
                f"than {MAX_CANDIDATE_TRIANGLES:,}): value_and_grad tests every particle against every triangle "
                "of its world; use a coarser cloth or self_collision_triangles=False")
        candidates = triangle_candidates(model, exclusion)
        if len(candidates):
            self.triangles = wp.array(candidates, dtype=wp.vec4i, device=self.problem.device)

    @property
    def active(self) -> bool:
        return bool(self.pair_passes or self.collider_passes)

    def before_step(self, step: int) -> None:
        """The next ``__call__`` is step ``step`` (0-based) of the run: moving colliders read that step's row."""
        self._step = step

    def __call__(self, tape, out, inv_mass) -> None:
        """Run the stages from ``out``'s limited (x, v) into its contact rows, with this step's inverse masses."""
        if self._kernels is None:
            self._kernels = self._record(out)
        pairs, triangles, applies, colliders = self._kernels
        x_in, v_in = out.x_limited_end, out.v_limited_end
        for k, (dx, dv, x_out, v_out) in enumerate(out.pair_rows):
            count = out.counts[k]
            pairs[k](tape, x=x_in, v=v_in, inv_mass=inv_mass, dx=dx, dv=dv, count=count)
            if triangles:  # into the same sums: one Jacobi mean per pass, as the Simulator's
                triangles[k](tape, x=x_in, v=v_in, inv_mass=inv_mass, dx=dx, dv=dv, count=count)
            applies[k](tape, x_in=x_in, v_in=v_in, dx=dx, dv=dv, count=count, x_out=x_out, v_out=v_out)
            x_in, v_in = x_out, v_out
        motion = {}
        if self.motion is not None:
            t = self._step
            motion = {"pose": self.motion.poses[t], "linear_velocity": self.motion.linear[t],
                      "angular_velocity": self.motion.angular[t]}
        for collide, (x_out, v_out) in zip(colliders, out.collided, strict=True):
            collide(tape, x_in=x_in, v_in=v_in, inv_mass=inv_mass, x_out=x_out, v_out=v_out, **motion)
            x_in, v_in = x_out, v_out

    def _record(self, out) -> tuple:
        problem = self.problem
        p, device, count, dt = problem.parameters, problem.device, problem.count, problem.dt
        pairs, triangles, applies = [], [], []
        for k, (dx, dv, x_out, v_out) in enumerate(out.pair_rows):
            x_in, v_in = (out.x_limited_end, out.v_limited_end) if k == 0 else out.pair_rows[k - 1][2:]
            pairs.append(Replayed(diff_contact.self_contact_pairs, len(self.pairs),
                                  [self.pairs, self.rest, float(self.thickness), self.friction, x_in, v_in,
                                   problem.inv_mass, dt], [dx, dv, out.counts[k]], device))
            if self.triangles is not None:
                triangles.append(Replayed(diff_triangles.self_contact_triangles, len(self.triangles),
                                          [self.triangles, float(self.thickness), self.friction, x_in, v_in,
                                           problem.inv_mass, dt], [dx, dv, out.counts[k]], device))
            applies.append(Replayed(diff_contact.apply_pair_sums, count, [x_in, v_in, dx, dv, out.counts[k]],
                                    [x_out, v_out], device))
        colliders = problem.model.colliders
        collide = [Replayed(diff_contact.collide_particles, count,
                            [problem.world_particles, colliders.world_start, colliders.kind, colliders.size,
                             colliders.mesh, colliders.static_friction, slot, out.x_limited_end, out.v_limited_end,
                             self.collider_pose, self.still, self.still, problem.inv_mass, p["thickness"],
                             p["collider_friction"], dt],
                            list(out.collided[slot]), device)
                   for slot in range(self.collider_passes)]
        return pairs, triangles, applies, collide


def collider_friction_gradient(problem, world_axis: bool):
    """Each world's colliders' friction gradient, (C,) float64 ((W, C) for a batch)."""
    grad = problem.parameters["collider_friction"].grad.numpy()
    if problem.model.colliders is None:
        per_world = [np.zeros(0) for _ in range(problem.world_count)]
    else:
        starts = problem.model.colliders.world_start.numpy()
        per_world = [grad[a:b].astype(np.float64) for a, b in itertools.pairwise(starts)]
    return np.stack(per_world) if world_axis else per_world[0]
