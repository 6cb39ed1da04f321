"""Rigid obstacles the cloth cannot enter: spheres, boxes, capsules and triangle meshes, static or moving.

Each collider's shape is given in its body frame; ``pose`` (a 4x4 body-to-world transform) places
it, or ``trajectory`` (a callable ``t -> 4x4``) moves it. ``Simulator.run`` samples a trajectory at
every video frame and moves the body at constant linear and angular velocity in between, the way
grippers move held particles. Particles stay ``thickness / 2`` outside every surface, with
Coulomb friction: they stick while the tangential speed is below ``static_friction`` times the
normal speed removed, and slide losing ``friction`` times it otherwise.

    table = wc.colliders.Box(center=(0, 0, 0.35), half_extents=(0.4, 0.3, 0.35), friction=0.6)
    scene = wc.Scene(cloth, table=table)
    scene.add_collider(wc.colliders.Sphere(center=(0, 0, 0.9), radius=0.1))
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ._validate import check_text, finite_vector, positive_float
from .errors import ConfigurationError
from .poses import pose_matrix as _pose_matrix
from .poses import pose_to_transform, rotation_vector, segment_frame
from .poses import rotation_matrix as _rotation_matrix

__all__ = ["ROBOT_LINK_RADIUS", "Box", "Capsule", "Collider", "Mesh", "Sphere", "link_segments", "robot_links",
           "set_collider_motion"]

SPHERE, BOX, CAPSULE, MESH = 0, 1, 2, 3  # must match kernels/collision.py COLLIDER_*


ROBOT_LINK_RADIUS = 0.04  # [m] the capsule radius of a robot link, as drawn, rendered and collided


def link_segments(origins) -> list:
    """The links of a chain as index pairs (k, k + 1) of consecutive joint origins more than 1 mm apart."""
    return [(k, k + 1) for k in range(len(origins) - 1)
            if np.linalg.norm(np.asarray(origins[k + 1]) - np.asarray(origins[k])) > 1e-3]


class Collider:
    """What every collider has: a body frame (pose or trajectory) and Coulomb friction.

    Args:
        friction: kinetic Coulomb coefficient (>= 0).
        static_friction: static coefficient (>= friction); None: equal to ``friction``.
        pose: fixed body-to-world 4x4 transform; None: the identity.
        trajectory: callable ``t [s] -> 4x4`` body-to-world transform; overrides ``pose``.
        name: a label for messages and metrics.
    """

    kind = -1

    def __init__(self, *, friction: float = 0.5, static_friction: float | None = None, pose=None,
                 trajectory: Callable | None = None, name: str = "", placement=None):
        self.friction = positive_float("friction", friction, allow_zero=True)
        self.static_friction = self.friction if static_friction is None else positive_float(
            "static_friction", static_friction, allow_zero=True)
        if self.static_friction < self.friction:
            raise ConfigurationError(
                f"static_friction ({self.static_friction}) must be >= friction ({self.friction})")
        self.name = check_text("name", name, empty=True) or type(self).__name__.lower()
        self.pose = np.eye(4) if pose is None else _pose_matrix("pose", pose)
        self._placement = np.eye(4) if placement is None else placement  # the shape's frame in the body frame
        if trajectory is not None and not callable(trajectory):
            raise ConfigurationError("trajectory must be a callable t -> 4x4 pose")
        self.trajectory = trajectory
        if trajectory is not None:
            self.pose_at(0.0)  # fail now, not mid-run

    @property
    def moving(self) -> bool:
        return self.trajectory is not None

    def pose_at(self, t: float) -> np.ndarray:
        """The shape-to-world transform at time t [s]: the body's pose (or trajectory) times the shape's placement."""
        body = self.pose if self.trajectory is None else _pose_matrix(f"{self.name} trajectory({t:g})",
                                                                      self.trajectory(t))
        return body @ self._placement

    def size(self) -> tuple:
        """The three shape numbers the kernel reads (see kernels.collision.Colliders)."""
        raise NotImplementedError

    def local_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance [m] of shape-frame points (n, 3) to the surface (negative inside)."""
        raise NotImplementedError

    def signed_distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance [m] of world points (n, 3) to the surface at time t; negative inside."""
        pose = self.pose_at(t)
        local = (np.asarray(points, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]
        return self.local_distance(local)


class Sphere(Collider):
    """A ball of ``radius`` [m] at ``center`` [m] (body frame)."""

    kind = SPHERE

    def __init__(self, center, radius: float, **options):
        placement = np.eye(4)
        placement[:3, 3] = finite_vector("center", center)
        self.radius = positive_float("radius", radius)
        super().__init__(placement=placement, **options)

    def size(self):
        return (self.radius, 0.0, 0.0)

    def local_distance(self, points):
        return np.linalg.norm(points, axis=1) - self.radius


class Box(Collider):
    """A box of ``half_extents`` [m] centred at ``center`` [m], turned by ``rotation`` (3x3 or quaternion xyzw)."""

    kind = BOX

    def __init__(self, center, half_extents, rotation=None, **options):
        center = finite_vector("center", center)
        half = finite_vector("half_extents", half_extents)
        if min(half) <= 0.0:
            raise ConfigurationError(f"half_extents must all be > 0, got {half}")
        self.half_extents = half
        placement = np.eye(4)
        placement[:3, :3] = _rotation_matrix(rotation)
        placement[:3, 3] = center
        super().__init__(placement=placement, **options)

    def size(self):
        return self.half_extents

    @property
    def top(self) -> float:
        """Height [m] of the highest point of the box at time 0."""
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * self.half_extents
        pose = self.pose_at(0.0)
        return float((corners @ pose[:3, :3].T + pose[:3, 3])[:, 2].max())

    def local_distance(self, points):
        q = np.abs(points) - np.asarray(self.half_extents)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)


class Capsule(Collider):
    """The points within ``radius`` [m] of the segment p0-p1 [m] (body frame)."""

    kind = CAPSULE

    def __init__(self, p0, p1, radius: float, **options):
        p0, p1 = np.asarray(finite_vector("p0", p0)), np.asarray(finite_vector("p1", p1))
        self.radius = positive_float("radius", radius)
        self.half_length = 0.5 * float(np.linalg.norm(p1 - p0))
        if self.half_length == 0.0:
            raise ConfigurationError("Capsule p0 and p1 are the same point: use a Sphere")
        super().__init__(placement=segment_frame(p0, p1), **options)

    def size(self):
        return (self.radius, self.half_length, 0.0)

    def local_distance(self, points):
        axis = np.zeros_like(points)
        axis[:, 2] = np.clip(points[:, 2], -self.half_length, self.half_length)
        return np.linalg.norm(points - axis, axis=1) - self.radius


class Mesh(Collider):
    """A triangle mesh (a trimesh.Trimesh or a mesh file) as an obstacle; closed meshes have an inside.

    The side of a point comes from the nearest face's normal, so an open mesh (a single sheet)
    pushes particles to the side its normals face.
    """

    kind = MESH

    def __init__(self, mesh, pose=None, **options):
        from .meshes import _load_trimesh

        loaded = _load_trimesh(mesh)
        if not np.all(np.isfinite(loaded.vertices)):
            raise ConfigurationError("collider mesh has NaN or infinite vertex coordinates")
        self.vertices = np.asarray(loaded.vertices, dtype=np.float64)
        self.faces = np.asarray(loaded.faces, dtype=np.int32)
        extent = self.vertices.max(axis=0) - self.vertices.min(axis=0)
        self.search_distance = float(np.linalg.norm(extent)) + 1.0
        self._trimesh = loaded
        super().__init__(pose=pose, **options)

    def size(self):
        return (self.search_distance, 0.0, 0.0)

    def local_distance(self, points):
        """Brute force over every face (for checks, not speed): the distance to the closest face,
        negative where the point lies behind that face's normal."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        normals = np.cross(b - a, c - a)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        out = np.empty(len(points))
        for row, p in enumerate(np.asarray(points, dtype=np.float64)):
            closest = _closest_on_triangles(p, a, b, c)
            offsets = p - closest
            distances = np.linalg.norm(offsets, axis=1)
            k = int(np.argmin(distances))
            out[row] = distances[k] if offsets[k] @ normals[k] >= 0.0 else -distances[k]
        return out


