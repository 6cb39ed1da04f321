"""Model (what does not change in a run), State (what does) and Control (what the world imposes).

The split follows Newton and MuJoCo Warp: a Model is finalized once onto a device; two States are
swapped each step; a Control carries per-step inputs such as wind.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._coloring import color_springs
from ._validate import finite_vector
from .kernels.collision import Colliders
from .kernels.forces import CsrSprings, LatticeSprings
from .kernels.particles import ControlInputs, ParticleModel
from .materials import LATTICE_SPRING_TYPES, SPRING_TYPES
from .scene import Scene

# Springs that strain limiting keeps from over-stretching (bending springs bend, so they stay free).
LIMITED_SPRING_TYPES = ("structural", "shear", "stitch")


class Model:
    """Static arrays of one scene on one device. Build with ``Model.from_scene``.

    Array fields (all Warp arrays on ``device``):
        inv_mass: inverse particle masses [kg^-1], shape [particle_count], float; 0 = pinned.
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
        self = object.__new__(cls)
        cloth = scene.cloth
        device = wp.get_device(device)
        self.device = device
        self.particle_count = cloth.particle_count
        self.gravity = wp.vec3(*scene.gravity)
        self.ground_enabled = int(scene.ground)
        self.ground_height = scene.ground_height
        self.ground_friction = scene.ground_friction
        self.thickness = cloth.material.thickness
        self.contact_radius = 0.5 * cloth.material.thickness
        self.rest_positions = cloth.rest_positions.astype(np.float32)
        self.faces = cloth.faces

        inv_mass = (1.0 / cloth.masses.astype(np.float64)).astype(np.float32)
        inv_mass[scene.pinned] = 0.0
        self.inv_mass_host = inv_mass
        self.free_inv_mass = (1.0 / cloth.masses.astype(np.float64)).astype(np.float32)
        """Each particle's inverse mass when nothing holds it (for grippers that release)."""
        self.pinned = scene.pinned.copy()
        self.inv_mass = wp.array(inv_mass, dtype=float, device=device)
        self.drag = wp.array(cloth.material.air_damping * cloth.areas, dtype=float, device=device)
        self.drag_enabled = int(cloth.material.air_damping > 0.0)
        self.particles = ParticleModel()
        """Inverse mass, drag, gravity and ground, as the struct the kernels take."""
        self.particles.inv_mass = self.inv_mass
        self.particles.drag = self.drag
        self.particles.drag_enabled = self.drag_enabled
        self.particles.gravity = self.gravity
        self.particles.ground_enabled = self.ground_enabled
        self.particles.ground_height = self.ground_height
        self.particles.contact_radius = self.contact_radius
        self.particles.ground_friction = self.ground_friction

        material = cloth.material
        pairs, rest, stiffness, damping, kinds = [], [], [], [], []
        for type_index, spring_type in enumerate(SPRING_TYPES):
            p = cloth.springs[spring_type]
            pairs.append(p)
            rest.append(cloth.rest_lengths(spring_type))
            stiffness.append(np.full(len(p), material.stiffness(spring_type), dtype=np.float32))
            damping.append(np.full(len(p), material.damping(spring_type), dtype=np.float32))
            kinds.append(np.full(len(p), type_index, dtype=np.int32))
        pairs = np.concatenate(pairs).astype(np.int32)
        rest = np.concatenate(rest)
        stiffness = np.concatenate(stiffness)
        damping = np.concatenate(damping)
        kinds = np.concatenate(kinds)
        self.spring_type_counts = [int(np.count_nonzero(kinds == k)) for k in range(len(SPRING_TYPES))]
        self.spring_count = len(pairs)
        self.spring_pairs_host = pairs
        self.spring_stiffness_host = stiffness
        self.spring_damping_host = damping
        self.spring_indices = wp.array(pairs, dtype=wp.vec2i, device=device)
        self.spring_rest_length = wp.array(rest, dtype=float, device=device)
        self.spring_stiffness = wp.array(stiffness, dtype=float, device=device)
        self.spring_damping = wp.array(damping, dtype=float, device=device)

        self._build_adjacency(pairs, rest, stiffness, damping)
        self._build_strain_limit_sets(pairs, rest, kinds)
        # The index-arithmetic kernels are exact only while the springs are the lattice's own.
        self.lattice = cloth.lattice if cloth.lattice is not None and cloth.lattice.describes(cloth) else None
        self.lattice_stiffness = wp.vec3(*(material.stiffness(t) for t in LATTICE_SPRING_TYPES))
        self.lattice_damping = wp.vec3(*(material.damping(t) for t in LATTICE_SPRING_TYPES))
        self.lattice_springs = None
        """The lattice as the struct the index-arithmetic kernels take (None if not a lattice)."""
        if self.lattice is not None:
            self.lattice_springs = LatticeSprings()
            self.lattice_springs.nx = self.lattice.nx
            self.lattice_springs.ny = self.lattice.ny
            self.lattice_springs.spacing_i = self.lattice.spacing_i
            self.lattice_springs.spacing_j = self.lattice.spacing_j
            self.lattice_springs.stiffness = self.lattice_stiffness
            self.lattice_springs.damping = self.lattice_damping
        self._build_colliders(scene.colliders)
        return self

    def _build_colliders(self, colliders: list) -> None:
        """The scene's obstacles as the struct the collision kernel takes (None when there are none)."""
        self.collider_list = list(colliders)
        self.collider_count = len(colliders)
        self.colliders_moving = any(c.moving for c in colliders)
        self.colliders = None
        if not colliders:
            return
        device = self.device
        # wp.Mesh objects must outlive the kernels that read their ids.
        self.collider_meshes = [
            wp.Mesh(points=wp.array(c.vertices, dtype=wp.vec3, device=device),
                    indices=wp.array(c.faces.reshape(-1), dtype=int, device=device))
            if c.kind == 3 else None for c in colliders
        ]
        struct = Colliders()
        struct.count = len(colliders)
        struct.kind = wp.array([c.kind for c in colliders], dtype=int, device=device)
        struct.pose = wp.array([pose_to_transform(c.pose_at(0.0)) for c in colliders], dtype=wp.transform,
                               device=device)
        struct.linear_velocity = wp.zeros(len(colliders), dtype=wp.vec3, device=device)
        struct.angular_velocity = wp.zeros(len(colliders), dtype=wp.vec3, device=device)
        struct.size = wp.array([c.size() for c in colliders], dtype=wp.vec3, device=device)
        struct.mesh = wp.array([0 if m is None else m.id for m in self.collider_meshes], dtype=wp.uint64,
                               device=device)
        struct.friction = wp.array([c.friction for c in colliders], dtype=float, device=device)
        struct.static_friction = wp.array([c.static_friction for c in colliders], dtype=float, device=device)
        self.colliders = struct

    def set_collider_motion(self, now: float, later: float) -> None:
        """Place every moving collider at its pose at ``now`` [s] with the twist that reaches ``later``'s pose."""
        if not self.colliders_moving:
            return
        span = later - now
        poses, linear, angular = [], [], []
        for collider in self.collider_list:
            start, end = collider.pose_at(now), collider.pose_at(later)
            poses.append(pose_to_transform(start))
            linear.append((end[:3, 3] - start[:3, 3]) / span)
            angular.append(rotation_vector(end[:3, :3] @ start[:3, :3].T) / span)
        self.colliders.pose.assign(poses)
        self.colliders.linear_velocity.assign(np.asarray(linear, dtype=np.float32))
        self.colliders.angular_velocity.assign(np.asarray(angular, dtype=np.float32))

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

    def _build_strain_limit_sets(self, pairs, rest, kinds):
        limited_types = [SPRING_TYPES.index(t) for t in LIMITED_SPRING_TYPES]
        selected = np.flatnonzero(np.isin(kinds, limited_types))
        # Springs with both ends pinned can never move: leave them out.
        free_end = (self.inv_mass_host[pairs[selected, 0]] > 0) | (self.inv_mass_host[pairs[selected, 1]] > 0)
        selected = selected[free_end]
        colors = color_springs(pairs[selected], self.particle_count)
        order = np.argsort(colors, kind="stable")
        selected = selected[order]
        counts = np.bincount(colors, minlength=int(colors.max()) + 1 if colors.size else 0)
        self.limit_color_starts = [0, *np.cumsum(counts).tolist()]
        self.limit_count = len(selected)
        self.limit_indices = wp.array(pairs[selected], dtype=wp.vec2i, device=self.device)
        self.limit_rest_length = wp.array(rest[selected], dtype=float, device=self.device)

    def set_inverse_mass(self, indices: np.ndarray, inverse_mass: np.ndarray) -> None:
        """Change particles' inverse mass [kg^-1] (0 pins them), on the device and the host copy."""
        self.inv_mass_host[indices] = inverse_mass
        self.inv_mass.assign(self.inv_mass_host)


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(m)
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        k = int(np.argmax(np.diag(m)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[k, k] - m[i, i] - m[j, j])
        q = [0.0, 0.0, 0.0, (m[j, i] - m[i, j]) / s]
        q[k] = 0.25 * s
        q[i] = (m[i, k] + m[k, i]) / s
        q[j] = (m[j, k] + m[k, j]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def pose_to_transform(pose: np.ndarray) -> wp.transform:
    """A 4x4 homogeneous transform as a wp.transform (translation, quaternion)."""
    return wp.transform(wp.vec3(*pose[:3, 3]), wp.quat(*matrix_to_quaternion(pose[:3, :3])))


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis times angle [rad] of a 3x3 rotation matrix, shape (3,)."""
    q = matrix_to_quaternion(rotation)
    if q[3] < 0.0:
        q = -q
    sine = np.linalg.norm(q[:3])
    if sine < 1e-12:
        return 2.0 * q[:3]
    return q[:3] / sine * 2.0 * np.arctan2(sine, q[3])


def _csr(offsets, neighbor, rest_length, stiffness, damping) -> CsrSprings:
    springs = CsrSprings()
    springs.offsets = offsets
    springs.neighbor = neighbor
    springs.rest_length = rest_length
    springs.stiffness = stiffness
    springs.damping = damping
    return springs


class State:
    """Particle positions [m] and velocities [m s^-1], each shape [particle_count], vec3."""

    def __init__(self, positions: np.ndarray, device):
        self.x = wp.array(positions, dtype=wp.vec3, device=device)
        """Particle positions [m], shape [particle_count], vec3."""
        self.v = wp.zeros(len(positions), dtype=wp.vec3, device=device)
        """Particle velocities [m s^-1], shape [particle_count], vec3."""


class Control:
    """Per-step inputs from the world, kept in device arrays so a captured graph sees updates."""

    def __init__(self, wind, particle_count: int, device):
        self.wind = wp.array([wind], dtype=wp.vec3, device=device)
        """Air velocity [m s^-1], shape [1], vec3."""
        self.pin_velocity = wp.zeros(particle_count, dtype=wp.vec3, device=device)
        """Velocity [m s^-1] of each pinned particle (grippers moving them), shape [particle_count], vec3."""
        self.inputs = ControlInputs()
        """The same arrays as the struct the kernels take."""
        self.inputs.wind = self.wind
        self.inputs.pin_velocity = self.pin_velocity

    def set_wind(self, wind) -> None:
        """Change the air velocity [m s^-1] from the next step on (captured graphs see it too)."""
        self.wind.assign(np.asarray([finite_vector("wind", wind)], dtype=np.float32))
