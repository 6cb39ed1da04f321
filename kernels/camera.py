"""Ray casting for a pinhole camera: depth images of a triangle mesh, and nearest-point distances for Chamfer."""

import warp as wp

from .launch import launch

wp.set_module_options({"enable_backward": False})


@wp.struct
class PinholeCamera:
    """Intrinsics [px], radial distortion (k1, k2), and the camera-to-world rotation and position.

    Camera frame as OpenCV: x right, y down, z forward (depth).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    rotation: wp.mat33
    position: wp.vec3
    width: int
    height: int


@wp.func
def undistort(camera: PinholeCamera, u: float, v: float):
    """Normalised image coordinates (x/z, y/z) of pixel (u, v), inverting the radial model by fixed point."""
    xd = (u - camera.cx) / camera.fx
    yd = (v - camera.cy) / camera.fy
    x = xd
    y = yd
    for _ in range(8):
        r2 = x * x + y * y
        factor = 1.0 + camera.k1 * r2 + camera.k2 * r2 * r2
        x = xd / factor
        y = yd / factor
    return x, y


@wp.kernel
def render_depth_image(
    # In:
    camera: PinholeCamera,
    mesh: wp.uint64,
    near: float,
    far: float,
    # Out:
    depth: wp.array2d(dtype=float),
):
    """Depth [m] along the camera's z axis of the first mesh hit at each pixel centre; 0 where nothing is hit."""
    row, column = wp.tid()
    x, y = undistort(camera, float(column) + 0.5, float(row) + 0.5)
    direction = camera.rotation * wp.vec3(x, y, 1.0)  # unnormalised: the hit's t is its camera z
    query = wp.mesh_query_ray(mesh, camera.position, direction, far)
    value = float(0.0)
    if query.result and query.t >= near:
        value = query.t
    depth[row, column] = value


@wp.kernel
def nearest_distances(
    # In:
    points: wp.array(dtype=wp.vec3),
    targets: wp.array(dtype=wp.vec3),
    # Out:
    distance: wp.array(dtype=float),
):
    """Distance [m] from each point to its nearest target (brute force: fine for image-sized clouds)."""
    i = wp.tid()
    p = points[i]
    best = float(1.0e30)
    for j in range(targets.shape[0]):
        best = wp.min(best, wp.length_sq(p - targets[j]))
    distance[i] = wp.sqrt(best)


def render_depth(camera: PinholeCamera, mesh: wp.uint64, near: float, far: float, depth: wp.array, *,
                 record: bool = False):
    """Fill ``depth`` [height, width] with the camera's depth image of ``mesh`` (``render_depth_image``)."""
    return launch(render_depth_image, depth.shape if depth.size else 0, [camera, mesh, near, far], [depth],
                  depth.device, record)


def measure_nearest_distances(points: wp.array, targets: wp.array, distance: wp.array, *, record: bool = False):
    """Distance [m] from each point to its nearest target (``nearest_distances``)."""
    return launch(nearest_distances, points.shape[0], [points, targets], [distance], points.device, record)
