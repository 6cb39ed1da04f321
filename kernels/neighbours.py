"""Self-contact through neighbour lists (a Verlet skin): the candidates near each particle are found
once, through the spatial hash, within the thickness plus a margin, and every substep after tests only
those, until some particle has moved farther than ``trigger`` from where it was at the build.

Why a candidate list is complete: if no particle (or triangle corner) has moved more than ``trigger``
since the build, no distance between a particle and a particle or a point of a triangle has changed
by more than 2 trigger. A contact now (closer than h) was closer than h + 2 trigger at the build, and
the build lists everything closer than h + margin with margin >= 2 trigger. Each candidate keeps its
distance at the build, and a substep tests only those within h + 2 moved (``moved``: how far the
farthest particle has gone since the build; tighter: the particle's own displacement plus moved), so
a wide margin (rare builds) costs one compare per candidate that cannot touch yet. The lists hold only
what rest exclusion lets collide; what Control may change (inverse masses) is read every substep.

Each particle's lists have a fixed capacity. A particle whose candidates did not fit keeps its true
count, and each substep searches again for it, through the table of the build and from its position
at the build, widened by the same margin: the same candidates, tested directly (a slower substep,
never a missed contact).

The rebuild flag ``rebuild[0]`` is set by ``neighbour_check`` and read on the device by every build
launch (hash, reach, lists), so a recorded plan or a captured CUDA graph rebuilds only when needed,
without a readback; ``self_contact_listed`` clears it.
"""

import warp as wp

from .hashing import SpatialHash, neighbour_loop
from .self_contact import SelfContact, particle_pair
from .triangle_contact import NearbyPass, closest_on_triangle, contacts_near, outside_grown_box, triangle_response

wp.set_module_options({"enable_backward": False})

# Relative slack on the skip test of a listed candidate (float rounding of the stored distances).
MOVED_SLACK = wp.constant(1.0e-3)


@wp.struct
class NeighbourLists:
    """Each particle's contact candidates since the last build.

    margin: candidates are everything closer than thickness + margin at the build [m].
    trigger: rebuild once any particle is farther than this from its build position [m] (<= margin / 2).
    pair_capacity, face_capacity: list slots per particle.
    pairs: particle i's candidate particles in pairs[i * pair_capacity + k], k < pair_count[i].
    pair_count: [particle_count]; above pair_capacity: the list overflowed (search again each substep).
    faces, face_count: the same for candidate triangles (indices into SelfContact.triangles).
    pair_distance, face_distance: each listed candidate's distance [m] at the build.
    x_build: positions [m] at the build, shape [particle_count] (the hash table's own copy, unsorted).
    displacement: x - x_build [m] as of this substep's check, shape [particle_count] (zero at a build).
    moved: [1], the farthest any particle has been from its build position since the build [m]: a
        candidate whose build distance is over thickness + 2 moved cannot touch yet and is skipped.
    reach: [1], the triangles' reach [m] at the build (triangle_reach).
    rebuild: [1], nonzero: rebuild at the next pass.
    builds: [1], how many builds have run (a diagnostic: builds per substep is what the skin saves).
    """

    margin: float
    trigger: float
    pair_capacity: int
    face_capacity: int
    pairs: wp.array(dtype=int)
    pair_count: wp.array(dtype=int)
    faces: wp.array(dtype=int)
    face_count: wp.array(dtype=int)
    pair_distance: wp.array(dtype=float)
    face_distance: wp.array(dtype=float)
    x_build: wp.array(dtype=wp.vec3)
    displacement: wp.array(dtype=wp.vec3)
    moved: wp.array(dtype=float)
    reach: wp.array(dtype=float)
    rebuild: wp.array(dtype=int)
    builds: wp.array(dtype=int)


@wp.func
def check_particle(x: wp.array(dtype=wp.vec3), lists: NeighbourLists, i: int):
    """Record particle i's displacement since the build; raise the rebuild flag if it is farther than
    ``trigger`` from its build position; raise ``moved`` to that distance (an atomic only where it is
    above the value read: most threads see a larger one)."""
    displacement = x[i] - lists.x_build[i]
    lists.displacement[i] = displacement
    moved_sq = wp.length_sq(displacement)
    if moved_sq > lists.trigger * lists.trigger:
        lists.rebuild[0] = 1  # every writer writes 1: no atomic needed
    if moved_sq > lists.moved[0] * lists.moved[0]:
        wp.atomic_max(lists.moved, 0, wp.sqrt(moved_sq))


@wp.kernel
def neighbour_check(
    # State in:
    x: wp.array(dtype=wp.vec3),
    # Scratch:
    lists: NeighbourLists,
):
    """``check_particle`` for particle i (one thread each)."""
    check_particle(x, lists, wp.tid())


