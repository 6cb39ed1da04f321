"""The cloth as a camera sees it: a pinhole camera, calibration, depth and silhouette images, comparison.

Camera frame as OpenCV: x right, y down, z forward; ``pose`` is the camera-to-world 4x4. Depth is
the z coordinate in the camera frame [m], as a Kinect reports it; 0 marks "no return".

    cam = wc.camera.Camera.looking_at(eye=(0.4, -1.5, 1.0), target=(0.4, 0, 0.8), width=320, height=240, fov_deg=55)
    depth = wc.camera.render_depth(sim, cam)            # (240, 320) float32 [m]
    mask = wc.camera.render_silhouette(sim, cam)        # (240, 320) bool
    wc.camera.write_png("mask.png", mask)
    print(wc.compare(sim, "observed_mask.png", camera=cam))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from ._atomic import atomic_path
from ._validate import positive_float
from .errors import ConfigurationError
from .kernels import camera as camera_kernels
from .robots.chain import rotation_about, rotation_error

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
        self.cx = float(self.cx)
        self.cy = float(self.cy)
        self.k1, self.k2 = float(self.k1), float(self.k2)
        pose = np.asarray(self.pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ConfigurationError(f"camera pose must be a finite 4x4 camera-to-world transform, got {pose.shape}")
        rotation = pose[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
            raise ConfigurationError("camera pose's rotation must be orthonormal with determinant +1")
        self.pose = pose
        if isinstance(self.width, bool) or int(self.width) < 1 or isinstance(self.height, bool) or int(self.height) < 1:
            raise ConfigurationError(f"image size must be positive integers, got {self.width} x {self.height}")
        self.width, self.height = int(self.width), int(self.height)

    @classmethod
    def looking_at(cls, eye, target, *, width: int = 640, height: int = 480, fov_deg: float = 58.5,
                   up=(0.0, 0.0, 1.0), **options) -> Camera:
        """A camera at ``eye`` [m] looking at ``target`` [m], horizontal field of view ``fov_deg`` (Kinect: 58.5)."""
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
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

    def _struct(self) -> camera_kernels.PinholeCamera:
        s = camera_kernels.PinholeCamera()
        s.fx, s.fy, s.cx, s.cy, s.k1, s.k2 = self.fx, self.fy, self.cx, self.cy, self.k1, self.k2
        s.rotation = wp.mat33(*self.pose[:3, :3].reshape(-1).tolist())
        s.position = wp.vec3(*self.pose[:3, 3].tolist())
        s.width, s.height = self.width, self.height
        return s


# --- calibration ------------------------------------------------------------------------------------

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


def _rodrigues(vector: np.ndarray) -> np.ndarray:
    """The 3x3 rotation of an axis-angle vector [rad]."""
    angle = np.linalg.norm(vector)
    return np.eye(3) if angle < 1e-12 else rotation_about(vector / angle, angle)[:3, :3]


def _camera_from_parameters(p: np.ndarray, width: int, height: int) -> Camera:
    rotation_world_to_camera = _rodrigues(p[6:9])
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


# --- rendering ---------------------------------------------------------------------------------------

def _frame_mesh(source, include_robot: bool) -> tuple:
    """World vertices (v, 3) and triangles (t, 3) of a Simulator's current frame, a RunResult frame, or points."""
    from .meshes import triangles
    from .simulator import Simulator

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

    from .colliders import ROBOT_LINK_RADIUS, link_segments, segment_frame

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
        raise ConfigurationError(f"camera must be a warp_cloth.camera.Camera, got {type(camera).__name__}")
    vertices, tris = _frame_mesh(source, include_robot)
    device = wp.get_device(device if device is not None else getattr(source, "device", None))
    mesh = wp.Mesh(points=wp.array(vertices.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(tris.reshape(-1).astype(np.int32), dtype=int, device=device))
    depth = wp.zeros((camera.height, camera.width), dtype=float, device=device)
    wp.launch(camera_kernels.render_depth_image, dim=(camera.height, camera.width),
              inputs=[camera._struct(), mesh.id, float(near), float(far)], outputs=[depth], device=device)
    image = depth.numpy().copy()
    if noise:
        hit = image > 0
        image[hit] += np.random.default_rng(seed).normal(size=int(hit.sum())) * noise * image[hit] ** 2
    return image


def render_silhouette(source, camera: Camera, **options) -> np.ndarray:
    """Binary silhouette (height, width) bool: the pixels where the cloth (or the robot) is seen."""
    return render_depth(source, camera, **options) > 0.0


def point_cloud(depth, camera: Camera) -> np.ndarray:
    """World points (k, 3) [m] of a depth image's returns (pixels with depth > 0)."""
    depth = np.asarray(depth, dtype=np.float64)
    rows, columns = np.nonzero(depth > 0.0)
    pixels = np.stack([columns + 0.5, rows + 0.5], axis=1)
    return camera.back_project(pixels, depth[rows, columns])


# --- images on disk ------------------------------------------------------------------------------------

def write_png(path, image, *, depth_scale: float = 1000.0) -> None:
    """Write a silhouette (bool) as 8-bit 0/255, or a depth image [m] as 16-bit millimetres; whole or not at all."""
    from PIL import Image

    array = np.asarray(image)
    if array.dtype == bool:
        picture = Image.fromarray(array.astype(np.uint8) * 255, mode="L")
    else:
        picture = Image.fromarray(np.clip(np.round(array * depth_scale), 0, 65535).astype(np.uint16))
    with atomic_path(path) as temporary:
        picture.save(temporary, format="PNG")


def read_png(path, *, depth_scale: float = 1000.0) -> np.ndarray:
    """Read a PNG written by ``write_png`` (or any): 16-bit as depth [m], others as a silhouette (any non-zero)."""
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"image {path} does not exist")
    try:
        picture = Image.open(path)
        array = np.asarray(picture)
    except Exception as error:  # Pillow raises many types for bad files
        raise ConfigurationError(f"cannot read image {path}: {type(error).__name__}: {error}") from None
    if array.dtype in (np.uint16, np.int32) or picture.mode.startswith("I"):
        return array.astype(np.float32) / depth_scale
    if array.ndim == 3:
        array = array[..., :3].max(axis=2)
    return array > 0


