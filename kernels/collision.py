"""Contact with obstacles (spheres, boxes, capsules, triangle meshes) and of the cloth with itself.

Both are position corrections applied after the integrator and strain limiting, so they hold at
any step size: a particle found inside is put back on the surface, its approaching normal
velocity is removed and Coulomb friction slows its tangential velocity. A stiff penalty force
would have to stop a layer within the thickness (a few mm) and would shrink the stable step of
the explicit integrators by orders of magnitude.
"""

import warp as wp

from .colliders import (  # noqa: F401  (re-exported while the split goes on)
    COLLIDER_BOX,
    COLLIDER_CAPSULE,
    COLLIDER_MESH,
    COLLIDER_SPHERE,
    Colliders,
    advance_collider_poses,
    collide_with_colliders,
    tangential_part,
)

# Hash grids wrap cell coordinates modulo their size, so a sheet lying in an axis plane (flat on a
# table, hanging straight) fills only a side x side slice of the buckets: at 256^2 a query met 16x
# the points it should. Hashing positions turned by this fixed, generic rotation spreads such
# sheets over all the buckets. Distances are measured on the unturned positions.
HASH_ROTATION = wp.constant(wp.mat33(
    0.509501378, 0.133584158, 0.850037422,
    0.642052349, 0.598669445, -0.478919281,
    -0.572867460, 0.789778557, 0.219254885,
))
# Queries in the turned frame reach this much further, for the rotation's float rounding.
HASH_QUERY_SLACK = wp.constant(1.0e-6)


@wp.kernel
def turn_for_hashing(x: wp.array(dtype=wp.vec3), turned: wp.array(dtype=wp.vec3)):
    """turned = HASH_ROTATION x: the positions a hash grid is built over."""
    i = wp.tid()
    turned[i] = HASH_ROTATION * x[i]


@wp.struct
class SelfContact:
    """What the self-collision passes read and accumulate.

    grid: wp.HashGrid id over the particle positions, built each substep, grouped by world; or, with
        ``per_world`` = 1, ``grids``: one grid id per world, each over that world's particles.
    bvh: wp.Bvh id over the cloth's triangle boxes, grouped by world (0 when triangle tests are off).
    world_particles: particles per world; particles meet only particles and triangles of their world.
    thickness: particles and triangles are kept this far apart [m].
    exclusion: pairs closer than this in the rest shape never collide [m].
    friction: Coulomb coefficient between layers.
    rest: rest positions [m], shape [particle_count].
    triangles: vertex indices, shape [triangle_count, 3].
    corner_offsets, corner_triangles: the triangles at each particle (CSR: particle k's are
        corner_triangles[corner_offsets[k]:corner_offsets[k + 1]]), for the grid triangle search.
    reach: [1], the largest distance [m] from a point of a triangle to its nearest corner, this substep.
    dx, dv, count: per-particle correction sums and contact counts (zeroed after each apply).
    """

    grid: wp.uint64
    grids: wp.array(dtype=wp.uint64)
    per_world: int
    bvh: wp.uint64
    world_particles: int
    thickness: float
    exclusion: float
    friction: float
    rest: wp.array(dtype=wp.vec3)
    triangles: wp.array(dtype=wp.vec3i)
    corner_offsets: wp.array(dtype=int)
    corner_triangles: wp.array(dtype=int)
    reach: wp.array(dtype=float)
    dx: wp.array(dtype=wp.vec3)
    dv: wp.array(dtype=wp.vec3)
    count: wp.array(dtype=float)


@wp.func
def friction_change(v_relative: wp.vec3, n: wp.vec3, depth: float, dt: float, friction: float):
    """Relative velocity change of one contact: approach removed, tangential slowed by Coulomb friction.

    The normal speed is the larger of the approach speed and the depth resolved per second, so a
    resting contact (where the integrator's gravity step made both equal) is counted once.
    """
    normal_speed = wp.dot(v_relative, n)
    change = wp.vec3(0.0)
    if normal_speed < 0.0:
        change = -normal_speed * n
    tangential = v_relative - normal_speed * n
    tangential_speed = wp.length(tangential)
    if tangential_speed > 0.0:
        pressure = wp.max(-normal_speed, depth / dt)
        change = change - tangential * (wp.min(friction * pressure, tangential_speed) / tangential_speed)
    return change


