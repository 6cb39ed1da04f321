"""Shaded, labelled images of a scene through the ray caster: the cloth, the arms, the colliders, the ground.

A ``SceneFrames`` says what is drawn at each video frame (the cloth's positions, each arm's joint
frames, each collider's pose, the ground plane); a ``ShadedRenderer`` builds one ``wp.Mesh`` of
every surface once and, per frame, moves its points, refits it and casts one ray per pixel
(``kernels/camera.py::render_shaded_image``): Lambert plus ambient from one directional light,
two-sided, with shadows. Images are linear RGB (no gamma), so a pixel's value is the shading itself.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import warp as wp

from ..colliders import BOX, CAPSULE, MESH, ROBOT_LINK_RADIUS, SPHERE, link_segments
from ..errors import ConfigurationError
from ..kernels import camera as camera_kernels
from ..poses import segment_frame
from .camera import Camera

__all__ = ["COLORS", "DEFAULT_LIGHT", "SceneFrames", "ShadedRenderer", "arm_names", "collider_color"]

# Linear RGB albedos, 0..1.
COLORS = {
    "cloth": (0.22, 0.47, 0.85),
    "arm": (0.72, 0.72, 0.75),
    "table": (0.58, 0.42, 0.27),
    "collider": (0.35, 0.68, 0.38),
    "ground": ((0.80, 0.80, 0.78), (0.64, 0.64, 0.62)),
    "background": (0.93, 0.95, 0.98),
}
TOOL_RADIUS = 0.015  # [m] the gripper drawn from an arm's flange to its tool point (the grasp)
DEFAULT_LIGHT = (0.35, -0.55, 1.0)  # towards the light: above, in front of the default camera, to its right


def collider_color(collider) -> str:
    """Which COLORS entry draws a collider: an arm's link (``colliders.robot_links``), the table, or another."""
    if collider.kind == CAPSULE and collider.moving and re.search(r"_link\d+$", collider.name):
        return "arm"
    return "table" if collider.name == "table" else "collider"


@dataclass
class SceneFrames:
    """What a picture of a run draws at each video frame.

    ``faces``: the cloth's (f, 3) or (f, 4) particle indices; ``positions``: per frame its (n, 3)
    positions [m]; ``arms``: (name, per frame the chain's joint frames, 4x4 each, base first, and
    optionally the flange-to-tool 4x4, drawn as a thin gripper) per arm;
    ``colliders``: (collider, per frame its shape-to-world 4x4, or one pose for a still one);
    ``ground``: the ground plane's height [m] or None; ``fps``: frames per second.
    """

    faces: np.ndarray
    positions: list
    arms: list = field(default_factory=list)
    colliders: list = field(default_factory=list)
    ground: float | None = None
    fps: float = 30.0
    cloth_name: str = "cloth"

    @property
    def count(self) -> int:
        """The number of video frames."""
        return len(self.positions)

    @classmethod
    def from_simulator(cls, sim, world: int = 0) -> SceneFrames:
        """A one-frame SceneFrames of a Simulator's current state (world ``world``, its arms and colliders)."""
        scene = sim.scenes[world]
        arms = {}
        for gripper in scene.grippers:
            arms.setdefault(id(gripper.arm), (gripper, [gripper.arm.frames(gripper.trajectory.q(sim.time))]))
        arms = arm_names(list(arms.values()))
        colliders = [(c, [c.pose_at(sim.time)]) for c in scene.colliders]
        return cls(faces=scene.cloth.faces, positions=[sim.positions(world)], arms=arms, colliders=colliders,
                   ground=scene.ground_height if scene.ground else None, cloth_name=scene.cloth.name)

    @cached_property
    def _bounds(self) -> np.ndarray:
        return self._measure_bounds()

    def bounds(self) -> np.ndarray:
        """The (2, 3) low and high corners [m] of everything drawn over every frame (the ground aside)."""
        return self._bounds.copy()

    def _measure_bounds(self) -> np.ndarray:
        points = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in self.positions]
        for _, frames, *_ in self.arms:
            origins = np.array([[f[:3, 3] for f in joints] for joints in frames]).reshape(-1, 3)
            points.append(origins - ROBOT_LINK_RADIUS)
            points.append(origins + ROBOT_LINK_RADIUS)
        for collider, poses in self.colliders:
            vertices, _, _ = _collider_mesh(collider)
            for pose in poses:
                points.append(vertices @ pose[:3, :3].T + pose[:3, 3])
        stacked = np.concatenate(points)
        return np.stack([stacked.min(axis=0), stacked.max(axis=0)])


def arm_names(arms: list) -> list:
    """(gripper, joint frames) per distinct arm as (name, joint frames, tool): the arm's name, numbered if
    several, and its flange-to-tool transform."""
    return [(g.arm.name if len(arms) == 1 else f"{g.arm.name}_{k}", frames, np.asarray(g.arm.tool))
            for k, (g, frames) in enumerate(arms)]


