"""Ray casting for a pinhole camera: depth images and shaded, labelled images of a triangle mesh, and
nearest-point distances for Chamfer."""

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


@wp.struct
class Lighting:
    """How a shaded image is lit: a directional light, ambient light, an optional ground plane, the background.

    ``direction``: unit vector towards the light; a surface gets ``albedo (ambient + (1 - ambient) max(n.l, 0))``
    with its normal turned towards the camera (two-sided), and only ambient where the light is blocked
    (``shadows`` = 1). The ground is the plane z = ``ground_height`` (``ground`` = 1), a checker of
    ``ground_check`` [m] squares in two colours, blended to their mean where a pixel (``pixel_angle``
    [rad] wide) spans a square, so the far ground does not alias. ``low``, ``high``: a box [m] holding the whole mesh
    (rays that miss it skip the mesh query).
    """

    direction: wp.vec3
    ambient: float
    shadows: int
    ground: int
    ground_height: float
    ground_check: float
    ground_color_a: wp.vec3
    ground_color_b: wp.vec3
    pixel_angle: float
    background: wp.vec3
    low: wp.vec3
    high: wp.vec3


@wp.kernel
def camera_rays(
    # In:
    camera: PinholeCamera,
    # Out:
    rays: wp.array2d(dtype=wp.vec3),
):
    """Each pixel centre's ray direction in the world, scaled so that its length along the camera's z is 1."""
    row, column = wp.tid()
    x, y = undistort(camera, float(column) + 0.5, float(row) + 0.5)
    rays[row, column] = camera.rotation * wp.vec3(x, y, 1.0)


@wp.func
def ray_meets_box(origin: wp.vec3, direction: wp.vec3, low: wp.vec3, high: wp.vec3, far: float):
    """Whether the ray origin + t direction, 0 <= t <= far, passes through the box low..high (slab test)."""
    enter = float(0.0)
    leave = far
    for axis in range(3):
        if wp.abs(direction[axis]) < 1.0e-12:
            if origin[axis] < low[axis] or origin[axis] > high[axis]:
                leave = -1.0
        else:
            a = (low[axis] - origin[axis]) / direction[axis]
            b = (high[axis] - origin[axis]) / direction[axis]
            enter = wp.max(enter, wp.min(a, b))
            leave = wp.min(leave, wp.max(a, b))
    return enter <= leave


@wp.func
def light_factor(lighting: Lighting, mesh: wp.uint64, point: wp.vec3, normal: wp.vec3, far: float):
    """Lambert plus ambient at ``point`` with unit ``normal`` (towards the camera), 0 diffuse in shadow."""
    lambert = wp.max(wp.dot(normal, lighting.direction), 0.0)
    if lighting.shadows != 0 and lambert > 0.0:
        start = point + normal * 1.0e-4
        if ray_meets_box(start, lighting.direction, lighting.low, lighting.high, far):
            blocker = wp.mesh_query_ray(mesh, start, lighting.direction, far)
            if blocker.result:
                lambert = 0.0
    return lighting.ambient + (1.0 - lighting.ambient) * lambert


@wp.kernel
def render_shaded_image(
    # In:
    origin: wp.vec3,
    rays: wp.array2d(dtype=wp.vec3),
    mesh: wp.uint64,
    triangles: wp.array(dtype=int),
    normals: wp.array(dtype=wp.vec3),
    face_label: wp.array(dtype=int),
    label_color: wp.array(dtype=wp.vec3),
    lighting: Lighting,
    far: float,
    # Out:
    color: wp.array2d(dtype=wp.vec3),
    label: wp.array2d(dtype=int),
):
    """Linear RGB in 0..1 of the first surface hit along each pixel's ray from ``origin``, and its label.

    ``rays``: each pixel's direction (``camera_rays``); ``triangles``: the mesh's vertex indices, 3 per
    face; ``normals``: one per vertex, interpolated at the hit; ``face_label``: each face's label, an
    index into ``label_color``. Label 0 is the ground plane, -1 the background.
    """
    row, column = wp.tid()
    ray = rays[row, column]
    view = wp.normalize(ray)
    hit = int(0)
    hit_t = far
    face = int(0)
    u = float(0.0)
    v = float(0.0)
    face_normal = wp.vec3(0.0, 0.0, 1.0)
    if ray_meets_box(origin, ray, lighting.low, lighting.high, far):
        query = wp.mesh_query_ray(mesh, origin, ray, far)
        if query.result:
            hit = 1
            hit_t = query.t
            face = query.face
            u = query.u
            v = query.v
            face_normal = query.normal
    value = lighting.background
    which = int(-1)
    ground_t = far
    if lighting.ground != 0 and ray[2] != 0.0:
        ground_t = (lighting.ground_height - origin[2]) / ray[2]
    if ground_t > 0.0 and ground_t < hit_t:
        point = origin + ray * ground_t
        normal = wp.vec3(0.0, 0.0, 1.0)
        if view[2] > 0.0:
            normal = -normal
        cell = int(wp.floor(point[0] / lighting.ground_check)) + int(wp.floor(point[1] / lighting.ground_check))
        albedo = lighting.ground_color_a
        if cell % 2 != 0:
            albedo = lighting.ground_color_b
        footprint = ground_t * wp.length(ray) * lighting.pixel_angle / wp.max(wp.abs(view[2]), 1.0e-3)
        blend = wp.min(footprint / lighting.ground_check, 1.0)
        albedo = albedo * (1.0 - blend) + (lighting.ground_color_a + lighting.ground_color_b) * (0.5 * blend)
        value = albedo * light_factor(lighting, mesh, point, normal, far)
        which = 0
    elif hit != 0:
        n0 = normals[triangles[3 * face]]
        n1 = normals[triangles[3 * face + 1]]
        n2 = normals[triangles[3 * face + 2]]
        normal = n0 * u + n1 * v + n2 * (1.0 - u - v)
        if wp.length(normal) < 1.0e-8:
            normal = face_normal
        normal = wp.normalize(normal)
        if wp.dot(normal, view) > 0.0:  # two-sided: the side the camera sees
            normal = -normal
        which = face_label[face]
        value = label_color[which] * light_factor(lighting, mesh, origin + ray * hit_t, normal, far)
    color[row, column] = value
    label[row, column] = which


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


def compute_camera_rays(camera: PinholeCamera, rays: wp.array, *, record: bool = False):
    """Fill ``rays`` [height, width] with each pixel's world ray direction (``camera_rays``)."""
    return launch(camera_rays, rays.shape if rays.size else 0, [camera], [rays], rays.device, record)


def render_shaded(origin: wp.vec3, rays: wp.array, mesh: wp.uint64, triangles: wp.array, normals: wp.array,
                  face_label: wp.array, label_color: wp.array, lighting: Lighting, far: float, color: wp.array,
                  label: wp.array, *, record: bool = False):
    """Fill ``color`` and ``label`` [height, width] with the shaded image seen along ``rays``
    (``render_shaded_image``)."""
    return launch(render_shaded_image, color.shape if color.size else 0,
                  [origin, rays, mesh, triangles, normals, face_label, label_color, lighting, far], [color, label],
                  color.device, record)