@wp.func
def particle_pair(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    i: int,
    j: int,
):
    """Particle i's share of its contact with j: (position change, velocity change, 1) or zeros if none."""
    offset = x[i] - x[j]
    distance = wp.length(offset)
    if j == i or distance >= contact.thickness:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    rest_offset = contact.rest[i] - contact.rest[j]
    if wp.length(rest_offset) < contact.exclusion:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    n = wp.normalize(rest_offset)  # coincident particles part along their rest offset
    if distance > 1.0e-9:
        n = offset / distance
    wi = inv_mass[i]
    share = wi / (wi + inv_mass[j])
    depth = contact.thickness - distance
    change = share * friction_change(v[i] - v[j], n, depth, dt, contact.friction)
    return share * depth * n + tangential_part(change, n) * dt, change, 1.0


@wp.kernel
def self_contact_particles(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
):
    """Particle-particle contacts from the hash grid(s); each particle gathers its own share.

    One grid grouped by world, or (``contact.per_world``) one grid per world built over that
    world's slice of the positions, whose indices are then local to the world.
    """
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    dx = wp.vec3(0.0)
    dv = wp.vec3(0.0)
    touching = float(0.0)
    world = i / contact.world_particles
    j = int(0)
    if contact.per_world == 0:
        query = wp.hash_grid_query(contact.grid, HASH_ROTATION * x[i], contact.thickness + HASH_QUERY_SLACK, world)
        while wp.hash_grid_query_next(query, j):
            ddx, ddv, hit = particle_pair(contact, inv_mass, x, v, dt, i, j)
            dx += ddx
            dv += ddv
            touching += hit
    else:
        base = world * contact.world_particles
        local = wp.hash_grid_query(contact.grids[world], HASH_ROTATION * x[i], contact.thickness + HASH_QUERY_SLACK)
        while wp.hash_grid_query_next(local, j):
            ddx, ddv, hit = particle_pair(contact, inv_mass, x, v, dt, i, base + j)
            dx += ddx
            dv += ddv
            touching += hit
    if touching > 0.0:
        wp.atomic_add(contact.dx, i, dx)
        wp.atomic_add(contact.dv, i, dv)
        wp.atomic_add(contact.count, i, touching)


@wp.func
def closest_on_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Barycentric weights (of a, b, c) of the point of triangle abc closest to p (Ericson 5.1.5)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return wp.vec3(1.0, 0.0, 0.0)
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return wp.vec3(0.0, 1.0, 0.0)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return wp.vec3(1.0 - t, t, 0.0)
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return wp.vec3(0.0, 0.0, 1.0)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return wp.vec3(1.0 - t, 0.0, t)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return wp.vec3(0.0, 1.0 - t, t)
    denominator = va + vb + vc
    if denominator <= 0.0:  # degenerate triangle: take its first vertex
        return wp.vec3(1.0, 0.0, 0.0)
    wb = vb / denominator
    wc = vc / denominator
    return wp.vec3(1.0 - wb - wc, wb, wc)


@wp.kernel
def triangle_bounds(
    x: wp.array(dtype=wp.vec3),
    triangles: wp.array(dtype=wp.vec3i),
    lowers: wp.array(dtype=wp.vec3),
    uppers: wp.array(dtype=wp.vec3),
):
    """Each triangle's axis-aligned box [m] at positions x, for the BVH's refit."""
    t = wp.tid()
    tri = triangles[t]
    a = x[tri[0]]
    b = x[tri[1]]
    c = x[tri[2]]
    lowers[t] = wp.min(a, wp.min(b, c))
    uppers[t] = wp.max(a, wp.max(b, c))


