"""Self-contact between particles of the cloth: the constant description, one pair's share, the
pass that finds the pairs through the spatial hash, and the Jacobi apply that ends every pass.

Each contact writes its particles' position and velocity corrections into per-particle sums
(``dx``, ``dv``, ``count``); ``apply_self_contact`` then moves each particle by the mean of its own
and clears the sums, so no pass depends on the order its threads run in.
"""

import warp as wp

from .colliders import tangential_part
from .hashing import SpatialHash, neighbour_loop

wp.set_module_options({"enable_backward": False})


@wp.struct
class SelfContact:
    """What does not change in a run and every self-contact pass reads.

    world_particles: particles per world; particles meet only particles and triangles of their world.
    thickness: particles and triangles are kept this far apart [m].
    exclusion: pairs closer than this in the rest shape never collide [m].
    friction: Coulomb coefficient between layers.
    rest: rest positions [m], shape [particle_count].
    triangles: vertex indices, shape [triangle_count, 3].
    corner_offsets, corner_triangles: the triangles at each particle (CSR: particle k's are
        corner_triangles[corner_offsets[k]:corner_offsets[k + 1]]), for the hash triangle search.
    """

    world_particles: int
    thickness: float
    exclusion: float
    friction: float
    rest: wp.array(dtype=wp.vec3)
    triangles: wp.array(dtype=wp.vec3i)
    corner_offsets: wp.array(dtype=int)
    corner_triangles: wp.array(dtype=int)


@wp.func
def friction_change(v_relative: wp.vec3, n: wp.vec3, depth: float, dt: float, friction: float):
    """Relative velocity change of one contact: approach removed, tangential slowed by Coulomb friction.

    The normal speed is the larger of the approach speed and the depth resolved per second, so a
    resting contact (where the integrator's gravity step made both equal) is counted once. Whether the
    contact sticks (the friction bound at least the tangential speed: its tangential velocity removed
    whole) is decided on the squares, so a sticking contact takes no square root and no division.
    """
    normal_speed = wp.dot(v_relative, n)
    change = wp.vec3(0.0)
    if normal_speed < 0.0:
        change = -normal_speed * n
    tangential = v_relative - normal_speed * n
    tangential_sq = wp.length_sq(tangential)
    if tangential_sq > 0.0:
        limit = friction * wp.max(-normal_speed, depth / dt)
        if limit * limit >= tangential_sq:  # sticks
            change = change - tangential
        else:  # slides: slowed by the bound
            change = change - tangential * (limit / wp.sqrt(tangential_sq))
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


@wp.struct
class PairPass:
    """What one particle-pair pass reads, for ``neighbour_loop``'s visit."""

    contact: SelfContact
    inv_mass: wp.array(dtype=float)
    x: wp.array(dtype=wp.vec3)
    v: wp.array(dtype=wp.vec3)
    dt: float


@wp.func
def visit_pair(args: PairPass, i: int, j: int):
    return particle_pair(args.contact, args.inv_mass, args.x, args.v, args.dt, i, j)


pairs_near = neighbour_loop(visit_pair)


@wp.kernel
def self_contact_particles(
    # Model:
    contact: SelfContact,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the substep's positions and velocities before contact
    v: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    table: SpatialHash,
    dt: float,
    # Out:
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """Particle-particle contacts found through the spatial hash; each particle gathers its own share."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    args = PairPass()
    args.contact = contact
    args.inv_mass = inv_mass
    args.x = x
    args.v = v
    args.dt = dt
    sum_dx, sum_dv, touching = pairs_near(table, x[i], contact.thickness, i, args)
    if touching > 0.0:
        wp.atomic_add(dx, i, sum_dx)
        wp.atomic_add(dv, i, sum_dv)
        wp.atomic_add(count, i, touching)


@wp.func
def apply_contact(dx: wp.array(dtype=wp.vec3), dv: wp.array(dtype=wp.vec3), count: wp.array(dtype=float),
                  x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), i: int):
    """Move particle i by the mean of its contact corrections (Jacobi averaging), then clear its sums."""
    touching = count[i]
    if touching == 0.0:
        return
    mean = 1.0 / touching  # one division, not six
    x[i] = x[i] + dx[i] * mean
    v[i] = v[i] + dv[i] * mean
    dx[i] = wp.vec3(0.0)
    dv[i] = wp.vec3(0.0)
    count[i] = 0.0


@wp.kernel
def apply_self_contact(
    # Scratch:
    dx: wp.array(dtype=wp.vec3),  # the pass's sums, read and cleared
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
    # State out:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """``apply_contact`` for particle i (one thread each)."""
    apply_contact(dx, dv, count, x, v, wp.tid())
