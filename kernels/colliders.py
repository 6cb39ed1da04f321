"""Rigid obstacles (spheres, boxes, capsules, triangle meshes): their constant description, signed
distances, the contact that puts particles back on their surface, and each substep's pose advance.

Contact is a position correction applied after the integrator and strain limiting, so it holds at
any step size: a particle found inside is put back on the surface, its approaching normal velocity
is removed and Coulomb friction slows its tangential velocity. A stiff penalty force would have to
stop a layer within the thickness (a few mm) and would shrink the stable step of the explicit
integrators by orders of magnitude.

Where a collider is and how it moves is run state, not Model: its pose lives in
``State.collider_pose`` and its twist in ``Control.collider_linear_velocity`` /
``collider_angular_velocity``.
"""

import warp as wp

from .particles import ControlInputs, ParticleModel

wp.set_module_options({"enable_backward": False})

COLLIDER_SPHERE = wp.constant(0)
COLLIDER_BOX = wp.constant(1)
COLLIDER_CAPSULE = wp.constant(2)
COLLIDER_MESH = wp.constant(3)


@wp.struct
class Colliders:
    """Rigid obstacles, each in its own body frame: what does not change in a run.

    kind: COLLIDER_* per collider, shape [count].
    size: sphere (radius, 0, 0); box half extents; capsule (radius, half length along z, 0);
        mesh (search distance, 0, 0) [m]. Shape [count].
    mesh: wp.Mesh ids (0 for other kinds), shape [count].
    friction, static_friction: Coulomb coefficients, shape [count].
    world_start: world w's colliders are ``world_start[w]:world_start[w + 1]``, shape [worlds + 1];
        they touch only that world's particles (w * world_particles .. (w + 1) * world_particles - 1).

    The pose (body-to-world transform, State.collider_pose) and the twist in the world frame
    (Control.collider_linear_velocity [m/s], collider_angular_velocity [rad/s], about the body
    origin) are passed to the kernels beside it.
    """

    count: int
    world_start: wp.array(dtype=int)
    world_particles: int
    kind: wp.array(dtype=int)
    size: wp.array(dtype=wp.vec3)
    mesh: wp.array(dtype=wp.uint64)
    friction: wp.array(dtype=float)
    static_friction: wp.array(dtype=float)


@wp.func
def box_distance(p: wp.vec3, half: wp.vec3):
    """Signed distance [m] from p to a box centred at the origin, and the outward normal."""
    q = wp.vec3(wp.abs(p[0]) - half[0], wp.abs(p[1]) - half[1], wp.abs(p[2]) - half[2])
    outside = wp.vec3(wp.max(q[0], 0.0), wp.max(q[1], 0.0), wp.max(q[2], 0.0))
    outside_length = wp.length(outside)
    if outside_length > 0.0:
        n = wp.vec3(wp.sign(p[0]) * outside[0], wp.sign(p[1]) * outside[1], wp.sign(p[2]) * outside[2])
        return outside_length, n / outside_length
    # Inside: leave through the nearest face.
    axis = int(0)
    if q[1] > q[axis]:
        axis = 1
    if q[2] > q[axis]:
        axis = 2
    n = wp.vec3(0.0)
    if p[axis] >= 0.0:
        n[axis] = 1.0
    else:
        n[axis] = -1.0
    return q[axis], n


@wp.func
def collider_distance(colliders: Colliders, c: int, p: wp.vec3):
    """Signed distance [m] from body-frame point p to collider c's surface, and the body-frame normal."""
    kind = colliders.kind[c]
    size = colliders.size[c]
    if kind == COLLIDER_SPHERE:
        r = wp.length(p)
        n = wp.vec3(0.0, 0.0, 1.0)
        if r > 0.0:
            n = p / r
        return r - size[0], n
    if kind == COLLIDER_BOX:
        return box_distance(p, size)
    if kind == COLLIDER_CAPSULE:
        axis_point = wp.vec3(0.0, 0.0, wp.clamp(p[2], -size[1], size[1]))
        offset = p - axis_point
        r = wp.length(offset)
        n = wp.vec3(1.0, 0.0, 0.0)
        if r > 0.0:
            n = offset / r
        return r - size[0], n
    # Triangle mesh: the sign comes from the closest face's normal.
    query = wp.mesh_query_point_sign_normal(colliders.mesh[c], p, size[0])
    if not query.result:
        return size[0], wp.vec3(0.0, 0.0, 1.0)
    closest = wp.mesh_eval_position(colliders.mesh[c], query.face, query.u, query.v)
    offset = p - closest
    r = wp.length(offset)
    n = wp.mesh_eval_face_normal(colliders.mesh[c], query.face)
    if r > 1.0e-9:
        n = offset / r * query.sign
    return r * query.sign, n


