"""Self-contact between particles and the cloth's triangles, which stops a layer slipping through a
lattice coarser than the thickness: the point-triangle test, the triangles' reach, and the two
searches (the spatial hash, widened by the reach, or a BVH of the triangles' boxes).
"""

import warp as wp

from .colliders import tangential_part
from .hashing import SpatialHash, neighbour_loop
from .self_contact import SelfContact, friction_change, particle_pair

wp.set_module_options({"enable_backward": False})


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


@wp.func
def outside_grown_box(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3, h: float):
    """Whether p lies outside the axis-aligned box of triangle abc grown by h on every side."""
    low = wp.min(a, wp.min(b, c)) - wp.vec3(h)
    high = wp.max(a, wp.max(b, c)) + wp.vec3(h)
    return (p[0] < low[0] or p[1] < low[1] or p[2] < low[2]
            or p[0] > high[0] or p[1] > high[1] or p[2] > high[2])


@wp.func
def particle_triangle(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    p: int,
    face: int,
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """Particle p against triangle ``face``: if closer than the thickness (and neither p's own nor
    near it at rest), add p's and the corners' shares of the separation to the sums dx, dv, count."""
    tri = contact.triangles[face]
    a = tri[0]
    b = tri[1]
    c = tri[2]
    if a == p or b == p or c == p:
        return
    xp = x[p]
    h = contact.thickness
    xa = x[a]
    xb = x[b]
    xc = x[c]
    if outside_grown_box(xp, xa, xb, xc, h):
        return  # cheaper to see than the closest point
    rest_p = contact.rest[p]
    near = wp.min(wp.length_sq(rest_p - contact.rest[a]),
                  wp.min(wp.length_sq(rest_p - contact.rest[b]), wp.length_sq(rest_p - contact.rest[c])))
    if near < contact.exclusion * contact.exclusion:
        return
    own_dx, own_dv, touching = triangle_response(contact, inv_mass, v, dt, p, tri, xp, xa, xb, xc, dx, dv, count)
    if touching > 0.0:
        wp.atomic_add(dx, p, own_dx)
        wp.atomic_add(dv, p, own_dv)
        wp.atomic_add(count, p, touching)


@wp.func
def triangle_response(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    p: int,
    tri: wp.vec3i,
    xp: wp.vec3,
    xa: wp.vec3,
    xb: wp.vec3,
    xc: wp.vec3,
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """The contact of p (at xp) with triangle ``tri`` (corners at xa, xb, xc) if closer than the thickness,
    p neither a corner nor excluded at rest (the caller has checked): the corners' shares added to dx, dv,
    count, and p's returned, (position change, velocity change, 1), or zeros if none (the caller sums it:
    a listed pass with p's pairs, in a register, not through three more read-modify-writes a contact)."""
    h = contact.thickness
    weights = closest_on_triangle(xp, xa, xb, xc)
    closest = weights[0] * xa + weights[1] * xb + weights[2] * xc
    offset = xp - closest
    distance = wp.length(offset)
    if distance >= h:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    a = tri[0]
    b = tri[1]
    c = tri[2]
    n = wp.vec3(0.0)
    if distance > 1.0e-9:
        n = offset / distance
    else:
        n = wp.normalize(wp.cross(xb - xa, xc - xa))
    w_p = inv_mass[p]
    total = (w_p + weights[0] * weights[0] * inv_mass[a] + weights[1] * weights[1] * inv_mass[b]
             + weights[2] * weights[2] * inv_mass[c])
    if total == 0.0:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    depth = h - distance
    v_triangle = weights[0] * v[a] + weights[1] * v[b] + weights[2] * v[c]
    change = friction_change(v[p] - v_triangle, n, depth, dt, contact.friction) / total
    push = (depth / total) * n + tangential_part(change, n) * dt
    for k in range(3):
        corner = tri[k]
        share = inv_mass[corner] * weights[k]
        wp.atomic_sub(dx, corner, share * push)
        wp.atomic_sub(dv, corner, share * change)
        wp.atomic_add(count, corner, 1.0)
    return w_p * push, w_p * change, 1.0


@wp.kernel
def triangle_bounds(
    # Model:
    triangles: wp.array(dtype=wp.vec3i),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # Out:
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


@wp.kernel
def self_contact_triangles(
    # Model:
    contact: SelfContact,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the substep's positions and velocities before contact
    v: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    bvh: wp.uint64,  # the triangles' boxes (triangle_bounds, refitted), grouped by world
    dt: float,
    # Out:
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """Particle-triangle contacts from the triangle BVH; the triangle's corners take their shares."""
    p = wp.tid()
    xp = x[p]
    h = contact.thickness
    root = wp.bvh_get_group_root(bvh, p / contact.world_particles)
    query = wp.bvh_query_aabb(bvh, xp - wp.vec3(h), xp + wp.vec3(h), root)
    face = int(0)
    while wp.bvh_query_next(query, face):
        particle_triangle(contact, inv_mass, x, v, dt, p, face, dx, dv, count)


@wp.func
def corner_reach_sq(a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """The square of the largest distance [m^2] from a point of triangle abc to its nearest corner:
    the circumradius of an acute triangle, half the longest edge of any other (an upper bound there)."""
    ab = wp.length_sq(b - a)
    bc = wp.length_sq(c - b)
    ca = wp.length_sq(a - c)
    longest = wp.max(ab, wp.max(bc, ca))
    if ab + bc + ca - longest <= longest:  # right or obtuse: no interior point beats an edge's midpoint
        return 0.25 * longest
    area16 = 2.0 * (ab * bc + bc * ca + ca * ab) - (ab * ab + bc * bc + ca * ca)  # 16 area^2
    return wp.min(ab * bc * ca / area16, longest / 3.0)  # never above the equilateral's bound


@wp.kernel
def triangle_reach(
    # Model:
    triangles: wp.array(dtype=wp.vec3i),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # In:
    threads: int,
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0 (the neighbour lists' rebuild flag)
    # Out:
    reach: wp.array(dtype=float),  # zero it first (zero_reach)
):
    """reach[0] = max over triangles of the distance [m] from any of its points to its nearest corner
    (``corner_reach_sq``), a hair over for rounding: a triangle within h of p has a corner within h + reach.

    Launch ``threads`` threads, fewer than triangles (REACH_THREADS on CUDA, 1 on the CPU): each
    takes every threads-th triangle and writes one atomic max, since a hundred thousand atomics on
    one address queue up for tens of us.
    """
    tid = wp.tid()
    if gate[0] == 0:
        return
    largest = float(0.0)
    for t in range(tid, triangles.shape[0], threads):
        tri = triangles[t]
        largest = wp.max(largest, corner_reach_sq(x[tri[0]], x[tri[1]], x[tri[2]]))
    wp.atomic_max(reach, 0, wp.sqrt(largest) * 1.0001)


@wp.kernel
def zero_reach(
    # In:
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0
    # Out:
    reach: wp.array(dtype=float),
):
    """reach[0] = 0 before triangle_reach (launch one thread)."""
    if gate[0] != 0:
        reach[0] = 0.0


# Threads of a triangle_reach launch on CUDA (at most): enough to read the triangles at full bandwidth.
REACH_THREADS = 8192


@wp.func
def triangles_through(
    contact: SelfContact,
    inv_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    x_search: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    p: int,
    j: int,
    radius: float,
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """Test p against the triangles at corner j (within ``radius`` of p) whose first corner within
    ``radius`` of p is j, so each triangle near p is tested once, from one corner; p's own are skipped.

    ``x_search``: the positions the hash was built over and queried with (``x`` itself, or the
    neighbour lists' build-time positions), so "first corner within the radius" means what the search saw.
    """
    if wp.length_sq(contact.rest[p] - contact.rest[j]) < contact.exclusion * contact.exclusion:
        return  # every triangle at j is excluded for p
    xp = x[p]
    sp = x_search[p]
    radius_sq = radius * radius
    for k in range(contact.corner_offsets[j], contact.corner_offsets[j + 1]):
        face = contact.corner_triangles[k]
        tri = contact.triangles[face]
        if tri[0] != p and tri[1] != p and tri[2] != p:
            xa = x[tri[0]]
            xb = x[tri[1]]
            if not outside_grown_box(xp, xa, xb, x[tri[2]], contact.thickness):
                first = tri[2]
                if wp.length_sq(x_search[tri[0]] - sp) < radius_sq:
                    first = tri[0]
                elif wp.length_sq(x_search[tri[1]] - sp) < radius_sq:
                    first = tri[1]
                if first == j:
                    particle_triangle(contact, inv_mass, x, v, dt, p, face, dx, dv, count)


@wp.struct
class NearbyPass:
    """What one pass of the hash triangle search reads and sums into, for ``neighbour_loop``'s visit."""

    contact: SelfContact
    inv_mass: wp.array(dtype=float)
    x: wp.array(dtype=wp.vec3)
    x_search: wp.array(dtype=wp.vec3)  # the positions the table was built over (see triangles_through)
    v: wp.array(dtype=wp.vec3)
    dt: float
    radius: float
    dx: wp.array(dtype=wp.vec3)
    dv: wp.array(dtype=wp.vec3)
    count: wp.array(dtype=float)


@wp.func
def visit_nearby(args: NearbyPass, i: int, j: int):
    """A candidate j within the radius of i: i against j's triangles (summed into args' arrays), and
    i's share of their pair contact (returned, as ``particle_pair``; none for a pinned i)."""
    if j == i:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    triangles_through(args.contact, args.inv_mass, args.x, args.x_search, args.v, args.dt, i, j, args.radius,
                      args.dx, args.dv, args.count)
    if args.inv_mass[i] == 0.0:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    return particle_pair(args.contact, args.inv_mass, args.x, args.v, args.dt, i, j)


contacts_near = neighbour_loop(visit_nearby)


@wp.kernel
def self_contact_nearby(
    # Model:
    contact: SelfContact,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the substep's positions and velocities before contact
    v: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    table: SpatialHash,
    reach: wp.array(dtype=float),  # triangle_reach's, this substep
    dt: float,
    # Out:
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """Particle pairs and particle-triangle contacts from one spatial-hash search.

    A triangle closer than the thickness h to p has a corner within h + reach of p (see
    ``triangle_reach``), so one query of that radius finds both: pairs closer than h, and, through
    each corner found, the triangles at that corner (``corner_triangles``). No BVH is built or refitted.
    """
    i = wp.tid()
    args = NearbyPass()
    args.contact = contact
    args.inv_mass = inv_mass
    args.x = x
    args.x_search = x
    args.v = v
    args.dt = dt
    args.radius = contact.thickness + reach[0]
    args.dx = dx
    args.dv = dv
    args.count = count
    sum_dx, sum_dv, touching = contacts_near(table, x[i], args.radius, i, args)
    if touching > 0.0:
        wp.atomic_add(dx, i, sum_dx)
        wp.atomic_add(dv, i, sum_dv)
        wp.atomic_add(count, i, touching)