def _closest_on_triangles(p, a, b, c):
    """The point of each triangle (a[k], b[k], c[k]) closest to p (Ericson's regions), shape (f, 3)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = va + vb + vc
        v, w = vb / denominator, vc / denominator
        result = a + ab * v[:, None] + ac * w[:, None]
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    regions = [
        ((d4 - d3 >= 0) & (d5 - d6 >= 0) & (va <= 0), b + (c - b) * t_bc[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None]),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None]),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, point in regions:  # later entries win, as in Ericson's order of tests
        result = np.where(mask[:, None], point, result)
    return result


def robot_links(gripper, radius: float = ROBOT_LINK_RADIUS, friction: float = 0.5, skip_last: int = 1) -> list:
    """Capsules along a gripper's arm links, moving with its trajectory (add each with ``scene.add_collider``).

    One capsule joins each pair of consecutive joint origins more than 1 mm apart; the last
    ``skip_last`` links (the wrist, next to the cloth the gripper holds) are left out.
    """
    arm, trajectory = gripper.arm, gripper.trajectory
    origins = [frame[:3, 3] for frame in arm.frames(trajectory.q(0.0))]
    pairs = link_segments(origins)
    if skip_last:
        pairs = pairs[:-skip_last]
    links = []
    for a, b in pairs:
        length = float(np.linalg.norm(origins[b] - origins[a]))

        def link_pose(t, a=a, b=b):
            frames = arm.frames(trajectory.q(t))
            return segment_frame(frames[a][:3, 3], frames[b][:3, 3])

        # The body frame is the link's segment frame: the capsule runs along its z axis.
        links.append(Capsule((0.0, 0.0, -0.5 * length), (0.0, 0.0, 0.5 * length), radius, friction=friction,
                             trajectory=link_pose, name=f"{arm.name}_link{a}"))
    return links


def build_colliders(model, placed: list) -> None:
    """Give ``model`` its worlds' obstacles, (world, collider) pairs in world order.

    Sets ``model.collider_list``, ``collider_count``, ``colliders_moving``, ``collider_meshes`` and
    ``colliders``: the constant part as the struct the contact kernel takes (None if there are none).
    Where the colliders are lives in ``State.collider_pose`` (``model.state()`` places them at
    ``pose_at(0.0)``), how they move in ``Control.collider_*_velocity`` (``set_collider_motion``).
    """
    import warp as wp

    from .kernels.colliders import Colliders

    colliders = [c for _, c in placed]
    model.collider_list = colliders
    model.collider_count = len(colliders)
    model.colliders_moving = any(c.moving for c in colliders)
    model.colliders = None
    model.collider_meshes = []
    if not colliders:
        return
    device = model.device
    # wp.Mesh objects must outlive the kernels that read their ids.
    model.collider_meshes = [
        wp.Mesh(points=wp.array(c.vertices, dtype=wp.vec3, device=device),
                indices=wp.array(c.faces.reshape(-1), dtype=int, device=device))
        if c.kind == MESH else None for c in colliders
    ]
    struct = Colliders()
    struct.count = len(colliders)
    starts = np.searchsorted([w for w, _ in placed], np.arange(model.world_count + 1))  # placed in world order
    struct.world_start = wp.array(starts.astype(np.int32), dtype=int, device=device)
    struct.world_particles = model.world_particles
    struct.kind = wp.array([c.kind for c in colliders], dtype=int, device=device)
    struct.size = wp.array([c.size() for c in colliders], dtype=wp.vec3, device=device)
    struct.mesh = wp.array([0 if m is None else m.id for m in model.collider_meshes], dtype=wp.uint64, device=device)
    struct.friction = wp.array([c.friction for c in colliders], dtype=float, device=device)
    struct.static_friction = wp.array([c.static_friction for c in colliders], dtype=float, device=device)
    model.colliders = struct


def set_collider_motion(model, state, control, now: float, later: float) -> None:
    """Place every collider of ``state`` at its pose at ``now`` [s], and give ``control`` the twist that
    reaches ``later``'s pose at constant linear and angular velocity (nothing to do if none moves).

    Call it between frames, before the frame's substeps (or its captured graph) run: each substep
    carries the pose from its input State to its output State, advanced by the twist.
    """
    if not model.colliders_moving:
        return
    span = later - now
    poses, linear, angular = [], [], []
    for collider in model.collider_list:
        start, end = collider.pose_at(now), collider.pose_at(later)
        poses.append(pose_to_transform(start))
        linear.append((end[:3, 3] - start[:3, 3]) / span)
        angular.append(rotation_vector(end[:3, :3] @ start[:3, :3].T) / span)
    state.collider_pose.assign(poses)
    control.collider_linear_velocity.assign(np.asarray(linear, dtype=np.float32))
    control.collider_angular_velocity.assign(np.asarray(angular, dtype=np.float32))