@wp.func
def contact_velocity(v_relative: wp.vec3, n: wp.vec3, friction: float, static_friction: float):
    """Relative velocity after contact: approach along n removed, Coulomb friction on the rest.

    The normal speed removed bounds the tangential change: below ``static_friction`` times it the
    particle sticks, above it slides, losing ``friction`` times it.
    """
    normal_speed = wp.dot(v_relative, n)
    if normal_speed >= 0.0:
        return v_relative
    tangential = v_relative - normal_speed * n
    tangential_speed = wp.length(tangential)
    if tangential_speed <= -static_friction * normal_speed:
        return wp.vec3(0.0)
    return tangential * (1.0 - wp.min(-friction * normal_speed / tangential_speed, 1.0))


@wp.func
def tangential_part(u: wp.vec3, n: wp.vec3):
    """The part of u perpendicular to the unit normal n."""
    return u - wp.dot(u, n) * n


@wp.func
def collide_particle(
    model: ParticleModel,
    colliders: Colliders,
    pose: wp.array(dtype=wp.transform),
    control: ControlInputs,
    linear_velocity: wp.array(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    dt: float,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    p: int,
):
    """Project free particle p out of every collider (particle radius model.contact_radius).

    Friction acts on the position too: the tangential velocity it removes is also taken off this
    step's displacement, so a particle that sticks does not creep downhill by g sin(theta) dt^2 a step.
    """
    if control.inv_mass[p] == 0.0:
        return
    xp = x[p]
    vp = v[p]
    touched = int(0)
    world = p / colliders.world_particles
    for c in range(colliders.world_start[world], colliders.world_start[world + 1]):
        body = pose[c]
        local = wp.transform_point(wp.transform_inverse(body), xp)
        distance, normal = collider_distance(colliders, c, local)
        if distance < model.contact_radius:
            n = wp.transform_vector(body, normal)
            xp = xp + (model.contact_radius - distance) * n
            omega = angular_velocity[c]
            body_velocity = linear_velocity[c] + wp.cross(omega, xp - wp.transform_get_translation(body))
            relative = vp - body_velocity
            after = contact_velocity(relative, n, colliders.friction[c], colliders.static_friction[c])
            xp = xp + tangential_part(after - relative, n) * dt
            vp = body_velocity + after
            touched = 1
    if touched == 1:
        x[p] = xp
        v[p] = vp


@wp.kernel
def collide_with_colliders(
    # Model:
    model: ParticleModel,
    colliders: Colliders,
    # State in:
    pose: wp.array(dtype=wp.transform),  # each collider's pose at the end of the substep (state_out's)
    # Control:
    control: ControlInputs,
    linear_velocity: wp.array(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    # In:
    dt: float,
    # State out:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """``collide_particle`` for particle p (one thread each; also run by ``fused_step``)."""
    collide_particle(model, colliders, pose, control, linear_velocity, angular_velocity, dt, x, v, wp.tid())


@wp.func
def advance_pose(
    pose_in: wp.array(dtype=wp.transform),
    linear_velocity: wp.array(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    dt: float,
    pose_out: wp.array(dtype=wp.transform),
    c: int,
):
    """Move collider c by its twist over one substep (zero twist carries the pose bit-exact)."""
    pose = pose_in[c]
    omega = angular_velocity[c]
    position = wp.transform_get_translation(pose) + linear_velocity[c] * dt
    rotation = wp.transform_get_rotation(pose)
    if wp.length(omega) > 0.0:
        rotation = wp.normalize(rotation + 0.5 * dt * wp.quat(omega[0], omega[1], omega[2], 0.0) * rotation)
    pose_out[c] = wp.transform(position, rotation)


@wp.kernel
def advance_collider_poses(
    # State in:
    pose_in: wp.array(dtype=wp.transform),
    # Control:
    linear_velocity: wp.array(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    # In:
    dt: float,
    # State out:
    pose_out: wp.array(dtype=wp.transform),
):
    """``advance_pose`` for collider c (one thread each)."""
    advance_pose(pose_in, linear_velocity, angular_velocity, dt, pose_out, wp.tid())