@wp.struct
class ListPass:
    """What one list build reads and writes, for ``neighbour_loop``'s visit."""

    contact: SelfContact
    x: wp.array(dtype=wp.vec3)
    radius: float  # thickness + margin + reach: every candidate triangle has a corner this close
    lists: NeighbourLists


@wp.func
def list_candidates(args: ListPass, i: int, j: int):
    """Append j (if closer than h + margin) and j's triangles closer than h + margin whose first corner
    within the radius is j (each triangle once) to i's lists; the true counts go on past the capacity."""
    if j == i:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    contact = args.contact
    lists = args.lists
    within = contact.thickness + lists.margin
    xi = args.x[i]
    if wp.length_sq(contact.rest[i] - contact.rest[j]) < contact.exclusion * contact.exclusion:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0  # nor any triangle at j (see triangles_through)
    pair_sq = wp.length_sq(args.x[j] - xi)
    if pair_sq < within * within:
        k = lists.pair_count[i]
        if k < lists.pair_capacity:
            lists.pairs[i * lists.pair_capacity + k] = j
            lists.pair_distance[i * lists.pair_capacity + k] = wp.sqrt(pair_sq)
        lists.pair_count[i] = k + 1
    radius_sq = args.radius * args.radius
    for c in range(contact.corner_offsets[j], contact.corner_offsets[j + 1]):
        face = contact.corner_triangles[c]
        tri = contact.triangles[face]
        if tri[0] != i and tri[1] != i and tri[2] != i:
            # Is j the first corner within the radius? Corners are read only as far as that needs.
            xa = args.x[tri[0]]
            a_within = wp.length_sq(xa - xi) < radius_sq
            first = tri[0] == j and a_within
            if tri[0] != j and not a_within:
                b_within = wp.length_sq(args.x[tri[1]] - xi) < radius_sq
                first = (tri[1] == j and b_within) or (tri[2] == j and not b_within)
            if first and not outside_grown_box(xi, xa, args.x[tri[1]], args.x[tri[2]], within):
                xb = args.x[tri[1]]
                xc = args.x[tri[2]]
                rest_i = contact.rest[i]
                near = wp.min(wp.length_sq(rest_i - contact.rest[tri[0]]),
                              wp.min(wp.length_sq(rest_i - contact.rest[tri[1]]),
                                     wp.length_sq(rest_i - contact.rest[tri[2]])))
                if near >= contact.exclusion * contact.exclusion:  # before the closest point: cheaper
                    weights = closest_on_triangle(xi, xa, xb, xc)
                    closest = weights[0] * xa + weights[1] * xb + weights[2] * xc
                    face_sq = wp.length_sq(xi - closest)
                    if face_sq < within * within:
                        k = lists.face_count[i]
                        if k < lists.face_capacity:
                            lists.faces[i * lists.face_capacity + k] = face
                            lists.face_distance[i * lists.face_capacity + k] = wp.sqrt(face_sq)
                        lists.face_count[i] = k + 1
    return wp.vec3(0.0), wp.vec3(0.0), 0.0


candidates_near = neighbour_loop(list_candidates)


@wp.func
def sort_by_index(ids: wp.array(dtype=int), distance: wp.array(dtype=float), start: int, count: int):
    """Sort ids[start:start + count] ascending (no two equal), carrying their distances (insertion sort:
    a list holds a few dozen). Listed contacts are then summed in an order that no build's timing, cell
    width or margin changes: a run's result depends only on which contacts there are."""
    for k in range(start + 1, start + count):
        key = ids[k]
        key_distance = distance[k]
        m = k
        while m > start:
            if ids[m - 1] < key:
                break
            ids[m] = ids[m - 1]
            distance[m] = distance[m - 1]
            m -= 1
        ids[m] = key
        distance[m] = key_distance


@wp.kernel
def build_neighbour_lists(
    # Model:
    contact: SelfContact,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the positions the table was just built over
    # In:
    table: SpatialHash,
    reach: wp.array(dtype=float),  # [1], triangle_reach's at these positions (0 without triangles)
    # Scratch:
    lists: NeighbourLists,
):
    """If the rebuild flag is up: particle i's candidates, from one hash query of radius h + margin + reach."""
    i = wp.tid()
    if lists.rebuild[0] == 0:
        return
    if i == 0:
        lists.reach[0] = reach[0]
        lists.builds[0] = lists.builds[0] + 1
        lists.moved[0] = 0.0  # every particle is at its build position
    lists.x_build[i] = x[i]
    lists.displacement[i] = wp.vec3(0.0)
    lists.pair_count[i] = 0
    lists.face_count[i] = 0
    args = ListPass()
    args.contact = contact
    args.x = x
    args.radius = contact.thickness + lists.margin + reach[0]
    args.lists = lists
    candidates_near(table, x[i], args.radius, i, args)
    if lists.pair_count[i] <= lists.pair_capacity and lists.face_count[i] <= lists.face_capacity:
        sort_by_index(lists.pairs, lists.pair_distance, i * lists.pair_capacity, lists.pair_count[i])
        sort_by_index(lists.faces, lists.face_distance, i * lists.face_capacity, lists.face_count[i])