@wp.func
def particle_triangle(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    p: int,
    face: int,
):
    """Particle p against triangle ``face``: if closer than the thickness (and neither p's own nor
    near it at rest), add p's and the corners' shares of the separation to the contact sums."""
    tri = contact.triangles[face]
    a = tri[0]
    b = tri[1]
    c = tri[2]
    if a == p or b == p or c == p:
        return
    rest_p = contact.rest[p]
    near = wp.min(wp.length(rest_p - contact.rest[a]),
                  wp.min(wp.length(rest_p - contact.rest[b]), wp.length(rest_p - contact.rest[c])))
    if near < contact.exclusion:
        return
    xp = x[p]
    h = contact.thickness
    weights = closest_on_triangle(xp, x[a], x[b], x[c])
    closest = weights[0] * x[a] + weights[1] * x[b] + weights[2] * x[c]
    offset = xp - closest
    distance = wp.length(offset)
    if distance >= h:
        return
    n = wp.vec3(0.0)
    if distance > 1.0e-9:
        n = offset / distance
    else:
        n = wp.normalize(wp.cross(x[b] - x[a], x[c] - x[a]))
    w_p = inv_mass[p]
    total = (w_p + weights[0] * weights[0] * inv_mass[a] + weights[1] * weights[1] * inv_mass[b]
             + weights[2] * weights[2] * inv_mass[c])
    if total == 0.0:
        return
    depth = h - distance
    v_triangle = weights[0] * v[a] + weights[1] * v[b] + weights[2] * v[c]
    change = friction_change(v[p] - v_triangle, n, depth, dt, contact.friction) / total
    push = (depth / total) * n + tangential_part(change, n) * dt
    wp.atomic_add(contact.dx, p, w_p * push)
    wp.atomic_add(contact.dv, p, w_p * change)
    wp.atomic_add(contact.count, p, 1.0)
    for k in range(3):
        corner = tri[k]
        share = inv_mass[corner] * weights[k]
        wp.atomic_sub(contact.dx, corner, share * push)
        wp.atomic_sub(contact.dv, corner, share * change)
        wp.atomic_add(contact.count, corner, 1.0)


@wp.kernel
def self_contact_triangles(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
):
    """Particle-triangle contacts from the triangle BVH; the triangle's corners take their shares."""
    p = wp.tid()
    xp = x[p]
    h = contact.thickness
    root = wp.bvh_get_group_root(contact.bvh, p / contact.world_particles)
    query = wp.bvh_query_aabb(contact.bvh, xp - wp.vec3(h), xp + wp.vec3(h), root)
    face = int(0)
    while wp.bvh_query_next(query, face):
        particle_triangle(contact, inv_mass, x, v, dt, p, face)


@wp.kernel
def triangle_reach(
    x: wp.array(dtype=wp.vec3),
    triangles: wp.array(dtype=wp.vec3i),
    threads: int,
    reach: wp.array(dtype=float),
):
    """reach[0] = max over triangles of (longest edge / sqrt 3) [m]: every point of a triangle lies
    that close to one of its corners (the equilateral triangle's centre is the worst case). Zero it first.

    Launch ``threads`` threads, fewer than triangles (REACH_THREADS): each takes every threads-th
    triangle and writes one atomic max, since a hundred thousand atomics on one address queue up for tens of us.
    """
    tid = wp.tid()
    longest = float(0.0)
    for t in range(tid, triangles.shape[0], threads):
        tri = triangles[t]
        a = x[tri[0]]
        b = x[tri[1]]
        c = x[tri[2]]
        longest = wp.max(longest, wp.max(wp.length(b - a), wp.max(wp.length(c - b), wp.length(a - c))))
    wp.atomic_max(reach, 0, longest * 0.5773503 * 1.0001)  # a hair over, for rounding


# Threads of a triangle_reach launch (at most): enough to read the triangles at full bandwidth.
REACH_THREADS = 8192


