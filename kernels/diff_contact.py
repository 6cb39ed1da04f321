"""Differentiable contact for ``wc.diff``: grippers carrying particles, and static colliders with friction.

Twins of ``warp_cloth/gripper_state.py`` (host) and ``kernels/colliders.py``'s
``collide_with_colliders`` that write every output element once, so their adjoints on a
``wp.Tape`` are right. The arithmetic is the Simulator's (float32 here where the gripper driver
works in float64 on the host, so a run agrees to rounding).

Grippers. A gripper g's tip position at time t is ``fk(t) + sum_k hat_k(t) (w_k - fk(t_k))``: the
arm's forward kinematics at t plus the displacement of the path's waypoints ``w_k`` (the tip's
position at the trajectory's knot times ``t_k``) from where the joint path puts them, interpolated
linearly in time (hat functions; before the first knot and after the last the end waypoint's).
With ``w_k = fk(t_k)`` this is the Simulator's path exactly. The tip's orientation is the joint
path's (no gradient). When g closes, each held particle's offset ``x - p_close`` is kept (with its
gradient to x and to the waypoints); each frame a held particle gets the pin velocity that
carries it to ``M (x_close - p_close) + p_later`` at the frame's end (``M = R_later R_close^T``), as
``GripperDriver.drive`` does: ``(target - x_now) / frame_time``.

Colliders (sphere, box, capsule, triangle mesh; static or moving). A particle closer than the
contact radius to a surface is put back on it along the surface normal, ``x + (r - d(x)) n(x)``, and
the derivative is that of this expression with d and n differentiated where the particle is (for a
sphere the normal turns with x; on a box face n is constant, so the normal component of the new
position does not depend on the old one; at a box's edge and corner the outside branch is
differentiated; on a mesh, Warp's adjoint of the closest-point query on the face found: the face
and the side of the surface are held, the closest point moves within that face's region).
Friction is Coulomb's as in the Simulator, on the velocity relative to the body (its twist at the
particle: ``v_body + omega x (x - body origin)``; a collider's path is given, not differentiated):
the relative velocity's approaching normal part is removed; below ``static_friction`` times the
removed normal speed the particle sticks (the body's velocity: no gradient to the velocity or
the friction coefficient), above it slides, its tangential velocity scaled by
``1 - min(mu |v_n| / |v_t|, 1)``, differentiated with respect to v and mu (the min's branch taken).
The stick/slip switch itself passes no gradient (nor does static_friction); without friction a
particle at rest on the surface passes its tangential velocity (the stick branch, which gives the
same value there, would not). The friction's change of tangential velocity is taken off the step's
displacement too (as the Simulator does), and differentiated. Over a finite difference, particles
sliding across a curved collider leave its surface and fall back from step to step; those switches
are not in the branch derivative.

Self-collision (particle pairs, ``self_contact.particle_pair``'s arithmetic): each pair within
the collision thickness pushes its free particles apart along their offset, shared by inverse
mass, with Coulomb friction between them; each particle moves by the mean of its contacts'
corrections. Differentiated as written (the normal, the depth, the friction's min and max on
the branch taken); the contact count of the mean passes no gradient.
"""

import warp as wp

COLLIDER_SPHERE = wp.constant(0)
COLLIDER_BOX = wp.constant(1)
COLLIDER_CAPSULE = wp.constant(2)
COLLIDER_MESH = wp.constant(3)


@wp.func
def path_position(fk: wp.vec3, knot: int, weight: float, waypoints: wp.array(dtype=wp.vec3),
                  knot_positions: wp.array(dtype=wp.vec3)):
    """The tip [m]: ``fk`` plus the waypoint displacements of knots ``knot`` (weight 1 - weight) and ``knot + 1``."""
    shift = (waypoints[knot] - knot_positions[knot]) * (1.0 - weight)
    if weight != 0.0:
        shift = shift + (waypoints[knot + 1] - knot_positions[knot + 1]) * weight
    return fk + shift


@wp.kernel
def gripper_offsets(
    # Model: the held particles of one gripper
    held: wp.array(dtype=int),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # In: the tip at closing (forward kinematics, the knot after which it lies, its weight)
    fk: wp.vec3,
    knot: int,
    weight: float,
    waypoints: wp.array(dtype=wp.vec3),
    knot_positions: wp.array(dtype=wp.vec3),
    # Out:
    offsets: wp.array(dtype=wp.vec3),
):
    """Each held particle's offset from the tip when the gripper closes, ``x - p_close`` [m] (world axes)."""
    e = wp.tid()
    offsets[e] = x[held[e]] - path_position(fk, knot, weight, waypoints, knot_positions)


