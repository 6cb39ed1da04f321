"""What the environments observe: key points, every particle, the pickers, or a top-down depth image.

| name | shape (one world) | what |
|---|---|---|
| ``keypoints`` | (4, 3) float32 [m] | the towel's corners in SoftGym's ``_get_key_point_idx`` order |
| ``positions`` | (n, 3) float32 [m] | every particle |
| ``pickers`` | (P, 4) float32 | each picker's position [m] and 1 while it holds a particle |
| ``depth`` | (S, S) float32 [m] | the top-down camera's depth image (0: nothing seen), S = ``image_size`` |
| ``silhouette`` | (S, S) uint8 | 1 where the camera sees the cloth |

SoftGym's ``key_point`` observation appends the pickers' positions; ``observation=["keypoints",
"pickers"]`` gives both (a Dict space).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..meshes import triangles
from ..vision.camera import Camera
from ..vision.rendering import render_depth

__all__ = ["OBSERVATIONS", "Observer"]

OBSERVATIONS = ("keypoints", "positions", "pickers", "depth", "silhouette")
FOV_DEG = 58.5  # the library's default (a Kinect's horizontal field of view)


class Observer:
    """Builds the observation space for ``names`` and reads the observations of every world."""

    def __init__(self, task, names: list, cloth, pickers: int, image_size: int):
        self.task = task
        self.names = list(names)
        self.image_size = image_size
        self.keypoint_indices = task.keypoints(cloth)
        self.triangles = triangles(cloth.faces)
        height = task.camera_height()
        self.far = 2.0 * height
        shapes = {
            "keypoints": spaces.Box(-np.inf, np.inf, (len(self.keypoint_indices), 3), np.float32),
            "positions": spaces.Box(-np.inf, np.inf, (cloth.particle_count, 3), np.float32),
            "pickers": spaces.Box(np.tile(np.array([-np.inf, -np.inf, -np.inf, 0.0], np.float32), (pickers, 1)),
                                  np.tile(np.array([np.inf, np.inf, np.inf, 1.0], np.float32), (pickers, 1)),
                                  dtype=np.float32),
            "depth": spaces.Box(0.0, np.float32(self.far), (image_size, image_size), np.float32),
            "silhouette": spaces.Box(0, 1, (image_size, image_size), np.uint8),
        }
        parts = {name: shapes[name] for name in self.names}
        self.space = parts[self.names[0]] if len(self.names) == 1 else spaces.Dict(parts)

    def camera(self, size: int, pose: dict | None = None) -> Camera:
        """The top-down camera over the origin, ``size`` x ``size`` pixels (image up is +y); ``pose`` (a
        world's ``camera_noise`` draw: ``eye``, ``target``, ``up`` offsets) moves it."""
        height = self.task.camera_height()
        eye, target, up = np.array([0.0, 0.0, height]), np.zeros(3), np.array([0.0, 1.0, 0.0])
        if pose is not None:
            eye, target, up = eye + pose["eye"], target + pose["target"], pose["up"]
        return Camera.looking_at(eye=tuple(eye), target=tuple(target), width=size, height=size, fov_deg=FOV_DEG,
                                 up=tuple(up))

    def draw_pose(self, rng: np.random.Generator, noise: tuple) -> dict:
        """One world's camera pose noise: the eye moved by N(0, noise[0]^2) [m] on each axis, the view
        direction turned by N(0, noise[1]^2) [rad] about x and y and rolled by as much about z."""
        position, angle = noise
        height = self.task.camera_height()
        eye = rng.normal(0.0, position, 3)
        tilt = rng.normal(0.0, angle, 3)
        shift = height * np.tan(tilt[:2])  # where the turned view meets the floor, from under the eye
        target = np.array([eye[0] + shift[1], eye[1] - shift[0], 0.0])
        return {"eye": eye, "target": target, "up": np.array([-np.sin(tilt[2]), np.cos(tilt[2]), 0.0])}

    def render_all(self, env, size: int) -> list:
        """Each world's depth image (size, size) float32 [m] from its camera (one ray-cast launch per world)."""
        x = env.sim.positions()
        n = env.sim.world_particles
        still = self.camera(size)
        images = []
        for w in range(env.num_envs):
            pose = env.episodes[w].get("camera_pose") if env.episodes[w] is not None else None
            camera = still if pose is None else self.camera(size, pose)
            images.append(render_depth((x[w * n:(w + 1) * n], self.triangles), camera, far=self.far,
                                       device=env.sim.device))
        return images

    def observe(self, env):
        """The observations of every world, batched: an array (num_envs, ...) or a dict of them."""
        x = env.sim.positions().reshape(env.num_envs, -1, 3)
        parts = {}
        depth = None
        if "depth" in self.names or "silhouette" in self.names:
            depth = np.stack(self.render_all(env, self.image_size)).astype(np.float32)
        for name in self.names:
            if name == "keypoints":
                parts[name] = x[:, self.keypoint_indices].astype(np.float32)
            elif name == "positions":
                parts[name] = x.astype(np.float32)
            elif name == "pickers":
                holding = (env.pickers.held >= 0).astype(np.float32)[..., None]
                parts[name] = np.concatenate([env.pickers.position.astype(np.float32), holding], axis=-1)
            elif name == "depth":
                parts[name] = depth
            else:
                parts[name] = (depth > 0.0).astype(np.uint8)
        return parts[self.names[0]] if len(self.names) == 1 else parts