def _sphere(radius: float, half_length: float = 0.0, rings: int = 8, segments: int = 16) -> tuple:
    """A UV sphere (or, with ``half_length``, a z-axis capsule): vertices, triangles, unit normals."""
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    latitudes = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 2 * rings + 1)
    rows = []
    for k, phi in enumerate(latitudes):  # the equator twice for a capsule: its two hemispheres' rims
        for shift in ((-half_length, half_length) if k == rings and half_length else
                      (-half_length if phi < 0 else half_length,)):
            rows.append((phi, shift))
    normals, vertices = [], []
    for phi, shift in rows:
        ring = np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.full(segments, np.sin(phi))], 1)
        normals.append(ring)
        vertices.append(radius * ring + [0.0, 0.0, shift])
    triangles = []
    for r in range(len(rows) - 1):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            c, d = a + segments, b + segments
            triangles += [(a, b, d), (a, d, c)]
    return np.concatenate(vertices), np.asarray(triangles), np.concatenate(normals)


def _box(half) -> tuple:
    """A box of half extents ``half``: 4 vertices per side, so each side is shaded flat."""
    vertices, triangles, normals = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            normal = np.zeros(3)
            normal[axis] = sign
            start = len(vertices)
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                corner = np.zeros(3)
                corner[axis], corner[u], corner[v] = sign, cu, cv
                vertices.append(corner * half)
                normals.append(normal)
            triangles += [(start, start + 1, start + 2), (start, start + 2, start + 3)]
    return np.asarray(vertices), np.asarray(triangles), np.asarray(normals)


def _flat(vertices, faces) -> tuple:
    """A triangle mesh with its vertices unshared, so every face is shaded flat by its own normal."""
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces).reshape(-1)]
    a, b, c = corners[0::3], corners[1::3], corners[2::3]
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    return corners, np.arange(len(corners)).reshape(-1, 3), np.repeat(normal, 3, axis=0)


def _collider_mesh(collider) -> tuple:
    """A collider's surface in its shape frame: vertices, triangles, normals."""
    size = collider.size()
    if collider.kind == SPHERE:
        return _sphere(size[0])
    if collider.kind == BOX:
        return _box(np.asarray(size, dtype=np.float64))
    if collider.kind == CAPSULE:
        return _sphere(size[0], size[1])
    if collider.kind == MESH:
        return _flat(collider.vertices, collider.faces)
    raise ConfigurationError(f"cannot draw collider {collider.name!r} of kind {collider.kind}")


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit normals (v, 3) of a triangle mesh's vertices."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)