@wp.kernel
def gripper_pin_velocities(
    # Model:
    held: wp.array(dtype=int),
    # State in: positions at the frame's start
    x: wp.array(dtype=wp.vec3),
    # In: the offsets at closing, the rotation since closing, the tip at the frame's end
    offsets: wp.array(dtype=wp.vec3),
    rotation: wp.mat33,
    fk: wp.vec3,
    knot: int,
    weight: float,
    waypoints: wp.array(dtype=wp.vec3),
    knot_positions: wp.array(dtype=wp.vec3),
    inv_frame_time: float,
    # Out: zero on entry where no gripper holds
    pin_velocity: wp.array(dtype=wp.vec3),
):
    """Pin velocity [m/s] that brings each held particle to its place in the tool frame at the frame's end."""
    e = wp.tid()
    p = held[e]
    target = rotation * offsets[e] + path_position(fk, knot, weight, waypoints, knot_positions)
    pin_velocity[p] = (target - x[p]) * inv_frame_time


@wp.kernel
def phase_inverse_mass(
    # Model:
    free: wp.array(dtype=int),
    # In:
    inv_mass: wp.array(dtype=float),
    # Out:
    phase_inv_mass: wp.array(dtype=float),
):
    """Inverse masses [kg^-1] while the grippers hold what they hold: 0 for a held (or pinned) particle."""
    p = wp.tid()
    im = float(0.0)
    if free[p] != 0:
        im = inv_mass[p]
    phase_inv_mass[p] = im


@wp.func
def shape_distance(kind: int, size: wp.vec3, mesh: wp.uint64, p: wp.vec3):
    """Signed distance [m] from body-frame point p to a sphere, box, capsule or triangle mesh (Warp
    mesh ``mesh``), and the outward normal.

    ``colliders.collider_distance``'s arithmetic, written with one return (for its adjoint).
    """
    distance = float(0.0)
    n = wp.vec3(0.0, 0.0, 1.0)
    if kind == COLLIDER_MESH:
        distance = size[0]  # nothing within the search distance
        query = wp.mesh_query_point_sign_normal(mesh, p, size[0])
        if query.result:
            offset = p - wp.mesh_eval_position(mesh, query.face, query.u, query.v)
            r = wp.length(offset)
            n = wp.mesh_eval_face_normal(mesh, query.face)
            if r > 1.0e-9:
                n = offset / r * query.sign
            distance = r * query.sign
    elif kind == COLLIDER_SPHERE:
        r = wp.length(p)
        if r > 0.0:
            n = p / r
        distance = r - size[0]
    elif kind == COLLIDER_CAPSULE:
        offset = p - wp.vec3(0.0, 0.0, wp.clamp(p[2], -size[1], size[1]))
        r = wp.length(offset)
        n = wp.vec3(1.0, 0.0, 0.0)
        if r > 0.0:
            n = offset / r
        distance = r - size[0]
    else:
        q = wp.vec3(wp.abs(p[0]) - size[0], wp.abs(p[1]) - size[1], wp.abs(p[2]) - size[2])
        outside = wp.vec3(wp.max(q[0], 0.0), wp.max(q[1], 0.0), wp.max(q[2], 0.0))
        outside_length = wp.length(outside)
        if outside_length > 0.0:
            n = wp.vec3(wp.sign(p[0]) * outside[0], wp.sign(p[1]) * outside[1],
                        wp.sign(p[2]) * outside[2]) / outside_length
            distance = outside_length
        else:  # inside: leave through the nearest face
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
            distance = q[axis]
    return distance, n


@wp.func
def contact_velocity(v_relative: wp.vec3, n: wp.vec3, friction: float, static_friction: float):
    """``colliders.contact_velocity`` with one return: approach along n removed, Coulomb friction on the rest."""
    out = v_relative
    normal_speed = wp.dot(v_relative, n)
    if normal_speed < 0.0:
        tangential = v_relative - normal_speed * n
        tangential_speed = wp.length(tangential)
        if static_friction * normal_speed == 0.0:  # frictionless: the tangential part passes (same values)
            out = tangential
        elif tangential_speed <= -static_friction * normal_speed:
            out = wp.vec3(0.0)
        else:
            out = tangential * (1.0 - wp.min(-friction * normal_speed / tangential_speed, 1.0))
    return out