@wp.func
def triangles_through(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    p: int,
    j: int,
    radius: float,
):
    """Test p against the triangles at corner j that j is the first corner of within ``radius`` of p
    (so each triangle near p is tested once, from one corner)."""
    if wp.length(contact.rest[p] - contact.rest[j]) < contact.exclusion:
        return  # every triangle at j is excluded for p
    xp = x[p]
    for k in range(contact.corner_offsets[j], contact.corner_offsets[j + 1]):
        face = contact.corner_triangles[k]
        tri = contact.triangles[face]
        first = tri[2]
        if wp.length(x[tri[0]] - xp) < radius:
            first = tri[0]
        elif wp.length(x[tri[1]] - xp) < radius:
            first = tri[1]
        if first == j:
            particle_triangle(contact, inv_mass, x, v, dt, p, face)


@wp.func
def nearby_contacts(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    i: int,
    j: int,
    radius: float,
):
    """A candidate j of particle i's widened query: if within ``radius``, i's share of their pair
    contact (returned, as ``particle_pair``; none for a pinned i) and i against j's triangles (summed)."""
    if j == i or wp.length(x[j] - x[i]) >= radius:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    triangles_through(contact, inv_mass, x, v, dt, i, j, radius)
    if inv_mass[i] == 0.0:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    return particle_pair(contact, inv_mass, x, v, dt, i, j)


@wp.kernel
def self_contact_nearby(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
):
    """Particle pairs and particle-triangle contacts from one hash-grid search.

    A triangle closer than the thickness h to p has a corner within h + reach of p (see
    ``triangle_reach``), so one query of that radius finds both: pairs closer than h, and, through
    each corner found, the triangles at that corner (``corner_triangles``). No BVH is built or refitted.
    """
    i = wp.tid()
    dx = wp.vec3(0.0)
    dv = wp.vec3(0.0)
    touching = float(0.0)
    world = i / contact.world_particles
    radius = contact.thickness + contact.reach[0]
    xi = x[i]
    j = int(0)
    if contact.per_world == 0:
        query = wp.hash_grid_query(contact.grid, HASH_ROTATION * xi, radius + HASH_QUERY_SLACK, world)
        while wp.hash_grid_query_next(query, j):
            ddx, ddv, hit = nearby_contacts(contact, inv_mass, x, v, dt, i, j, radius)
            dx += ddx
            dv += ddv
            touching += hit
    else:
        base = world * contact.world_particles
        local = wp.hash_grid_query(contact.grids[world], HASH_ROTATION * xi, radius + HASH_QUERY_SLACK)
        while wp.hash_grid_query_next(local, j):
            ddx, ddv, hit = nearby_contacts(contact, inv_mass, x, v, dt, i, base + j, radius)
            dx += ddx
            dv += ddv
            touching += hit
    if touching > 0.0:
        wp.atomic_add(contact.dx, i, dx)
        wp.atomic_add(contact.dv, i, dv)
        wp.atomic_add(contact.count, i, touching)


@wp.kernel
def apply_self_contact(
    contact: SelfContact,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """Move each particle by the mean of its contact corrections (Jacobi averaging), then clear the sums."""
    i = wp.tid()
    count = contact.count[i]
    if count == 0.0:
        return
    x[i] = x[i] + contact.dx[i] / count
    v[i] = v[i] + contact.dv[i] / count
    contact.dx[i] = wp.vec3(0.0)
    contact.dv[i] = wp.vec3(0.0)
    contact.count[i] = 0.0


@wp.kernel
def list_hashed_pairs(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    capacity: int,
    pairs: wp.array(dtype=wp.vec2i),
    count: wp.array(dtype=int),
):
    """Every pair i < j closer than ``radius``, found through the hash grid over the turned positions
    (``turn_for_hashing``), up to ``capacity`` written."""
    i = wp.tid()
    xi = x[i]
    query = wp.hash_grid_query(grid, HASH_ROTATION * xi, radius + HASH_QUERY_SLACK)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if j > i and wp.length(xi - x[j]) < radius:
            slot = wp.atomic_add(count, 0, 1)
            if slot < capacity:
                pairs[slot] = wp.vec2i(i, j)