class ShadedRenderer:
    """Renders the frames of a SceneFrames through one camera: ``image(k)`` -> (rgb, labels).

    ``labels``: per pixel an index into ``names`` ("ground", the cloth's name, each arm's and
    collider's name), -1 for the background. ``light``: direction towards the light; ``ambient``:
    the share of light every surface gets (0..1); ``shadows``: cast them; ``device``: where the rays
    are cast (default Warp's default device).
    """

    def __init__(self, frames: SceneFrames, camera: Camera, *, light=DEFAULT_LIGHT, ambient: float = 0.3,
                 shadows: bool = True, device=None):
        from ..meshes import triangles as split

        if frames.faces is None:
            raise ConfigurationError(f"cloth {frames.cloth_name!r} has no faces to draw: a preview draws a cloth "
                                     "with faces (a grid, a garment, a mesh)")
        self.frames, self.camera = frames, camera
        self.device = wp.get_device(device)  # None: Warp's default device (CUDA when present)
        self.names = ["ground", frames.cloth_name]
        colors = [COLORS["ground"][0], COLORS["cloth"]]
        cloth_triangles = split(np.asarray(frames.faces))
        self._cloth_triangles = cloth_triangles
        parts = [(cloth_triangles, 1)]  # (triangles, label); vertices and normals come per frame
        self._solids = []  # (local vertices, local normals, frame -> its 4x4 pose)
        offset = len(frames.positions[0])
        for name, joint_frames, *tool in frames.arms:
            self.names.append(name)
            colors.append(COLORS["arm"])
            first = [f[:3, 3] for f in joint_frames[0]]
            links = [(a, b, ROBOT_LINK_RADIUS) for a, b in link_segments(first)]
            if tool and np.linalg.norm(np.asarray(tool[0])[:3, 3]) > 1e-3:  # the gripper: flange to tool point
                tip = np.asarray(tool[0])
                joint_frames = [[*joints, joints[-1] @ tip] for joints in joint_frames]
                links.append((len(first) - 1, len(first), TOOL_RADIUS))
                first = [*first, joint_frames[0][-1][:3, 3]]
            for a, b, radius in links:
                length = float(np.linalg.norm(np.asarray(first[b]) - first[a]))
                vertices, triangles, normals = _sphere(radius, 0.5 * length)
                self._solids.append((vertices, normals, lambda k, j=joint_frames, a=a, b=b: segment_frame(
                    j[k][a][:3, 3], j[k][b][:3, 3])))
                parts.append((triangles + offset, len(self.names) - 1))
                offset += len(vertices)
        for collider, poses in frames.colliders:
            vertices, triangles, normals = _collider_mesh(collider)
            self.names.append(collider.name)
            colors.append(COLORS[collider_color(collider)])
            self._solids.append((vertices, normals, lambda k, p=poses: np.asarray(p[k] if len(p) > 1 else p[0],
                                                                                 dtype=np.float64)))
            parts.append((triangles + offset, len(self.names) - 1))
            offset += len(vertices)
        triangles = np.concatenate([t for t, _ in parts]).astype(np.int32)
        labels = np.concatenate([np.full(len(t), label, dtype=np.int32) for t, label in parts])
        self._vertex_count = offset
        d = self.device
        self._points = wp.zeros(offset, dtype=wp.vec3, device=d)
        self._normals = wp.zeros(offset, dtype=wp.vec3, device=d)
        self._triangles = wp.array(triangles.reshape(-1), dtype=int, device=d)
        self._face_label = wp.array(labels, dtype=int, device=d)
        self._label_color = wp.array(np.asarray(colors, dtype=np.float32), dtype=wp.vec3, device=d)
        self._mesh = None
        self._color = wp.zeros((camera.height, camera.width), dtype=wp.vec3, device=d)
        self._label = wp.zeros((camera.height, camera.width), dtype=int, device=d)
        bounds = frames.bounds()
        self._lighting = _lighting(frames.ground, light, ambient, shadows, bounds, camera)
        self._origin = wp.vec3(*camera.pose[:3, 3].tolist())
        self._rays = wp.zeros((camera.height, camera.width), dtype=wp.vec3, device=d)
        camera_kernels.compute_camera_rays(_pinhole(camera), self._rays)
        reach = np.abs(bounds - camera.pose[:3, 3]).max()
        self._far = float(10.0 * reach + 100.0)   # [m] past everything drawn (the ground beyond it is not drawn)

    def _place(self, k: int) -> None:
        """Move the mesh's points to frame ``k``."""
        cloth = np.asarray(self.frames.positions[k], dtype=np.float64)
        vertices, normals = [cloth], [vertex_normals(cloth, self._cloth_triangles)]
        for local, local_normals, pose_at in self._solids:
            pose = pose_at(k)
            vertices.append(local @ pose[:3, :3].T + pose[:3, 3])
            normals.append(local_normals @ pose[:3, :3].T)
        vertices = np.concatenate(vertices)
        self._points.assign(vertices.astype(np.float32))
        self._normals.assign(np.concatenate(normals).astype(np.float32))
        pad = 1e-3 * (1.0 + np.abs(vertices).max())
        self._lighting.low = wp.vec3(*(vertices.min(axis=0) - pad).tolist())
        self._lighting.high = wp.vec3(*(vertices.max(axis=0) + pad).tolist())
        if self._mesh is None:
            self._mesh = wp.Mesh(points=self._points, indices=self._triangles)
        else:
            self._mesh.refit()

    def image(self, k: int) -> tuple:
        """Frame ``k``'s (height, width, 3) uint8 RGB image and (height, width) int32 labels."""
        self._place(k)
        camera_kernels.render_shaded(self._origin, self._rays, self._mesh.id, self._triangles, self._normals,
                                     self._face_label, self._label_color, self._lighting, self._far, self._color,
                                     self._label)
        rgb = np.clip(np.round(self._color.numpy() * 255.0), 0, 255).astype(np.uint8)
        return rgb, self._label.numpy().copy()


def _lighting(ground, light, ambient: float, shadows: bool, bounds: np.ndarray,
              camera: Camera) -> camera_kernels.Lighting:
    from .._validate import check_number, finite_vector

    direction = np.asarray(finite_vector("light", light), dtype=np.float64)
    if np.linalg.norm(direction) == 0.0:
        raise ConfigurationError("light must be a non-zero direction (towards the light)")
    s = camera_kernels.Lighting()
    s.direction = wp.vec3(*(direction / np.linalg.norm(direction)).tolist())
    s.ambient = check_number("ambient", ambient, 0.0, 1.0)
    s.shadows = int(bool(shadows))
    s.ground = int(ground is not None)
    s.ground_height = float(ground or 0.0)
    quarter = max(float(np.max(bounds[1] - bounds[0])) / 4.0, 1e-3)  # squares of about a quarter of the scene
    decade = 10.0 ** np.floor(np.log10(quarter))
    s.ground_check = float(decade * max(m for m in (1.0, 2.0, 5.0) if m * decade <= quarter))
    s.pixel_angle = 1.0 / float(camera.fx)
    s.ground_color_a, s.ground_color_b = (wp.vec3(*c) for c in COLORS["ground"])
    s.background = wp.vec3(*COLORS["background"])
    return s


def _pinhole(camera: Camera):
    from .rendering import _pinhole as pinhole

    return pinhole(camera)