@wp.kernel
def collide_particles(
    # Model:
    world_particles: int,
    world_start: wp.array(dtype=int),
    kind: wp.array(dtype=int),
    size: wp.array(dtype=wp.vec3),
    mesh: wp.array(dtype=wp.uint64),
    static_friction: wp.array(dtype=float),
    slot: int,
    # State in: the particles, and each collider's pose at the end of the step
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    pose: wp.array(dtype=wp.transform),
    # Control: each collider's twist this step (world frame, about its origin; zero for a static one)
    linear_velocity: wp.array(dtype=wp.vec3),
    angular_velocity: wp.array(dtype=wp.vec3),
    # In:
    inv_mass: wp.array(dtype=float),
    thickness: wp.array(dtype=float),
    friction: wp.array(dtype=float),
    dt: float,
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Project each free particle out of collider ``slot`` of its world, with Coulomb friction relative to
    the body (contact radius half the world's thickness [m]): ``collide_with_colliders``'s arithmetic,
    one collider per launch (launched for slot 0, 1, ... in the Simulator's order), so that no
    variable changes inside a dynamic loop (Warp's adjoint would not follow it)."""
    p = wp.tid()
    xp = x_in[p]
    vp = v_in[p]
    world = p / world_particles
    c = world_start[world] + slot
    if inv_mass[p] != 0.0 and c < world_start[world + 1]:
        radius = 0.5 * thickness[world]
        body = pose[c]
        distance, normal = shape_distance(kind[c], size[c], mesh[c],
                                          wp.transform_point(wp.transform_inverse(body), xp))
        if distance < radius:
            n = wp.transform_vector(body, normal)
            xp = xp + (radius - distance) * n
            body_velocity = linear_velocity[c] + wp.cross(angular_velocity[c], xp - wp.transform_get_translation(body))
            relative = vp - body_velocity
            after = contact_velocity(relative, n, friction[c], static_friction[c])
            xp = xp + (after - relative - wp.dot(after - relative, n) * n) * dt
            vp = body_velocity + after
    x_out[p] = xp
    v_out[p] = vp


@wp.func
def pair_share(xi: wp.vec3, xj: wp.vec3, vi: wp.vec3, vj: wp.vec3, rest_offset: wp.vec3, wi: float, wj: float,
               thickness: float, friction: float, dt: float):
    """Particle i's share of its contact with j (``self_contact.particle_pair``'s arithmetic, one return):
    (position change [m], velocity change [m/s], 1), or zeros when they are apart."""
    offset = xi - xj
    distance = wp.length(offset)
    dx = wp.vec3(0.0)
    dv = wp.vec3(0.0)
    touching = float(0.0)
    if distance < thickness and wi != 0.0:
        n = wp.normalize(rest_offset)  # coincident particles part along their rest offset
        if distance > 1.0e-9:
            n = offset / distance
        share = wi / (wi + wj)
        depth = thickness - distance
        v_relative = vi - vj
        normal_speed = wp.dot(v_relative, n)
        change = wp.vec3(0.0)
        if normal_speed < 0.0:
            change = -normal_speed * n
        tangential = v_relative - normal_speed * n
        tangential_speed = wp.length(tangential)
        if tangential_speed > 0.0:
            pressure = wp.max(-normal_speed, depth / dt)
            change = change - tangential * (wp.min(friction * pressure, tangential_speed) / tangential_speed)
        change = change * share
        dx = share * depth * n + (change - wp.dot(change, n) * n) * dt
        dv = change
        touching = 1.0
    return dx, dv, touching


@wp.kernel
def self_contact_pairs(
    # Model: candidate pairs (i, j), i < j, of one world, apart by at least the exclusion distance at rest
    pairs: wp.array(dtype=wp.vec2i),
    rest: wp.array(dtype=wp.vec3),
    thickness: float,
    friction: float,
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # In:
    inv_mass: wp.array(dtype=float),
    dt: float,
    # Out: zero on entry
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """One candidate pair: each free particle of it adds its share to its own sums (atomic adds)."""
    s = wp.tid()
    ij = pairs[s]
    i = ij[0]
    j = ij[1]
    rest_offset = rest[i] - rest[j]
    wi = inv_mass[i]
    wj = inv_mass[j]
    dxi, dvi, ti = pair_share(x[i], x[j], v[i], v[j], rest_offset, wi, wj, thickness, friction, dt)
    dxj, dvj, tj = pair_share(x[j], x[i], v[j], v[i], -rest_offset, wj, wi, thickness, friction, dt)
    if ti > 0.0:
        wp.atomic_add(dx, i, dxi)
        wp.atomic_add(dv, i, dvi)
        wp.atomic_add(count, i, ti)
    if tj > 0.0:
        wp.atomic_add(dx, j, dxj)
        wp.atomic_add(dv, j, dvj)
        wp.atomic_add(count, j, tj)


@wp.kernel
def apply_pair_sums(
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    # In: the pass's sums
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """Each particle moved by the mean of its contacts' corrections (``apply_self_contact``'s Jacobi mean)."""
    p = wp.tid()
    x1 = x_in[p]
    v1 = v_in[p]
    touching = count[p]
    if touching != 0.0:
        x1 = x1 + dx[p] / touching
        v1 = v1 + dv[p] / touching
    x_out[p] = x1
    v_out[p] = v1