# --- comparison ------------------------------------------------------------------------------------------

def dissimilarity(silhouette_a, silhouette_b) -> float:
    """The paper's dissimilarity, as we define it: 100 (1 - IoU) of two silhouettes, in percent.

    0 for identical silhouettes, 100 for disjoint ones (and 0 when both are empty).
    """
    a, b = np.asarray(silhouette_a, dtype=bool), np.asarray(silhouette_b, dtype=bool)
    if a.shape != b.shape:
        raise ConfigurationError(f"silhouettes differ in size: {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 0.0
    return float(100.0 * (1.0 - np.logical_and(a, b).sum() / union))


def chamfer(points_a, points_b, *, one_sided: bool = False, device=None) -> float:
    """Chamfer distance [m]: mean nearest distance from a to b plus from b to a, averaged (or a to b only).

    ``one_sided=True`` is the form for a partial view: every observed point (a) should lie on the
    simulated cloth (b), not the other way round.
    """
    forward, backward = _nearest_means(points_a, points_b, both=not one_sided, device=device)
    return forward if one_sided else 0.5 * (forward + backward)


def _nearest_means(points_a, points_b, *, both: bool, device=None) -> tuple:
    """Mean nearest distance [m] from a to b, and (if ``both``) from b to a, else None."""
    a = np.asarray(points_a, dtype=np.float32).reshape(-1, 3)
    b = np.asarray(points_b, dtype=np.float32).reshape(-1, 3)
    if not len(a) or not len(b):
        raise ConfigurationError("chamfer needs two non-empty point clouds")
    device = wp.get_device(device)

    def mean_nearest(p, q):
        out = wp.zeros(len(p), dtype=float, device=device)
        wp.launch(camera_kernels.nearest_distances, dim=len(p),
                  inputs=[wp.array(p, dtype=wp.vec3, device=device), wp.array(q, dtype=wp.vec3, device=device)],
                  outputs=[out], device=device)
        return float(out.numpy().mean())

    return mean_nearest(a, b), mean_nearest(b, a) if both else None


def compare(frame, observed, *, camera: Camera | None = None, include_robot: bool = False) -> dict:
    """Compare a simulated frame with an observation: a silhouette (bool image or PNG), a depth image, or points.

    ``frame``: a Simulator or ``(positions, faces)``. Silhouettes and depth images need the
    ``camera`` that saw them. Returns ``{"dissimilarity_percent": ...}`` for a silhouette; for a
    depth image also ``depth_rmse_m`` over pixels both see and ``chamfer_one_sided_m`` (observed
    points to the simulated cloth); for a point cloud ``chamfer_m`` and ``chamfer_one_sided_m``.
    """
    if isinstance(observed, (str, Path)):
        observed = read_png(observed)
    observed = np.asarray(observed)
    if observed.ndim == 2 and observed.shape[1] == 3 and observed.dtype != bool:
        vertices, _ = _frame_mesh(frame, include_robot=False)
        forward, backward = _nearest_means(observed, vertices, both=True)  # each direction once
        return {"chamfer_m": 0.5 * (forward + backward), "chamfer_one_sided_m": forward}
    if camera is None:
        raise ConfigurationError("comparing with an image needs the camera that took it: pass camera=")
    if observed.shape != (camera.height, camera.width):
        raise ConfigurationError(f"the observed image is {observed.shape}, the camera {camera.height} x {camera.width}")
    simulated = render_depth(frame, camera, include_robot=include_robot)
    if observed.dtype == bool:
        return {"dissimilarity_percent": dissimilarity(simulated > 0, observed)}
    both = (simulated > 0) & (observed > 0)
    out = {"dissimilarity_percent": dissimilarity(simulated > 0, observed > 0),
           "depth_rmse_m": float(np.sqrt(np.mean((simulated[both] - observed[both]) ** 2))) if both.any() else None}
    if (observed > 0).any() and (simulated > 0).any():
        out["chamfer_one_sided_m"] = chamfer(point_cloud(observed, camera), point_cloud(simulated, camera),
                                             one_sided=True)
    return out


# --- material fitting ------------------------------------------------------------------------------------

FIT_PARAMETERS = {
    "stiffness": ("k_structural", "k_shear", "k_bending"),
    "structural": ("k_structural",),
    "shear": ("k_shear",),
    "bending": ("k_bending",),
    "density": ("density",),
}


def _scaled(material, parameter: str, scale: float):
    import dataclasses

    return dataclasses.replace(material, **{name: getattr(material, name) * scale
                                            for name in FIT_PARAMETERS[parameter]})


def _score(positions, faces, observed, camera) -> float:
    """The number to minimise: Chamfer [m] for points, one-sided Chamfer for depth, dissimilarity [%] otherwise."""
    observed = np.asarray(observed)
    if observed.ndim == 2 and observed.shape[1] == 3 and observed.dtype != bool:
        return chamfer(observed, positions)
    simulated = render_depth((positions, faces), camera)
    if observed.dtype == bool:
        return dissimilarity(simulated > 0, observed)
    if not (simulated > 0).any():
        return float("inf")
    return chamfer(point_cloud(observed, camera), point_cloud(simulated, camera), one_sided=True)


def _fit_batch(scales, *, make_scene, material, parameter, observed, camera, duration, dt, device,
               sim_options) -> list:
    """(scale, score) for each candidate scale, simulated as worlds of one batch."""
    from .simulator import Simulator

    built = [make_scene(_scaled(material, parameter, s)) for s in scales]
    scenes = [b[0] if isinstance(b, tuple) else b for b in built]
    sim = Simulator(scenes, dt=dt, device=device, on_divergence="freeze", **sim_options)
    for world, b in enumerate(built):
        if isinstance(b, tuple) and b[1] is not None:
            sim.set_positions(b[1], world=world)
    sim.run(duration, fps=max(1.0, 2.0 / duration))
    faces = scenes[0].cloth.faces
    return [(float(s), float("inf") if world in sim.failed else _score(sim.positions(world), faces, observed, camera))
            for world, s in enumerate(scales)]


@dataclass
class MaterialFit:
    """What ``fit_material`` found: the fitted material, its scale on the start, the remaining score, every trial."""

    material: object
    scale: float
    score: float
    score_name: str
    trials: list


def fit_material(make_scene, material, observed, *, camera: Camera | None = None, parameter: str = "stiffness",
                 duration: float = 2.0, dt: float = 1e-3, rounds: int = 3, points: int = 9, span: float = 4.0,
                 device=None, executor=None, batch_size: int | None = None, **sim_options) -> MaterialFit:
    """Fit a material parameter so a simulation matches an observation of the cloth, all candidates in one batch.

    Args:
        make_scene: ``material -> Scene`` (or ``(Scene, start_positions)``) building the observed set-up
            (cloth, grasp or pins) with a candidate material.
        material: the starting guess.
        observed: points (n, 3) [m], a depth image [m] or a silhouette (bool image or PNG path).
        camera: the camera of an image observation.
        parameter: which coefficients scale together: "stiffness" (all three spring types),
            "structural", "shear", "bending" or "density".
        rounds, points, span: each round simulates ``points`` scales, spaced geometrically over
            ``span`` times either way of the best so far (first round: of 1), as worlds of one batch;
            each later round narrows the span to one step of the last; a parabola through the best
            three (log scale) gives the answer.
        executor, batch_size: run each round's candidates in batches of ``batch_size`` (default:
            one batch) through an executor ("ray", an address, ``warp_cloth.executors``).
    Returns a MaterialFit: ``material``, ``scale``, the remaining ``score`` (Chamfer [m] or
    dissimilarity [%]) and every trial (scale, score).
    """
    import functools

    from .executors import resolve

    if parameter not in FIT_PARAMETERS:
        raise ConfigurationError(f"parameter must be one of {sorted(FIT_PARAMETERS)}, got {parameter!r}")
    if isinstance(observed, (str, Path)):
        observed = read_png(observed)
    observed = np.asarray(observed)
    is_points = observed.ndim == 2 and observed.shape[1] == 3 and observed.dtype != bool
    if not is_points and camera is None:
        raise ConfigurationError("fitting to an image needs the camera that took it: pass camera=")
    score_name = "chamfer_m" if is_points or observed.dtype != bool else "dissimilarity_percent"
    trials = []
    runner = resolve(executor)
    device = runner.device_for(device)
    work = functools.partial(_fit_batch, make_scene=make_scene, material=material, parameter=parameter,
                             observed=observed, camera=camera, duration=duration, dt=dt, device=device,
                             sim_options=sim_options)

    def simulate(scales):
        size = batch_size or len(scales)
        batches = [list(scales[i:i + size]) for i in range(0, len(scales), size)]
        for outcome in runner.map(work, batches):
            if outcome.error is not None:
                raise ConfigurationError(f"material fitting: a batch failed: {outcome.error}")
            trials.extend(outcome.value)

    center, step = 1.0, np.log(span)
    for _ in range(rounds):
        logs = np.log(center) + np.linspace(-step, step, points)
        simulate(np.exp(logs))
        best = min(trials, key=lambda t: t[1])
        center, step = best[0], 2.0 * step / (points - 1)
    ordered = sorted(dict(trials).items())  # each round re-runs the last best: one entry per scale
    scales = np.array([t[0] for t in ordered])
    scores = np.array([t[1] for t in ordered])
    k = int(np.argmin(scores))
    estimate = scales[k]
    if 0 < k < len(scales) - 1 and np.all(np.isfinite(scores[k - 1:k + 2])):
        x, y = np.log(scales[k - 1:k + 2]) - np.log(scales[k]), scores[k - 1:k + 2]  # centred: well conditioned
        a, b, _ = np.polyfit(x, y, 2)
        if a > 0:
            estimate = float(scales[k] * np.exp(np.clip(-b / (2 * a), x[0], x[2])))
    simulate([estimate])
    fitted = _scaled(material, parameter, estimate)
    return MaterialFit(material=fitted, scale=float(estimate), score=trials[-1][1], score_name=score_name,
                       trials=trials)
