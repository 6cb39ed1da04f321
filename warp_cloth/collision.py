"""The contact passes that end every substep: self-collision, then the scene's colliders.

Only what the scene needs is built and launched: no hash grid, BVH or scratch array exists
without self-collision, and no collider pass runs without colliders.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._validate import positive_float
from .colliders import set_collider_motion  # noqa: F401  (the run loop's, beside the passes)
from .errors import ConfigurationError
from .kernels import colliders, collision
from .meshes import triangles
from .model import Control, Model, State

# Pairs closer than this many thicknesses in the rest shape never collide, so the lattice does not fight itself.
REST_EXCLUSION_THICKNESSES = 2.0
# "auto" triangle search: the grid up to this many particles on CUDA (and always on the CPU), the BVH
# beyond. Measured per substep on an H200 (collision_cost.py): grid 1.28/1.81/1.79x the bare step
# at 64^2/128^2/256^2 against the BVH's 1.69/1.96/2.02x; at 512^2 the grid's 2.86x lost to 2.51x.
GRID_TRIANGLE_SEARCH_MAX_PARTICLES = 1 << 17
TRIANGLE_SEARCHES = ("auto", "grid", "bvh")
# The triangle BVH: Warp's builder (None: SAH on the CPU, LBVH on CUDA) and triangles per leaf.
TRIANGLE_BVH_CONSTRUCTOR = None
TRIANGLE_BVH_LEAF_SIZE = 1


class ContactPasses:
    """Self-collision and obstacle contact for one model, recorded into a solver's step.

    Args:
        model: the finalized Model.
        self_collision: keep the cloth from passing through itself.
        thickness: the distance [m] kept between layers; default the material's thickness.
        friction: Coulomb coefficient between layers.
        triangles: also test particles against the cloth's triangles (a ``wp.Bvh`` of their boxes),
            which stops a layer slipping through a lattice coarser than the thickness; needs faces.
            "auto": on when some face edge is longer than the thickness (particles of that
            diameter would leave gaps a particle could pass), off otherwise.
        triangle_search: how particles find the triangles near them: "grid" (the particle hash
            grid's query, widened by the triangles' reach, then each found corner's triangles),
            "bvh" (a ``wp.Bvh`` of the triangles' boxes, refitted each substep), or "auto" (the
            grid on the CPU and up to GRID_TRIANGLE_SEARCH_MAX_PARTICLES on CUDA, else the BVH).
        iterations: self-collision passes per substep (each rebuilds the hash grid).
        exclusion: rest distance [m] below which pairs never collide; default 2 x thickness.
        grids: how several worlds keep apart in the particle search: "grouped" (one grid whose
            groups are the worlds: one build and one launch for all) or "per_world" (a grid each,
            W host builds per substep). In whole CPU steps grouped was faster (7.9 against 14.6 ms
            at 64 worlds of 176 particles, 8.0 against 9.7 ms at 8 of 1734); the search alone, at
            64 worlds of 4096, favoured per_world 1.8x. On CUDA per_world means W builds a substep.
    """

    def __init__(self, model: Model, *, self_collision: bool = False, thickness: float | None = None,
                 friction: float = 0.3, triangles: bool | str = "auto", triangle_search: str = "auto",
                 iterations: int = 1,
                 exclusion: float | None = None, grids: str = "grouped"):
        self.model = model
        self.self_collision = bool(self_collision)
        self.thickness = model.thickness if thickness is None else positive_float("collision_thickness", thickness)
        self.friction = positive_float("self_collision_friction", friction, allow_zero=True)
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ConfigurationError(f"self_collision_iterations must be an integer >= 1, got {iterations!r}")
        self.iterations = iterations
        self.exclusion = (REST_EXCLUSION_THICKNESSES * self.thickness if exclusion is None
                          else positive_float("self_collision_exclusion", exclusion, allow_zero=True))
        self.use_triangles = False
        if triangle_search not in TRIANGLE_SEARCHES:
            raise ConfigurationError(f"self_collision_triangle_search must be one of {list(TRIANGLE_SEARCHES)}, "
                                     f"got {triangle_search!r}")
        if triangle_search == "auto":
            small = model.particle_count <= GRID_TRIANGLE_SEARCH_MAX_PARTICLES
            triangle_search = "grid" if small or not wp.get_device(model.device).is_cuda else "bvh"
        self.triangle_search = triangle_search
        # Cells twice the query radius: a query visits 2 x 2 x 2 cells instead of 3 x 3 x 3.
        self.cell_size = 2.0 * self.thickness
        self.grid = None
        self.bvh = None
        if grids not in ("grouped", "per_world"):
            raise ConfigurationError(f'grids must be "grouped" or "per_world", got {grids!r}')
        # One world needs no groups: an ungrouped grid sorts narrower keys and its queries skip the
        # per-cell group searches.
        self.grid_mode = "per_world" if model.world_count == 1 else grids
        if triangles == "auto":
            triangles = (model.faces is not None
                         and longest_edge(model.rest_positions, model.world_faces) > self.thickness)
        elif not isinstance(triangles, bool):
            raise ConfigurationError(f'self_collision_triangles must be True, False or "auto", got {triangles!r}')
        if self.self_collision:
            self._build_self_contact(triangles)

    def _grid_builder(self, x: wp.array):
        """A host call that rebuilds the hash grid(s) over positions ``x``, turned (see HASH_ROTATION)."""
        turned = self._turned
        device = self.model.device

        def turn():
            wp.launch(collision.turn_for_hashing, len(x), [x], [turned], device=device)

        if self.grid_mode == "grouped":
            def build_grouped():
                turn()
                self.grid.build(turned, self.cell_size, self._groups)

            return build_grouped
        m = self.model.world_particles
        views = [turned[w * m:(w + 1) * m] for w in range(self.model.world_count)]

        def build_each():
            turn()
            for grid, view in zip(self.world_grids, views, strict=True):
                grid.build(view, self.cell_size)

        return build_each

    @property
    def active(self) -> bool:
        return self.self_collision or self.model.colliders is not None

    def _build_self_contact(self, use_triangles: bool) -> None:
        model = self.model
        device = model.device
        n = model.particle_count
        # A hashed grid: a few cells per particle is plenty, and fewer cells are cheaper to clear per build.
        contact = collision.SelfContact()
        self._turned = wp.zeros(n, dtype=wp.vec3, device=device)  # the positions the grid hashes
        if self.grid_mode == "grouped":
            side = grid_side(n)
            self.grid = wp.HashGrid(side, side, side, device=device)
            self.grid.reserve(n, with_groups=True)  # so the builds inside a captured graph do not allocate
            # Each particle's world is its hash-grid group: worlds never see each other.
            self._groups = wp.array((np.arange(n) // model.world_particles).astype(np.int32), dtype=wp.int32,
                                    device=device)
            self.world_grids = []
            contact.grid = self.grid.id
        else:
            side = grid_side(model.world_particles)  # as a lone world's: the same search, bit for bit
            self.world_grids = [wp.HashGrid(side, side, side, device=device) for _ in range(model.world_count)]
            for grid in self.world_grids:
                grid.reserve(model.world_particles)
            contact.grid = 0
        contact.per_world = int(self.grid_mode == "per_world")
        contact.grids = wp.array([g.id for g in self.world_grids] or [0], dtype=wp.uint64, device=device)
        contact.world_particles = model.world_particles
        contact.thickness = self.thickness
        contact.exclusion = self.exclusion
        contact.friction = self.friction
        contact.rest = wp.array(model.rest_positions, dtype=wp.vec3, device=device)
        contact.dx = wp.zeros(n, dtype=wp.vec3, device=device)
        contact.dv = wp.zeros(n, dtype=wp.vec3, device=device)
        contact.count = wp.zeros(n, dtype=float, device=device)
        contact.bvh = 0
        contact.corner_offsets = wp.zeros(n + 1, dtype=int, device=device)
        contact.corner_triangles = wp.zeros(1, dtype=int, device=device)
        contact.reach = wp.zeros(1, dtype=float, device=device)
        self.contact = contact
        tris = np.zeros((0, 3), dtype=np.int32)
        if use_triangles:
            if model.faces is None:
                raise ConfigurationError(
                    "self_collision_triangles=True needs a cloth with faces; pass faces= or use "
                    "self_collision_triangles=False (particle pairs only)"
                )
            tris = triangles(model.faces).astype(np.int32)
            if self.triangle_search == "bvh":
                self._build_triangle_bvh(tris)
            else:
                self._build_corner_lists(tris)
            self.use_triangles = True
        contact.triangles = wp.array(tris, dtype=wp.vec3i, device=device)

    def _build_triangle_bvh(self, tris: np.ndarray) -> None:
        model = self.model
        # The tree is built once, here, and only refitted after: build it over the rest shape,
        # where it is spatially coherent. Built over coincident points (zeros), its boxes overlap
        # and every GPU query walked most of the tree (13.7 ms per substep at 64^2 on an H100).
        self.bvh, self._triangle_lowers, self._triangle_uppers = triangle_bvh(
            model, tris, TRIANGLE_BVH_CONSTRUCTOR, TRIANGLE_BVH_LEAF_SIZE)
        self.contact.bvh = self.bvh.id

    def _build_corner_lists(self, tris: np.ndarray) -> None:
        """Each particle's triangles (CSR), and hash-grid cells sized for the wider triangle search."""
        model = self.model
        device = model.device
        corners = tris.reshape(-1)
        order = np.argsort(corners, kind="stable")
        offsets = np.zeros(model.particle_count + 1, dtype=np.int32)
        np.cumsum(np.bincount(corners, minlength=model.particle_count), out=offsets[1:])
        self.contact.corner_offsets = wp.array(offsets, dtype=int, device=device)
        self.contact.corner_triangles = wp.array((order // 3).astype(np.int32), dtype=int, device=device)
        # Queries reach thickness + (longest edge / sqrt 3); cells twice that at rest (10 % stretch
        # allowed for) keep a query to 2 x 2 x 2 cells. The reach itself is measured every substep.
        rest_reach = longest_edge(model.rest_positions, tris) / np.sqrt(3.0)
        self.cell_size = 2.0 * (self.thickness + 1.1 * rest_reach)

    def record(self, state_in: State, state: State, control: Control, dt: float, record) -> list:
        """The launches that end a substep, from ``state_in`` into ``state``, as zero-argument callables."""
        model = self.model
        device = model.device
        n = model.particle_count
        plan = []
        if self.self_collision:
            contact = self.contact
            inputs = [contact, control.inv_mass, state.x, state.v, dt]
            grid_triangles = self.use_triangles and self.triangle_search == "grid"
            for _ in range(self.iterations):
                if grid_triangles:
                    plan.append(_named("reach_zero", contact.reach.zero_))
                    threads = min(len(contact.triangles), collision.REACH_THREADS)
                    plan.append(record(collision.triangle_reach, threads, [state.x, contact.triangles, threads],
                                       [contact.reach], device))
                plan.append(_named("hash_grid_build", self._grid_builder(state.x)))
                if grid_triangles:
                    plan.append(record(collision.self_contact_nearby, n, inputs, [], device))
                else:
                    plan.append(record(collision.self_contact_particles, n, inputs, [], device))
                if self.use_triangles and not grid_triangles:
                    plan.append(record(collision.triangle_bounds, len(contact.triangles), [state.x, contact.triangles],
                                       [self._triangle_lowers, self._triangle_uppers], device))
                    plan.append(_named("bvh_refit", self.bvh.refit))
                    plan.append(record(collision.self_contact_triangles, n, inputs, [], device))
                plan.append(record(collision.apply_self_contact, n, [contact], [state.x, state.v], device))
        if model.colliders is not None:
            pose = state.collider_pose
            velocities = [control.collider_linear_velocity, control.collider_angular_velocity]
            if model.colliders_moving:  # carry the pose into the output State, moved by the twist
                plan.append(record(colliders.advance_collider_poses, model.collider_count,
                                   [state_in.collider_pose, *velocities, dt], [pose], device))
            plan.append(record(colliders.collide_with_colliders, n,
                               [model.particles, model.colliders, pose, control.inputs, *velocities, dt],
                               [state.x, state.v], device))
        return plan



def _named(name: str, call):
    """A host call in a recorded plan, with a name for ``Solver.launch_names``."""

    def named():
        call()

    named.launch_name = name
    return named


def longest_edge(points: np.ndarray, faces: np.ndarray) -> float:
    """The longest edge [m] of the polygons ``faces`` (k, corners) over ``points`` (n, 3)."""
    corners = points[faces]
    return float(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max())


def triangle_bvh(model: Model, tris: np.ndarray, constructor=None, leaf_size: int = 1) -> tuple:
    """A ``wp.Bvh`` of the triangles' boxes over the rest shape, grouped by world: (bvh, lowers, uppers).

    Refit it after writing the current boxes into lowers and uppers (``triangle_bounds``).
    """
    corners = model.rest_positions[tris]
    lowers = wp.array(corners.min(axis=1), dtype=wp.vec3, device=model.device)
    uppers = wp.array(corners.max(axis=1), dtype=wp.vec3, device=model.device)
    groups = wp.array((tris[:, 0] // model.world_particles).astype(np.int32), dtype=wp.int32, device=model.device)
    return wp.Bvh(lowers, uppers, constructor=constructor, groups=groups, leaf_size=leaf_size), lowers, uppers


def grid_side(point_count: int) -> int:
    """Cells per axis of a hash grid for this many points: a few cells per point, 8 to 128."""
    return int(np.clip(np.ceil((4.0 * point_count) ** (1.0 / 3.0)), 8, 128))


def hashed_pairs(points, radius: float, device="cpu") -> np.ndarray:
    """All pairs of points closer than ``radius`` [m], through a ``wp.HashGrid``: (m, 2) int, i < j, sorted.

    The same search the self-collision pass runs, exposed for checks and for users' own tools.
    """
    from ._validate import finite_points

    x = finite_points("points", points)
    radius = positive_float("radius", radius)
    device = wp.get_device(device)
    n = len(x)
    positions = wp.array(x, dtype=wp.vec3, device=device)
    grid = wp.HashGrid(*(grid_side(n),) * 3, device=device)
    turned = wp.empty_like(positions)
    wp.launch(collision.turn_for_hashing, n, [positions], [turned], device=device)
    grid.build(turned, 2.0 * radius)
    capacity = max(16 * n, 64)
    while True:
        pairs = wp.zeros(capacity, dtype=wp.vec2i, device=device)
        count = wp.zeros(1, dtype=int, device=device)
        wp.launch(collision.list_hashed_pairs, dim=n, inputs=[grid.id, positions, radius, capacity],
                  outputs=[pairs, count], device=device)
        found = int(count.numpy()[0])
        if found <= capacity:
            break
        capacity = found
    result = pairs.numpy()[:found].astype(np.int64)
    return result[np.lexsort((result[:, 1], result[:, 0]))]