@wp.func
def listed_contact(
    contact: SelfContact,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    table: SpatialHash,
    dt: float,
    lists: NeighbourLists,
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
    i: int,
):
    """Particle i against its listed particles and triangles (the triangles' corners take their shares).

    Sums the same contacts as a full search of this substep (see the module docstring), in list order.
    """
    if i == 0:
        lists.rebuild[0] = 0  # no thread of this launch reads it
    pairs = lists.pair_count[i]
    faces = lists.face_count[i]
    sum_dx = wp.vec3(0.0)
    sum_dv = wp.vec3(0.0)
    touching = float(0.0)
    if pairs > lists.pair_capacity or faces > lists.face_capacity:
        # Overflowed: search again from the build, widened by the margin, testing this substep's positions.
        args = NearbyPass()
        args.contact = contact
        args.inv_mass = inv_mass
        args.x = x
        args.x_search = lists.x_build
        args.v = v
        args.dt = dt
        args.radius = contact.thickness + lists.margin + lists.reach[0]
        args.dx = dx
        args.dv = dv
        args.count = count
        sum_dx, sum_dv, touching = contacts_near(table, lists.x_build[i], args.radius, i, args)
    else:
        # A distance from i to a particle or a point of a triangle has changed since the build by at most
        # i's own displacement plus the farthest any particle has moved (moved): a slow particle's bound is
        # near half of 2 moved, however fast the cloth's fastest part. The slack covers float rounding.
        moved_i = lists.displacement[i]  # xi - x_build[i]
        bound = (wp.length(moved_i) + lists.moved[0]) * (1.0 + MOVED_SLACK)
        reachable = contact.thickness * (1.0 + MOVED_SLACK) + bound
        xi = x[i]
        if inv_mass[i] != 0.0:
            base = i * lists.pair_capacity
            for k in range(pairs):
                if lists.pair_distance[base + k] < reachable:
                    a, b, c = particle_pair(contact, inv_mass, x, v, dt, i, lists.pairs[base + k])
                    sum_dx += a
                    sum_dv += b
                    touching += c
        base = i * lists.face_capacity
        for k in range(faces):
            gap = lists.face_distance[base + k] - contact.thickness * (1.0 + MOVED_SLACK)
            if gap < bound:  # not i's own nor excluded: the build saw to that
                tri = contact.triangles[lists.faces[base + k]]
                # The distance to the triangle has changed by at most the largest displacement of a corner
                # relative to i's: cloth moving together (a creeping fold) keeps its far candidates out. The
                # check wrote the displacements, so a rejected face costs three reads, not six.
                near = gap <= 0.0
                if not near:
                    relative = wp.max(wp.length_sq(lists.displacement[tri[0]] - moved_i),
                                      wp.max(wp.length_sq(lists.displacement[tri[1]] - moved_i),
                                             wp.length_sq(lists.displacement[tri[2]] - moved_i)))
                    near = gap * gap < relative * (1.0 + MOVED_SLACK)
                if near:
                    xa = x[tri[0]]
                    xb = x[tri[1]]
                    xc = x[tri[2]]
                    if not outside_grown_box(xi, xa, xb, xc, contact.thickness):
                        triangle_response(contact, inv_mass, x, v, dt, i, tri, xi, xa, xb, xc, dx, dv, count)
    if touching > 0.0:
        wp.atomic_add(dx, i, sum_dx)
        wp.atomic_add(dv, i, sum_dv)
        wp.atomic_add(count, i, touching)


@wp.kernel
def self_contact_listed(
    # Model:
    contact: SelfContact,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the substep's positions and velocities before contact
    v: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    table: SpatialHash,  # as of the lists' build (for a particle whose lists overflowed)
    dt: float,
    # Scratch:
    lists: NeighbourLists,  # read; its rebuild flag cleared
    # Out:
    dx: wp.array(dtype=wp.vec3),
    dv: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=float),
):
    """``listed_contact`` for particle i (one thread each)."""
    listed_contact(contact, x, v, inv_mass, table, dt, lists, dx, dv, count, wp.tid())
