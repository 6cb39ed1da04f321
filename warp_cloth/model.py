"""Model (what does not change in a run), built from scenes; State and Control (state.py, re-exported here).

The split follows Newton and MuJoCo Warp: a Model is finalized once onto a device and never written
during a run; two States are swapped each step; a Control carries per-step inputs such as wind and the
run's inverse masses.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._coloring import color_springs, interleave_by_colour
from ._memory import check_model_fits
from .colliders import build_colliders
from .errors import ConfigurationError
from .kernels.forces import CsrSprings, LatticeSprings
from .kernels.particles import ParticleModel
from .materials import LATTICE_SPRING_TYPES, SPRING_TYPES
from .poses import pose_to_transform
from .scene import Scene
from .state import Control, State

__all__ = ["LIMITED_SPRING_TYPES", "Control", "Model", "State"]

# Springs that strain limiting keeps from over-stretching (bending springs bend, so they stay free).
LIMITED_SPRING_TYPES = ("structural", "shear", "stitch")


class Model:
    """Static arrays of one scene on one device. Build with ``Model.from_scene``.

    Array fields (all Warp arrays on ``device``):
        inv_mass: inverse particle masses [kg^-1], shape [particle_count], float; 0 = pinned by the
            scene. A run starts its ``Control.inv_mass`` from these and changes only that copy.
        drag: air drag coefficient per particle [kg s^-1], shape [particle_count], float.
        spring_indices: particle pairs of every spring, shape [spring_count], vec2i.
        spring_rest_length: [m], shape [spring_count], float.
        spring_stiffness: [N m^-1], shape [spring_count], float.
        spring_damping: [N s m^-1], shape [spring_count], float.
        adjacency_offsets: CSR row starts per particle, shape [particle_count + 1], int.
        adjacency_neighbor / _rest_length / _stiffness / _damping: one row per spring end,
            shape [2 * spring_count].
        forward_offsets / forward_neighbor / ...: each spring once, at its lower-index end, shape
            [particle_count + 1] and [spring_count].
        limit_indices / limit_rest_length: structural and shear springs sorted by colour, shape
            [limit_count]; ``limit_color_starts`` (host list) holds each colour's first row and
            the end.
    """

    def __init__(self):
        raise TypeError("build a Model with Model.from_scene(scene, device)")

    @classmethod
    def from_scene(cls, scene: Scene, device) -> Model:
        """One scene on ``device``."""
        return cls.from_scenes([scene], device)

    @classmethod
    def from_scenes(cls, scenes: list, device, *, spring_layouts: bool = True, strain_limit_sets: bool = True) -> Model:
        """W scenes of one topology as W independent worlds, one after another in every array.

        World w's particles are ``w * n .. (w + 1) * n - 1`` (n particles per world), its springs
        likewise. Worlds may differ in positions, material, pins, grippers and colliders; they share
        gravity, ground and thickness. Nothing couples two worlds. ``spring_layouts`` False leaves out
        the adjacency and forward fields, ``strain_limit_sets`` False the limit fields (a differentiable
        run reads neither, the latter only with strain limiting: building them is most of a small Model's cost).
        """
        scenes = list(scenes)
        if not scenes or not all(isinstance(sc, Scene) for sc in scenes):
            raise ConfigurationError("a Model needs one or more warp_cloth.Scene objects")
        first = scenes[0]
        _check_same_world(scenes)
        self = object.__new__(cls)
        device = wp.get_device(device)
        self.device = device
        self.world_count = len(scenes)
        n = first.cloth.particle_count
        self.world_particles = n
        """Particles per world."""
        check_model_fits(n, first.cloth.spring_count, len(scenes), device)  # before any device array
        self.particle_count = n * self.world_count
        self.gravity = wp.vec3(*first.gravity)
        self.ground_enabled = int(first.ground)
        self.ground_height = first.ground_height
        self.ground_friction = first.ground_friction
        self.thickness = first.cloth.material.thickness
        self.contact_radius = 0.5 * self.thickness
        self.rest_positions = np.concatenate([sc.cloth.rest_positions for sc in scenes]).astype(np.float32)
        self.initial_positions = np.concatenate([sc.cloth.positions for sc in scenes]).astype(np.float32)
        """Where each world's particles start [m], shape (W n, 3), numpy."""
        self.world_faces = first.cloth.faces
        """One world's faces (its own particle indices), or None."""
        self.faces = None if first.cloth.faces is None else np.concatenate(
            [first.cloth.faces + w * n for w in range(self.world_count)])
        """Every world's faces in global particle indices, or None."""

        free_inv_mass = np.concatenate([1.0 / sc.cloth.masses.astype(np.float64) for sc in scenes]).astype(np.float32)
        self.free_inv_mass = free_inv_mass
        """Each particle's inverse mass when nothing holds it (for grippers that release)."""
        self.pinned = np.concatenate([sc.pinned + w * n for w, sc in enumerate(scenes)])
        inv_mass = free_inv_mass.copy()
        inv_mass[self.pinned] = 0.0
        self.inv_mass_host = inv_mass
        self.inv_mass = wp.array(inv_mass, dtype=float, device=device)
        self.drag = wp.array(np.concatenate([sc.cloth.material.air_damping * sc.cloth.areas for sc in scenes]),
                             dtype=float, device=device)
        self.drag_enabled = int(any(sc.cloth.material.air_damping > 0.0 for sc in scenes))
        self.particles = ParticleModel()
        """Inverse mass, drag, gravity and ground, as the struct the kernels take."""
        self.particles.drag = self.drag
        self.particles.drag_enabled = self.drag_enabled
        self.particles.gravity = self.gravity
        self.particles.ground_enabled = self.ground_enabled
        self.particles.ground_height = self.ground_height
        self.particles.contact_radius = self.contact_radius
        self.particles.ground_friction = self.ground_friction

        world_pairs, kinds = _spring_topology(first.cloth)
        m = len(world_pairs)
        self.world_springs = m
        pairs = np.concatenate([world_pairs + w * n for w in range(self.world_count)]).astype(np.int32)
        # Batches often share one Cloth object between worlds: compute its per-spring arrays once.
        per_cloth: dict = {}

        def once_per_cloth(cloth, name, compute):
            key = (id(cloth), name)
            if key not in per_cloth:
                per_cloth[key] = compute(cloth)
            return per_cloth[key]

        rest = np.concatenate([once_per_cloth(sc.cloth, "rest", _spring_rest_lengths) for sc in scenes])
        stiffness = np.concatenate([once_per_cloth(sc.cloth, "k", lambda c: _spring_coefficients(c, "stiffness"))
                                    for sc in scenes])
        damping = np.concatenate([once_per_cloth(sc.cloth, "d", lambda c: _spring_coefficients(c, "damping"))
                                  for sc in scenes])
        self.spring_type_counts = [int(np.count_nonzero(kinds == k)) * self.world_count
                                   for k in range(len(SPRING_TYPES))]
        self.spring_count = len(pairs)
        self.spring_pairs_host = pairs
        self.spring_stiffness_host = stiffness
        self.spring_damping_host = damping
        self.spring_indices = wp.array(pairs, dtype=wp.vec2i, device=device)
        self.spring_rest_length = wp.array(rest, dtype=float, device=device)
        self.spring_stiffness = wp.array(stiffness, dtype=float, device=device)
        self.spring_damping = wp.array(damping, dtype=float, device=device)

        if spring_layouts:
            self._build_adjacency(pairs, rest, stiffness, damping)
        if strain_limit_sets:
            self._build_strain_limit_sets(world_pairs, rest, kinds)
        self._build_lattice(scenes)
        build_colliders(self, [(w, c) for w, sc in enumerate(scenes) for c in sc.colliders])
        return self

    def state(self, positions=None) -> State:
        """A new State on this model's device: ``positions`` [m] (W n, 3) or the scenes' start, at rest."""
        x = self.initial_positions if positions is None else positions
        poses = [pose_to_transform(c.pose_at(0.0)) for c in self.collider_list]
        return State(x, self.device, collider_poses=poses)

    def control(self, wind=(0.0, 0.0, 0.0)) -> Control:
        """A new Control on this model's device: ``wind`` [m s^-1], the Model's inverse masses, colliders still."""
        return Control(wind, self.particle_count, self.device, inv_mass=self.inv_mass_host,
                       collider_count=self.collider_count)

    def world_of(self, particles) -> np.ndarray:
        """The world of each global particle index."""
        return np.asarray(particles) // self.world_particles

    def _build_lattice(self, scenes: list) -> None:
        # The index-arithmetic kernels are exact only while the springs are the lattice's own, and
        # they read one spacing and one set of coefficients: every world must share them.
        cloth = scenes[0].cloth
        material = cloth.material
        coefficients = [(tuple(sc.cloth.material.stiffness(t) for t in LATTICE_SPRING_TYPES),
                         tuple(sc.cloth.material.damping(t) for t in LATTICE_SPRING_TYPES)) for sc in scenes]
        cloths = {id(sc.cloth): sc.cloth for sc in scenes}  # worlds often share one Cloth: check each once
        same = all(c == coefficients[0] for c in coefficients) and all(
            c.lattice is not None and c.lattice == cloth.lattice and c.lattice.describes(c) for c in cloths.values())
        self.lattice = cloth.lattice if same else None
        self.lattice_stiffness = wp.vec3(*(material.stiffness(t) for t in LATTICE_SPRING_TYPES))
        self.lattice_damping = wp.vec3(*(material.damping(t) for t in LATTICE_SPRING_TYPES))
        self.lattice_springs = None
        """The lattice as the struct the index-arithmetic kernels take (None if not a lattice)."""
        if self.lattice is not None:
            self.lattice_springs = LatticeSprings()
            self.lattice_springs.nx = self.lattice.nx
            self.lattice_springs.ny = self.lattice.ny
            self.lattice_springs.worlds = self.world_count
            self.lattice_springs.spacing_i = self.lattice.spacing_i
            self.lattice_springs.spacing_j = self.lattice.spacing_j
            self.lattice_springs.stiffness = self.lattice_stiffness
            self.lattice_springs.damping = self.lattice_damping

    def _build_adjacency(self, pairs, rest, stiffness, damping):
        n = self.particle_count
        owner = np.concatenate([pairs[:, 0], pairs[:, 1]])
        neighbor = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.argsort(owner, kind="stable")
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(owner, minlength=n), out=offsets[1:])
        device = self.device
        self.adjacency_offsets = wp.array(offsets, dtype=int, device=device)
        self.adjacency_neighbor = wp.array(neighbor[order].astype(np.int32), dtype=int, device=device)
        self.adjacency_rest_length = wp.array(np.tile(rest, 2)[order], dtype=float, device=device)
        self.adjacency_stiffness = wp.array(np.tile(stiffness, 2)[order], dtype=float, device=device)
        self.adjacency_damping = wp.array(np.tile(damping, 2)[order], dtype=float, device=device)
        self.adjacency = _csr(self.adjacency_offsets, self.adjacency_neighbor, self.adjacency_rest_length,
                              self.adjacency_stiffness, self.adjacency_damping)
        """Every spring at both ends (gather), as the struct the kernels take."""
        # Each spring once, at its lower-index end (the CPU's one-pass scatter).
        low, high = pairs.min(axis=1), pairs.max(axis=1)
        order = np.argsort(low, kind="stable")
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(low, minlength=n), out=offsets[1:])
        self.forward_offsets = wp.array(offsets, dtype=int, device=device)
        self.forward_neighbor = wp.array(high[order].astype(np.int32), dtype=int, device=device)
        self.forward_rest_length = wp.array(rest[order], dtype=float, device=device)
        self.forward_stiffness = wp.array(stiffness[order], dtype=float, device=device)
        self.forward_damping = wp.array(damping[order], dtype=float, device=device)
        self.forward = _csr(self.forward_offsets, self.forward_neighbor, self.forward_rest_length,
                            self.forward_stiffness, self.forward_damping)
        """Every spring once, at its lower end (the CPU's scatter), as the struct the kernels take."""

    def _build_strain_limit_sets(self, world_pairs, rest, kinds):
        """Structural, shear and stitch springs by colour; within a colour, world by world.

        Each world is coloured as it would be alone (worlds with the same pins share one
        colouring), so a serial sweep treats every world's springs in the same order as a
        single-world run: a batched world matches its lone run to the bit on the CPU.
        """
        n, m = self.world_particles, self.world_springs
        limited_types = [SPRING_TYPES.index(t) for t in LIMITED_SPRING_TYPES]
        limited = np.flatnonzero(np.isin(kinds, limited_types))
        per_world = []  # (selected spring rows of this world, their colours)
        colourings = {}
        for w in range(self.world_count):
            inv_mass = self.inv_mass_host[w * n:(w + 1) * n]
            # Springs with both ends pinned can never move: leave them out.
            free_end = (inv_mass[world_pairs[limited, 0]] > 0) | (inv_mass[world_pairs[limited, 1]] > 0)
            selected = limited[free_end]
            key = selected.tobytes()
            if key not in colourings:
                colours = color_springs(world_pairs[selected], n)
                order = np.argsort(colours, kind="stable")
                colourings[key] = (selected[order], colours[order])
            rows, colours = colourings[key]
            per_world.append((rows + w * m, colours))
        selected, starts = interleave_by_colour(per_world)
        pairs = self.spring_pairs_host
        self.limit_color_starts = starts
        self.limit_count = len(selected)
        self.limit_indices = wp.array(pairs[selected], dtype=wp.vec2i, device=self.device)
        self.limit_rest_length = wp.array(rest[selected], dtype=float, device=self.device)


