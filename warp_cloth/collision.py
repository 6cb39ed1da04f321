"""The contact passes that end every substep: self-collision, then the scene's colliders.

Only what the scene needs is built and launched: no hash table, BVH or scratch array exists
without self-collision, and no collider pass runs without colliders.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._validate import positive_float
from .errors import ConfigurationError
from .kernels import colliders, hashing, neighbours, self_contact, triangle_contact
from .meshes import triangles
from .model import Control, Model, State
from .spatial_hash import SpatialHashTable, _named, hashed_pairs
from .triangle_geometry import corner_reach, csr, device_ints, longest_edge, shortest_edge, triangle_owners

__all__ = ["ContactPasses", "hashed_pairs", "list_capacities", "longest_edge", "shortest_edge", "triangle_bvh"]

# Pairs closer than this many thicknesses in the rest shape never collide, so the lattice does not fight itself.
REST_EXCLUSION_THICKNESSES = 2.0
# "auto" triangle search: the hash on the CPU (and on CUDA up to this many particles), the BVH beyond.
# CPU, 30 x 30, ratio to the (fused) bare step, hash (neighbour lists) / hash (full search every substep) /
# BVH (collision_cost.py --sweep --repeats 15 --substeps 20 --clock thread, 2-core CPU loaded by other jobs,
# Warp 1.20.1, benchmarks/results/collision_sweep_cpu.csv): hanging 1.39/2.96/3.28 (h = s/2),
# 1.35/2.17/3.33 (s/10), 1.29/1.96/3.08 (s/40), 1.32/2.13/3.44 (2 mm on 80 mm); folded 1.91/7.87/8.20,
# 1.70/4.74/5.61, 1.71/4.71/5.99, 1.71/4.83/6.12: the hash with lists wins everywhere.
# CUDA: measured on an H200 with the earlier wp.HashGrid search (grid 1.28/1.81/1.79x the bare step
# at 64^2/128^2/256^2 against the BVH's 1.69/1.96/2.02x; at 512^2 the grid's 2.86x lost to 2.51x);
# re-measure with `collision_cost.py --device cuda --sweep --sizes 256` (the lists not yet measured there).
GRID_TRIANGLE_SEARCH_MAX_PARTICLES = 1 << 17
TRIANGLE_SEARCHES = ("auto", "grid", "bvh")
# The triangle BVH: Warp's builder (None: SAH on the CPU, LBVH on CUDA) and triangles per leaf.
TRIANGLE_BVH_CONSTRUCTOR = None
TRIANGLE_BVH_LEAF_SIZE = 1
# Hash cells are this many query radii wide (rest reach): a query overlaps 1 or 2 cells a side. Per
# visited cell a query pays a hash and a slot lookup, per candidate one contiguous read: on the
# CPU (collision_cost.py --sweep, 30 x 30) 3 beat 2 by 2-10 % and 1 by 30-60 %; 4 was as good as 3.
CELL_RADII = 3.0
# Neighbour lists (kernels/neighbours.py): the hash search runs only when two particles' displacements
# since the last one could differ by more than 2 NEIGHBOUR_TRIGGER x the margin (2% under the 1 that
# completeness needs, for rounding); between, each substep tests only the listed candidates. The margin [m]
# is the larger of MARGIN_THICKNESSES x the thickness and MARGIN_EDGES x the shortest rest edge: wider lists,
# rarer builds.
# False: the full search every substep (the triangle search "grid" before the lists; for comparison).
USE_NEIGHBOUR_LISTS = True
# On the CPU the flag is host memory: read it and skip the build's launches (~35 us a substep at 30 x 30)
# instead of launching them to find it down. False: the CUDA way (each launch reads the flag), for tests.
HOST_GATED_REBUILD = True
NEIGHBOUR_TRIGGER = 0.49
# At most MARGIN_RING x (shortest edge - thickness), where the edge is the longer: the lattice's own ring of
# neighbours then stays out of the lists. Measured (collision_cost.py --sweep, 30 x 30): 1.0 and 0.5 listed
# that ring at h = s/2 (thickness + margin = the spacing), which a folded cloth then tested every substep
# (2.4x the bare step); 0.75 and 0.35 everywhere rebuilt a hanging cloth a third more often (2.1x in its
# first 0.2 s); 0.45 alone kept the ring of a folded, slightly compressed cloth (2.2x at 1/2).
MARGIN_THICKNESSES = 0.75
MARGIN_EDGES = 0.45
MARGIN_RING = 0.75
# With neighbour lists the table serves only the lists' builds (and an overflowed particle's search):
# its cells are this many build radii wide.
LIST_CELL_RADII = 3.0


class ContactPasses:
    """Self-collision and obstacle contact for one model, recorded into a solver's step.

    Args:
        model: the finalized Model.
        self_collision: keep the cloth from passing through itself.
        thickness: the distance [m] kept between layers; default the material's thickness.
        friction: Coulomb coefficient between layers.
        triangles: also test particles against the cloth's triangles, which stops a layer slipping
            through a lattice coarser than the thickness; needs faces. "auto": on when some face
            edge is longer than the thickness (particles of that diameter would leave gaps a
            particle could pass), off otherwise.
        triangle_search: how particles find the triangles near them: "grid" (the particle spatial
            hash's query, widened by the triangles' reach, then each found corner's triangles),
            "bvh" (a ``wp.Bvh`` of the triangles' boxes, refitted each substep), or "auto" (the
            hash on the CPU and up to GRID_TRIANGLE_SEARCH_MAX_PARTICLES on CUDA, else the BVH).
        iterations: self-collision passes per substep (each rebuilds the hash table).
        exclusion: rest distance [m] below which pairs never collide; default 2 x thickness.
    """

    def __init__(self, model: Model, *, self_collision: bool = False, thickness: float | None = None,
                 friction: float = 0.3, triangles: bool | str = "auto", triangle_search: str = "auto",
                 iterations: int = 1, exclusion: float | None = None):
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
        self.grid = None
        """The particles' SpatialHashTable (None without self-collision)."""
        self.bvh = None
        self.lists = None
        """The NeighbourLists struct (kernels/neighbours.py), or None where each substep searches in full."""
        if triangles == "auto":
            triangles = (model.faces is not None
                         and longest_edge(model.rest_positions, model.world_faces) > self.thickness)
        elif not isinstance(triangles, bool):
            raise ConfigurationError(f'self_collision_triangles must be True, False or "auto", got {triangles!r}')
        if self.self_collision:
            self._build_self_contact(triangles)

    @property
    def active(self) -> bool:
        return self.self_collision or self.model.colliders is not None

    @property
    def kernel_modules(self) -> tuple:
        """The kernel modules these passes launch (for loading them before the first step)."""
        modules = (colliders,) if self.model.colliders is not None else ()
        if self.self_collision:
            modules += (hashing, self_contact) + ((triangle_contact,) if self.use_triangles else ())
        return modules

    @property
    def cell_size(self) -> float:
        """The spatial hash's cell width [m]."""
        return self.grid.cell_width

    def _build_self_contact(self, use_triangles: bool) -> None:
        model = self.model
        device = model.device
        n = model.particle_count
        contact = self_contact.SelfContact()
        contact.world_particles = model.world_particles
        contact.thickness = self.thickness
        contact.exclusion = self.exclusion
        contact.friction = self.friction
        contact.rest = wp.array(model.rest_positions, dtype=wp.vec3, device=device)
        contact.corner_offsets = wp.zeros(n + 1, dtype=int, device=device)
        contact.corner_triangles = wp.zeros(1, dtype=int, device=device)
        self.contact = contact
        # The passes' per-particle sums, cleared by each apply.
        self.dx = wp.zeros(n, dtype=wp.vec3, device=device)
        self.dv = wp.zeros(n, dtype=wp.vec3, device=device)
        self.count = wp.zeros(n, dtype=float, device=device)
        self.reach = wp.zeros(1, dtype=float, device=device)
        """[1]: the largest distance [m] from a point of a triangle to its nearest corner, this substep."""
        self.grid = SpatialHashTable(n, model.world_particles, CELL_RADII * self.thickness, device)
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
        if USE_NEIGHBOUR_LISTS and (self.triangle_search == "grid" or not self.use_triangles):
            self._build_neighbour_lists(tris)

    def _build_neighbour_lists(self, tris: np.ndarray) -> None:
        """Lists, margin and capacities, sized from the rest shape; cells sized for the build's query."""
        model, device, h = self.model, self.model.device, self.thickness
        n = model.particle_count
        rest = model.rest_positions[:model.world_particles]
        world_tris = triangles(model.world_faces) if model.world_faces is not None else tris[:0]
        shortest = shortest_edge(rest, world_tris) if len(world_tris) else 0.0
        margin = max(MARGIN_THICKNESSES * h, MARGIN_EDGES * shortest)
        if shortest > h:  # keep the lattice's own ring out of the lists
            margin = min(margin, MARGIN_RING * (shortest - h))
        owner, reach = triangle_owners(model.rest_positions, tris)
        # Capacity: the candidates of three layers at the rest density (area per particle); more
        # only where the cloth piles up, and those particles search again instead (never miss).
        if len(world_tris):
            corners = rest[world_tris]
            area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                        axis=1).sum() / max(len(rest), 1)
        else:
            area = (2.0 * h) ** 2
        within = h + margin
        pair_capacity, face_capacity = list_capacities(within, area)
        lists = neighbours.NeighbourLists()
        lists.margin = margin
        lists.trigger = NEIGHBOUR_TRIGGER * margin
        lists.pair_capacity = pair_capacity
        lists.face_capacity = face_capacity if self.use_triangles else 0
        lists.pairs = wp.zeros(n * pair_capacity, dtype=int, device=device)
        lists.pair_count = wp.zeros(n, dtype=int, device=device)
        lists.faces = wp.zeros(max(n * lists.face_capacity, 1), dtype=int, device=device)
        lists.face_count = wp.zeros(n, dtype=int, device=device)
        lists.pair_distance = wp.zeros(n * pair_capacity, dtype=float, device=device)
        lists.face_distance = wp.zeros(max(n * lists.face_capacity, 1), dtype=float, device=device)
        lists.moved = wp.zeros(2, dtype=float, device=device)
        empty = float(neighbours.EMPTY_BOX)
        partial = [[empty] * 3, [-empty] * 3] * int(neighbours.BOX_SLOTS)  # empty boxes
        lists.box = wp.array([[0.0] * 3] * 2 + partial, dtype=wp.vec3, device=device)
        # Outside the lists' struct, which every substep's passes take: only the build reads these.
        self.owned = neighbours.OwnedTriangles()
        self.owned.offsets, self.owned.triangles = csr(owner, n, device)
        self.owner = device_ints(owner, device)
        lists.x_build = wp.full(n, wp.vec3(1.0e18), dtype=wp.vec3, device=device)  # far: the first pass builds
        lists.displacement = wp.zeros(n, dtype=wp.vec3, device=device)
        lists.reach = wp.zeros(1, dtype=float, device=device)
        lists.rebuild = wp.ones(1, dtype=int, device=device)
        lists.builds = wp.zeros(1, dtype=int, device=device)
        self.lists = lists
        self.grid.cell_width = LIST_CELL_RADII * (within + 1.1 * reach)

    def neighbour_counts(self) -> dict:
        """The lists as of their last build (numpy, per particle): "pairs", "faces" (true counts),
        "overflowed" (a particle that searches again each substep), and "builds" (how many builds
        have run since the Simulator was made); None without neighbour lists."""
        if self.lists is None:
            return None
        pairs, faces = self.lists.pair_count.numpy(), self.lists.face_count.numpy()
        return {"pairs": pairs, "faces": faces, "builds": int(self.lists.builds.numpy()[0]),
                "overflowed": (pairs > self.lists.pair_capacity) | (faces > self.lists.face_capacity)}

    def _build_triangle_bvh(self, tris: np.ndarray) -> None:
        # The tree is built once, here, and only refitted after: build it over the rest shape,
        # where it is spatially coherent. Built over coincident points (zeros), its boxes overlap
        # and every GPU query walked most of the tree (13.7 ms per substep at 64^2 on an H100).
        self.bvh, self._triangle_lowers, self._triangle_uppers = triangle_bvh(
            self.model, tris, TRIANGLE_BVH_CONSTRUCTOR, TRIANGLE_BVH_LEAF_SIZE)

    def _build_corner_lists(self, tris: np.ndarray) -> None:
        """Each particle's triangles (CSR), and hash cells sized for the wider triangle search."""
        model = self.model
        device = model.device
        self.contact.corner_offsets, self.contact.corner_triangles = csr(tris.reshape(-1), model.particle_count,
                                                                          device, per=3)
        # Queries reach thickness + reach; the cells follow that radius at rest (10 % stretch allowed
        # for), not the thickness: at 2 mm on an 8 cm lattice a thickness-sized cell made a query
        # walk thousands of cells. The reach itself is measured every substep.
        self.grid.cell_width = CELL_RADII * (self.thickness + 1.1 * corner_reach(model.rest_positions, tris))

    def record(self, state_in: State, state: State, control: Control, dt: float, record) -> list:
        """The launches that end a substep, from ``state_in`` into ``state``, as zero-argument callables."""
        plan = []
        if self.self_collision:
            for _ in range(self.iterations):
                plan += self._record_self_contact(state, control, dt, record)
        if self.model.colliders is not None:
            plan += self._record_colliders(state_in, state, control, dt, record)
        return plan

    def _record_listed_contact(self, state: State, control: Control, dt: float, record) -> list:
        """One self-contact pass through the neighbour lists: check how far apart the particles' displacements
        spread; if too far (a device flag, so no readback), measure the reach, rebuild the hash and the lists;
        test; apply."""
        model, contact, lists, device = self.model, self.contact, self.lists, self.model.device
        n = model.particle_count
        plan = [record(neighbours.neighbour_check, n, [state.x], [lists], device),
                record(neighbours.neighbour_spread, 1, [], [lists], device)]
        plan += self.record_rebuild(state, record)
        sums = [self.dx, self.dv, self.count]
        plan.append(record(neighbours.self_contact_listed, n,
                           [contact, state.x, state.v, control.inv_mass, self.grid.table, dt], [lists, *sums], device))
        plan.append(record(self_contact.apply_self_contact, n, sums, [state.x, state.v], device))
        return plan

    def record_rebuild(self, state: State, record) -> list:
        """The neighbour lists' rebuild over ``state``'s positions (the owner reach, the hash, the lists), as
        zero-argument callables that run only while the rebuild flag is up: on the CPU one host call
        that reads the flag, elsewhere launches that each read it (no readback, graph-safe)."""
        model, contact, lists, device = self.model, self.contact, self.lists, self.model.device
        gate = lists.rebuild
        rebuild = []
        if self.use_triangles:
            threads = min(len(contact.triangles), triangle_contact.REACH_THREADS if device.is_cuda else 1)
            rebuild.append(record(triangle_contact.zero_reach, 1, [gate], [self.reach], device))
            rebuild.append(record(neighbours.owner_reach, threads,
                                  [contact.triangles, self.owner, state.x, threads, gate], [self.reach], device))
        rebuild += self.grid.build_stages(state.x, record, gate=gate)
        rebuild.append(record(neighbours.build_neighbour_lists, model.particle_count,
                              [contact, self.owned, state.x, self.grid.table, self.reach], [lists], device))
        if device.is_cpu and HOST_GATED_REBUILD:
            return [_named("neighbour_rebuild", _run_if(gate.numpy(), rebuild))]
        return rebuild

    def _record_self_contact(self, state: State, control: Control, dt: float, record) -> list:
        """One self-contact pass over ``state``: measure the reach, rebuild the hash, find, apply."""
        if self.lists is not None:
            return self._record_listed_contact(state, control, dt, record)
        model, contact, device = self.model, self.contact, self.model.device
        n = model.particle_count
        sums = [self.dx, self.dv, self.count]
        inputs = [contact, state.x, state.v, control.inv_mass]
        grid_triangles = self.use_triangles and self.triangle_search == "grid"
        plan = []
        if grid_triangles:
            threads = min(len(contact.triangles), triangle_contact.REACH_THREADS if device.is_cuda else 1)
            plan.append(_named("reach_zero", self.reach.zero_))
            plan.append(record(triangle_contact.triangle_reach, threads,
                               [contact.triangles, state.x, threads, self.grid.open_gate], [self.reach], device))
        plan += self.grid.build_stages(state.x, record)
        if grid_triangles:
            plan.append(record(triangle_contact.self_contact_nearby, n, [*inputs, self.grid.table, self.reach, dt],
                               sums, device))
        else:
            plan.append(record(self_contact.self_contact_particles, n, [*inputs, self.grid.table, dt], sums, device))
        if self.use_triangles and not grid_triangles:  # the BVH
            plan.append(record(triangle_contact.triangle_bounds, len(contact.triangles),
                               [contact.triangles, state.x], [self._triangle_lowers, self._triangle_uppers], device))
            plan.append(_named("bvh_refit", self.bvh.refit))
            plan.append(record(triangle_contact.self_contact_triangles, n, [*inputs, self.bvh.id, dt], sums, device))
        plan.append(record(self_contact.apply_self_contact, n, sums, [state.x, state.v], device))
        return plan

    def _record_colliders(self, state_in: State, state: State, control: Control, dt: float, record) -> list:
        """Advance the colliders' poses into ``state`` (if any moves), then push the particles out of them."""
        model, device = self.model, self.model.device
        pose = state.collider_pose
        velocities = [control.collider_linear_velocity, control.collider_angular_velocity]
        plan = []
        if model.colliders_moving:  # carry the pose into the output State, moved by the twist
            plan.append(record(colliders.advance_collider_poses, model.collider_count,
                               [state_in.collider_pose, *velocities, dt], [pose], device))
        plan.append(record(colliders.collide_with_colliders, model.particle_count,
                           [model.particles, model.colliders, pose, control.inputs, *velocities, dt],
                           [state.x, state.v], device))
        return plan


