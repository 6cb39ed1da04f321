"""The camera model and its calibration: a pinhole with radial distortion, DLT plus Levenberg-Marquardt.

Camera frame as OpenCV: x right, y down, z forward; ``pose`` is the camera-to-world 4x4. Depth is
the z coordinate in the camera frame [m], as a Kinect reports it; 0 marks "no return".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import _numeric_array, check_int, check_number, finite_vector, positive_float
from ..errors import ConfigurationError
from ..poses import rotation_from_vector
from ..robots.chain import rotation_error

__all__ = ["KINECT_NOISE", "KINECT_RANGE", "Camera", "calibrate", "paper_calibration_layout", "point_cloud"]

# A Kinect v1: 0.5-4.5 m, depth noise about 1.4 mm * d^2 [m] (Khoshelham and Elberink 2012).
KINECT_RANGE = (0.5, 4.5)
KINECT_NOISE = 0.0014


@dataclass
class Camera:
    """A pinhole camera: focal lengths and principal point [px], radial distortion, pose, image size.

    ``pose``: camera-to-world 4x4 (its columns are the camera's x, y, z axes and its position).
    ``k1``, ``k2``: radial distortion, ``x_d = x (1 + k1 r^2 + k2 r^4)`` on normalised coordinates.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    width: int = 640
    height: int = 480
    k1: float = 0.0
    k2: float = 0.0

    def __post_init__(self):
        self.fx, self.fy = positive_float("fx", self.fx), positive_float("fy", self.fy)
        self.cx, self.cy = check_number("cx", self.cx), check_number("cy", self.cy)
        self.k1, self.k2 = check_number("k1", self.k1), check_number("k2", self.k2)
        pose = _numeric_array("pose", self.pose, "a 4x4 camera-to-world transform")
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ConfigurationError(f"camera pose must be a finite 4x4 camera-to-world transform, got {pose.shape}")
        rotation = pose[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
            raise ConfigurationError("camera pose's rotation must be orthonormal with determinant +1")
        self.pose = pose
        self.width, self.height = check_int("width", self.width, low=1), check_int("height", self.height, low=1)

    @classmethod
    def looking_at(cls, eye, target, *, width: int = 640, height: int = 480, fov_deg: float = 58.5,
                   up=(0.0, 0.0, 1.0), **options) -> Camera:
        """A camera at ``eye`` [m] looking at ``target`` [m], horizontal field of view ``fov_deg`` (Kinect: 58.5)."""
        eye, target, up = (np.asarray(finite_vector(label, v)) for label, v in (("eye", eye), ("target", target),
                                                                               ("up", up)))
        width, height = check_int("width", width, low=1), check_int("height", height, low=1)
        fov_deg = check_number("fov_deg", fov_deg, 0.0, 180.0, low_open=True, high_open=True, unit="deg")
        forward = target - eye
        if np.linalg.norm(forward) == 0.0:
            raise ConfigurationError("eye and target are the same point")
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-9:
            raise ConfigurationError("the view direction is parallel to 'up': give another up vector")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([right, down, forward], axis=1)
        pose[:3, 3] = eye
        focal = 0.5 * width / np.tan(0.5 * np.deg2rad(fov_deg))
        return cls(focal, focal, 0.5 * width, 0.5 * height, pose, width, height, **options)

    @property
    def matrix(self) -> np.ndarray:
        """The intrinsic matrix K (3x3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_camera(self, points) -> np.ndarray:
        """World points (n, 3) [m] in the camera frame."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return (points - self.pose[:3, 3]) @ self.pose[:3, :3]

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (n, 2) of world points (n, 3) [m]; NaN for points behind the camera."""
        local = self.to_camera(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = local[:, 0] / local[:, 2], local[:, 1] / local[:, 2]
        r2 = x * x + y * y
        factor = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        pixels = np.stack([self.fx * x * factor + self.cx, self.fy * y * factor + self.cy], axis=1)
        pixels[local[:, 2] <= 0.0] = np.nan
        return pixels

    def back_project(self, pixels, depth) -> np.ndarray:
        """World points (n, 3) [m] of pixels (n, 2) at camera depths (n,) [m]."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        depth = np.asarray(depth, dtype=np.float64).reshape(-1)
        xd, yd = (pixels[:, 0] - self.cx) / self.fx, (pixels[:, 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(8):  # invert the radial model by fixed point, as the kernel does
            r2 = x * x + y * y
            factor = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
            x, y = xd / factor, yd / factor
        local = np.stack([x * depth, y * depth, depth], axis=1)
        return local @ self.pose[:3, :3].T + self.pose[:3, 3]


def point_cloud(depth, camera: Camera) -> np.ndarray:
    """World points (k, 3) [m] of a depth image's returns (pixels with depth > 0)."""
    depth = np.asarray(depth, dtype=np.float64)
    rows, columns = np.nonzero(depth > 0.0)
    pixels = np.stack([columns + 0.5, rows + 0.5], axis=1)
    return camera.back_project(pixels, depth[rows, columns])


def _normalising(points: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to the origin, mean distance sqrt(dim)."""
    dim = points.shape[1]
    centroid = points.mean(axis=0)
    scale = np.sqrt(dim) / np.mean(np.linalg.norm(points - centroid, axis=1))
    transform = np.eye(dim + 1)
    transform[:dim, :dim] *= scale
    transform[:dim, dim] = -scale * centroid
    return transform


def _rq(matrix: np.ndarray) -> tuple:
    """RQ decomposition of a 3x3 matrix with a positive-diagonal R."""
    flip = np.flipud(np.eye(3))
    q, r = np.linalg.qr((flip @ matrix).T)
    r = flip @ r.T @ flip
    q = flip @ q.T
    signs = np.diag(np.sign(np.diag(r)))
    return r @ signs, signs @ q


def _camera_from_parameters(p: np.ndarray, width: int, height: int) -> Camera:
    rotation_world_to_camera = rotation_from_vector(p[6:9])
    pose = np.eye(4)
    pose[:3, :3] = rotation_world_to_camera.T
    pose[:3, 3] = -rotation_world_to_camera.T @ p[9:12]
    return Camera(p[0], p[1], p[2], p[3], pose, width, height, k1=p[4], k2=p[5])


def calibrate(world_points, image_points, *, width: int = 640, height: int = 480, distortion: bool = True,
              iterations: int = 100) -> tuple:
    """Estimate a camera from 3D world points (n, 3) [m] and their pixels (n, 2): DLT, then Levenberg-Marquardt.

    Returns ``(Camera, rms_px)``: the camera and its RMS reprojection error [px]. Needs at least 6
    points that do not all lie in one plane (a single view of a plane fixes no unique camera);
    ``distortion=False`` keeps k1 = k2 = 0.
    """
    world = np.asarray(world_points, dtype=np.float64)
    image = np.asarray(image_points, dtype=np.float64)
    if world.ndim != 2 or world.shape[1] != 3 or image.ndim != 2 or image.shape[1] != 2 or len(world) != len(image):
        raise ConfigurationError(f"calibrate needs world points (n, 3) and image points (n, 2) of one n, got "
                                 f"{world.shape} and {image.shape}")
    if len(world) < 6:
        raise ConfigurationError(f"calibrate needs at least 6 correspondences, got {len(world)}")
    if not (np.all(np.isfinite(world)) and np.all(np.isfinite(image))):
        raise ConfigurationError("calibrate: the points hold NaN or inf")
    spread = np.linalg.svd(world - world.mean(axis=0), compute_uv=False)
    if spread[2] < 1e-6 * spread[0]:
        raise ConfigurationError(
            "calibrate: the world points are coplanar, and one view of a plane does not fix a camera; "
            "add points off the plane (move the calibration cloth to a second depth, for example)")
    # DLT on normalised points.
    t_world, t_image = _normalising(world), _normalising(image)
    w = (np.c_[world, np.ones(len(world))]) @ t_world.T
    u = (np.c_[image, np.ones(len(image))]) @ t_image.T
    rows = []
    for (x, y, z, one), (a, b, _) in zip(w, u, strict=True):
        rows.append([x, y, z, one, 0, 0, 0, 0, -a * x, -a * y, -a * z, -a * one])
        rows.append([0, 0, 0, 0, x, y, z, one, -b * x, -b * y, -b * z, -b * one])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    projection = np.linalg.inv(t_image) @ vt[-1].reshape(3, 4) @ t_world
    k, rotation = _rq(projection[:, :3])
    translation = np.linalg.solve(k, projection[:, 3])
    if np.linalg.det(rotation) < 0:  # P is defined up to sign: pick the one with a proper rotation
        rotation, translation = -rotation, -translation
    k = k / k[2, 2]
    camera_z = world @ rotation[2] + translation[2]
    if np.median(camera_z) < 0:
        raise ConfigurationError("calibrate: the points come out behind the camera; check the correspondences")
    axis_angle = rotation_error(np.eye(3), rotation)  # the rotation taking the identity to R
    parameters = np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2], 0.0, 0.0, *axis_angle, *translation])
    free = np.ones(12, dtype=bool)
    if not distortion:
        free[4:6] = False

    def residual(p):
        return (_camera_from_parameters(p, width, height).project(world) - image).reshape(-1)

    damping = 1e-3
    error = residual(parameters)
    for _ in range(iterations):
        jacobian = np.zeros((len(error), 12))
        for column in np.flatnonzero(free):
            step = 1e-6 * max(1.0, abs(parameters[column]))
            shifted = parameters.copy()
            shifted[column] += step
            jacobian[:, column] = (residual(shifted) - error) / step
        a = jacobian[:, free]
        normal = a.T @ a
        gradient = a.T @ error
        improved = False
        while damping < 1e12:
            delta = np.linalg.solve(normal + damping * np.diag(np.diag(normal) + 1e-12), -gradient)
            trial = parameters.copy()
            trial[free] += delta
            trial_error = residual(trial)
            if np.all(np.isfinite(trial_error)) and trial_error @ trial_error < error @ error:
                parameters, error, damping, improved = trial, trial_error, max(damping / 10.0, 1e-12), True
                break
            damping *= 10.0
        if not improved or np.linalg.norm(delta) < 1e-12 * (1.0 + np.linalg.norm(parameters)):
            break
    camera = _camera_from_parameters(parameters, width, height)
    rms = float(np.sqrt(np.mean(np.sum((camera.project(world) - image) ** 2, axis=1))))
    return camera, rms


def paper_calibration_layout(camera: Camera | None = None, noise_px: float = 0.0, seed: int = 0) -> tuple:
    """The paper's calibration target as synthetic data: its 10 x 5 points 80 mm apart, at two depths.

    The paper calibrates from the cloth's 10 x 5 points (world mm against image px); one plane
    alone fixes no camera, so the layout puts the grid at two depths 0.2 m apart (100 points).
    Returns ``(world_points [m] (100, 3), image_points [px] (100, 2), camera)``, the image points
    being ``camera``'s projections plus Gaussian noise of ``noise_px``.
    """
    i, j = np.meshgrid(np.arange(10) * 0.08, np.arange(5) * 0.08)
    plane = np.stack([i.reshape(-1), np.zeros(50), 1.0 - j.reshape(-1)], axis=1)
    world = np.concatenate([plane, plane + [0.0, 0.2, 0.0]])
    camera = camera or Camera.looking_at(eye=(0.36, -1.6, 1.1), target=(0.36, 0.1, 0.84), width=640, height=480,
                                         k1=-0.05)
    image = camera.project(world)
    if noise_px:
        image = image + np.random.default_rng(seed).normal(scale=noise_px, size=image.shape)
    return world, image, camera
