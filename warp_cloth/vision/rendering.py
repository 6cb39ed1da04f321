"""Rendering: the ray caster that turns a simulated frame into a depth image or a silhouette.

A frame is a Simulator (its current frame, world 0, with its arms' links as capsules) or a
``(positions, faces)`` pair; the kernel (``kernels/camera.py``) casts one ray per pixel at a
``wp.Mesh`` of its triangles.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import ConfigurationError
from ..kernels import camera as camera_kernels
from .camera import Camera

__all__ = ["render_depth", "render_silhouette"]


def _pinhole(camera: Camera) -> camera_kernels.PinholeCamera:
    """The camera as the ray-casting kernel's struct."""
    s = camera_kernels.PinholeCamera()
    s.fx, s.fy, s.cx, s.cy, s.k1, s.k2 = camera.fx, camera.fy, camera.cx, camera.cy, camera.k1, camera.k2
    s.rotation = wp.mat33(*camera.pose[:3, :3].reshape(-1).tolist())
    s.position = wp.vec3(*camera.pose[:3, 3].tolist())
    s.width, s.height = camera.width, camera.height
    return s


def _frame_mesh(source, include_robot: bool) -> tuple:
    """World vertices (v, 3) and triangles (t, 3) of a Simulator's current frame, a RunResult frame, or points."""
    from ..meshes import triangles
    from ..simulator import Simulator

    if isinstance(source, Simulator):
        cloth = source.scene.cloth
        vertices = source.positions(0).astype(np.float64)
        tris = triangles(cloth.faces)
        if include_robot:
            extra = _robot_meshes(source)
            for v, f in extra:
                tris = np.concatenate([tris, f + len(vertices)])
                vertices = np.concatenate([vertices, v])
        return vertices, tris
    if isinstance(source, tuple) and len(source) == 2:
        vertices, faces = source
        return np.asarray(vertices, dtype=np.float64), triangles(np.asarray(faces))
    raise ConfigurationError("render takes a Simulator or a (positions (n, 3), faces) pair")


def _robot_meshes(sim) -> list:
    """Each gripper arm's links as capsule meshes at the simulator's time (the radius USD draws)."""
    import trimesh

    from ..colliders import ROBOT_LINK_RADIUS, link_segments
    from ..poses import segment_frame

    out, seen = [], set()
    for gripper in sim.scene.grippers:
        if id(gripper.arm) in seen:
            continue
        seen.add(id(gripper.arm))
        origins = [f[:3, 3] for f in gripper.arm.frames(gripper.trajectory.q(sim.time))]
        for a, b in link_segments(origins):
            length = float(np.linalg.norm(origins[b] - origins[a]))
            capsule = trimesh.creation.capsule(height=length, radius=ROBOT_LINK_RADIUS, count=[8, 8])
            capsule.apply_transform(segment_frame(origins[a], origins[b]))
            out.append((np.asarray(capsule.vertices), np.asarray(capsule.faces)))
    return out


def render_depth(source, camera: Camera, *, near: float = 0.0, far: float = 100.0, noise: float = 0.0,
                 include_robot: bool = True, seed: int = 0, device=None) -> np.ndarray:
    """Depth image (height, width) float32 [m] of a frame: camera-frame z of the first surface hit, 0 for none.

    ``source``: a Simulator (its current frame, world 0, and its arms' links), or ``(positions, faces)``.
    ``near``/``far`` [m]: the sensor's range (``KINECT_RANGE`` for a Kinect); returns beyond it are 0.
    ``noise``: Gaussian depth noise of ``noise * depth^2`` [m] (``KINECT_NOISE`` for a Kinect).
    """
    if not isinstance(camera, Camera):
        raise ConfigurationError(f"camera must be a warp_cloth.vision.Camera, got {type(camera).__name__}")
    vertices, tris = _frame_mesh(source, include_robot)
    device = wp.get_device(device if device is not None else getattr(source, "device", None))
    mesh = wp.Mesh(points=wp.array(vertices.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(tris.reshape(-1).astype(np.int32), dtype=int, device=device))
    depth = wp.zeros((camera.height, camera.width), dtype=float, device=device)
    wp.launch(camera_kernels.render_depth_image, dim=(camera.height, camera.width),
              inputs=[_pinhole(camera), mesh.id, float(near), float(far)], outputs=[depth], device=device)
    image = depth.numpy().copy()
    if noise:
        hit = image > 0
        image[hit] += np.random.default_rng(seed).normal(size=int(hit.sum())) * noise * image[hit] ** 2
    return image


def render_silhouette(source, camera: Camera, **options) -> np.ndarray:
    """Binary silhouette (height, width) bool: the pixels where the cloth (or the robot) is seen."""
    return render_depth(source, camera, **options) > 0.0