def list_capacities(within: float, area: float) -> tuple:
    """(pair, face) list slots per particle for candidates within ``within`` [m] on cloth of ``area``
    [m^2] per particle: three layers' worth (a fold and a bit), bounded; a fuller particle searches again."""
    pairs = int(np.clip(np.ceil(3.0 * np.pi * within ** 2 / area) + 8, 16, 128))
    faces = int(np.clip(np.ceil(6.0 * np.pi * (within + 0.5 * np.sqrt(area)) ** 2 / area) + 8, 24, 256))
    return pairs, faces


def _run_if(flag: np.ndarray, stages: list):
    """A host call that runs ``stages`` only while flag[0] != 0 (``flag``: a view of a CPU array)."""

    def run():
        if flag[0]:
            for stage in stages:
                stage()

    return run


def triangle_bvh(model: Model, tris: np.ndarray, constructor=None, leaf_size: int = 1) -> tuple:
    """A ``wp.Bvh`` of the triangles' boxes over the rest shape, grouped by world: (bvh, lowers, uppers).

    Refit it after writing the current boxes into lowers and uppers (``triangle_bounds``).
    """
    corners = model.rest_positions[tris]
    lowers = wp.array(corners.min(axis=1), dtype=wp.vec3, device=model.device)
    uppers = wp.array(corners.max(axis=1), dtype=wp.vec3, device=model.device)
    groups = wp.array((tris[:, 0] // model.world_particles).astype(np.int32), dtype=wp.int32, device=model.device)
    return wp.Bvh(lowers, uppers, constructor=constructor, groups=groups, leaf_size=leaf_size), lowers, uppers