def _spring_topology(cloth) -> tuple:
    """One cloth's spring pairs by type, (m, 2), and each spring's type index, (m,)."""
    pairs = [cloth.springs[t] for t in SPRING_TYPES]
    kinds = [np.full(len(p), k, dtype=np.int32) for k, p in enumerate(pairs)]
    return np.concatenate(pairs).astype(np.int32), np.concatenate(kinds)


def _spring_rest_lengths(cloth) -> np.ndarray:
    return np.concatenate([cloth.rest_lengths(t) for t in SPRING_TYPES])


def _spring_coefficients(cloth, which: str) -> np.ndarray:
    coefficient = getattr(cloth.material, which)
    return np.concatenate([np.full(len(cloth.springs[t]), coefficient(t), dtype=np.float32) for t in SPRING_TYPES])


def _check_same_world(scenes: list) -> None:
    """Worlds of one Model share the topology and the world's constants; say which differs."""
    first = scenes[0]
    pairs, _ = _spring_topology(first.cloth)
    for w, scene in enumerate(scenes[1:], start=1):
        what = None
        if scene.cloth is first.cloth:
            pass
        elif scene.cloth.particle_count != first.cloth.particle_count:
            what = f"{scene.cloth.particle_count} particles, world 0 has {first.cloth.particle_count}"
        elif not np.array_equal(_spring_topology(scene.cloth)[0], pairs):
            what = "different springs (every world needs the same topology)"
        elif (scene.cloth.faces is None) != (first.cloth.faces is None) or (
                scene.cloth.faces is not None and not np.array_equal(scene.cloth.faces, first.cloth.faces)):
            what = "different faces"
        if what is not None:
            pass
        elif scene.gravity != first.gravity:
            what = f"gravity {scene.gravity}, world 0 has {first.gravity}"
        elif (scene.ground, scene.ground_height, scene.ground_friction) != (
                first.ground, first.ground_height, first.ground_friction):
            what = "a different ground plane"
        elif scene.cloth.material.thickness != first.cloth.material.thickness:
            what = "a different material thickness"
        if what is not None:
            raise ConfigurationError(f"scene {w} of the batch has {what}; worlds of one Simulator share "
                                     "topology, gravity, ground and thickness")


def _csr(offsets, neighbor, rest_length, stiffness, damping) -> CsrSprings:
    springs = CsrSprings()
    springs.offsets = offsets
    springs.neighbor = neighbor
    springs.rest_length = rest_length
    springs.stiffness = stiffness
    springs.damping = damping
    return springs
