"""Self-contact through neighbour lists (a Verlet skin): the candidates near each particle are found
once, through the spatial hash, within the thickness plus a margin, and every substep after tests only
those, until the particles' displacements since the build could differ by more than the margin.

Why a candidate list is complete: let d_k be particle k's displacement since the build. A point of a
triangle moves by the barycentric mean of its corners' displacements, so no distance between a particle
i and a particle or a point of a triangle has changed by more than |d_i - d| for some d in the convex
hull of the d_k, and that is at most the spread (``moved[1]``), the smaller of two bounds on every |d_i - d_j|:
2 max |d_k| (the triangle inequality through 0) and the diagonal of the box [low, high] that holds
every d_k (two points of a box are no farther apart than its diagonal). A contact now (closer than h)
was closer than h + spread at the build, and the build lists everything closer than h + margin: the
lists are complete while spread <= margin, so the check rebuilds once spread > 2 trigger (trigger <=
margin / 2). The box is what a cloth moving as a whole (falling, carried) gains: its particles'
displacements are alike, its box small, however far it has gone. Each candidate keeps its distance at
the build, and a substep tests only those within h plus particle i's own bound: the smaller of
|d_i| + max |d_k| and the distance from d_i to the farthest corner of the box, so a wide margin (rare
builds) costs one compare per candidate that cannot touch yet. The lists hold only what rest exclusion
lets collide; what Control may change (inverse masses) is read every substep.

Triangles are listed from one corner each, their owner (``OwnedTriangles``: the corner nearest
its farthest corner in the rest shape, so a lattice's right angle). If a point q of a triangle lies within
h + margin of particle i, its owner o lies within h + margin + R of i, R the owner reach (``owner_reach``,
measured at the build): |x_i - x_o| <= |x_i - q| + |q - x_o|, and the point of a triangle farthest from a
corner is a corner. So the build's one hash query, of radius h + margin + R, meets each candidate triangle
once, through its owner, with no test of which corner saw it first (R is at least the corner reach, so the
overflow search of ``triangle_contact.contacts_near`` with the same radius is complete too).

Each particle's lists have a fixed capacity. A particle whose candidates did not fit keeps its true count,
and each substep searches again for it, through the table of the build and from its position at the
build, widened by the same margin: the same candidates, tested directly (slower, never a missed contact).

The rebuild flag ``rebuild[0]``, raised by ``neighbour_spread`` and cleared by ``self_contact_listed``, is read
on the device by every build launch (reach, hash, lists): a captured CUDA graph rebuilds without a readback.
"""

import warp as wp

from .hashing import SpatialHash, neighbour_loop
from .self_contact import SelfContact, particle_pair
from .triangle_contact import NearbyPass, closest_on_triangle, contacts_near, outside_grown_box, triangle_response

wp.set_module_options({"enable_backward": False})

# Relative slack on the skip test of a listed candidate (float rounding of the stored distances).
MOVED_SLACK = wp.constant(1.0e-3)
# An empty box of displacements [m]: any displacement widens it.
EMPTY_BOX = wp.constant(1.0e30)
# Partial boxes the check gathers (particle i in i % BOX_SLOTS): on CUDA a substep's first threads, which
# all find them empty, then do not queue on one address.
BOX_SLOTS = wp.constant(64)


@wp.struct
class NeighbourLists:
    """Each particle's contact candidates since the last build.

    margin: candidates are everything closer than thickness + margin at the build [m].
    trigger: rebuild once the displacements since the build spread over 2 trigger [m] (trigger <= margin / 2).
    pair_capacity, face_capacity: list slots per particle.
    pairs: particle i's candidate particles in pairs[i * pair_capacity + k], k < pair_count[i].
    pair_count: [particle_count]; above pair_capacity: the list overflowed (search again each substep).
    faces, face_count: the same for candidate triangles (indices into SelfContact.triangles).
    pair_distance, face_distance: each listed candidate's distance [m] at the build.
    x_build: positions [m] at the build, shape [particle_count] (the hash table's own copy, unsorted).
    displacement: x - x_build [m] as of this substep's check, shape [particle_count] (zero at a build).
    moved: [2]: [0] the farthest any particle has been from its build position since the build [m];
        [1] the spread as of this substep's check, min(2 moved[0], |box[1] - box[0]|) [m]: no two
        particles' displacements differ by more (the rebuild fires once it is over 2 trigger).
    box: [2 + 2 BOX_SLOTS]: [0], [1] the lowest and highest displacement [m] (per axis) as of this substep's
        check (zero at a build); then the partial boxes (low, high) the check in progress gathers
        (``neighbour_spread`` joins them into box[0:2] and empties them: +inf, -inf).
    reach: [1], the triangles' owner reach [m] at the build (owner_reach).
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
    box: wp.array(dtype=wp.vec3)
    reach: wp.array(dtype=float)
    rebuild: wp.array(dtype=int)
    builds: wp.array(dtype=int)


@wp.func
def check_particle(x: wp.array(dtype=wp.vec3), lists: NeighbourLists, i: int):
    """Record particle i's displacement since the build; raise ``moved`` to its length and widen its partial
    box to hold it (atomics only where it lies outside the values read)."""
    displacement = x[i] - lists.x_build[i]
    lists.displacement[i] = displacement
    moved_sq = wp.length_sq(displacement)
    if moved_sq > lists.moved[0] * lists.moved[0]:
        wp.atomic_max(lists.moved, 0, wp.sqrt(moved_sq))
    slot = 2 + 2 * (i % BOX_SLOTS)
    low = lists.box[slot]
    if displacement[0] < low[0] or displacement[1] < low[1] or displacement[2] < low[2]:
        wp.atomic_min(lists.box, slot, displacement)
    high = lists.box[slot + 1]
    if displacement[0] > high[0] or displacement[1] > high[1] or displacement[2] > high[2]:
        wp.atomic_max(lists.box, slot + 1, displacement)


@wp.func
def close_check(lists: NeighbourLists):
    """After every particle's check: the partial boxes joined into ``box`` (and emptied), the spread, and the
    rebuild flag raised if spread > 2 trigger (never lowered here: the lists' pass clears it)."""
    low = wp.vec3(EMPTY_BOX)
    high = wp.vec3(-EMPTY_BOX)
    for slot in range(2, 2 + 2 * BOX_SLOTS, 2):
        low = wp.min(low, lists.box[slot])
        high = wp.max(high, lists.box[slot + 1])
        lists.box[slot] = wp.vec3(EMPTY_BOX)
        lists.box[slot + 1] = wp.vec3(-EMPTY_BOX)
    lists.box[0] = low
    lists.box[1] = high
    spread = wp.min(2.0 * lists.moved[0], wp.length(high - low))
    lists.moved[1] = spread
    if spread > 2.0 * lists.trigger:
        lists.rebuild[0] = 1


@wp.kernel
def neighbour_check(
    # State in:
    x: wp.array(dtype=wp.vec3),
    # Scratch:
    lists: NeighbourLists,
):
    """``check_particle`` for particle i (one thread each); ``neighbour_spread`` follows."""
    check_particle(x, lists, wp.tid())


@wp.kernel
def neighbour_spread(
    # Scratch:
    lists: NeighbourLists,
):
    """``close_check`` (launch one thread, after ``neighbour_check``)."""
    close_check(lists)


@wp.kernel
def owner_reach(
    # Model:
    triangles: wp.array(dtype=wp.vec3i),
    owner: wp.array(dtype=int),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # In:
    threads: int,
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0 (the rebuild flag)
    # Out:
    reach: wp.array(dtype=float),  # zero it first (triangle_contact.zero_reach)
):
    """reach[0] = max over triangles of the distance [m] from its owner to its farthest corner, a hair over
    for rounding (``threads`` threads, each one atomic max, as ``triangle_contact.triangle_reach``)."""
    tid = wp.tid()
    if gate[0] == 0:
        return
    largest = float(0.0)
    for t in range(tid, triangles.shape[0], threads):
        tri = triangles[t]
        xo = x[owner[t]]
        largest = wp.max(largest, wp.max(wp.length_sq(x[tri[0]] - xo),
                                         wp.max(wp.length_sq(x[tri[1]] - xo), wp.length_sq(x[tri[2]] - xo))))
    wp.atomic_max(reach, 0, wp.sqrt(largest) * 1.0001)


@wp.struct
class OwnedTriangles:
    """The triangles each particle owns (CSR: particle k's are triangles[offsets[k]:offsets[k + 1]]),
    each triangle once; only the lists' build reads them."""

    offsets: wp.array(dtype=int)
    triangles: wp.array(dtype=int)


@wp.struct
class ListPass:
    """What one list build reads and writes, for ``neighbour_loop``'s visit."""

    contact: SelfContact
    x: wp.array(dtype=wp.vec3)
    radius: float  # thickness + margin + owner reach: every candidate triangle has its owner this close
    owned: OwnedTriangles
    lists: NeighbourLists


@wp.func
def list_candidates(args: ListPass, i: int, j: int):
    """Append j (if closer than h + margin) and the triangles j owns closer than h + margin to i's lists
    (each triangle has one owner: it is seen once); the true counts go on past the capacity."""
    if j == i:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0
    contact = args.contact
    lists = args.lists
    within = contact.thickness + lists.margin
    exclusion_sq = contact.exclusion * contact.exclusion
    xi = args.x[i]
    rest_i = contact.rest[i]
    if wp.length_sq(rest_i - contact.rest[j]) < exclusion_sq:
        return wp.vec3(0.0), wp.vec3(0.0), 0.0  # nor any triangle at j: one corner is excluded, so is it
    pair_sq = wp.length_sq(args.x[j] - xi)
    if pair_sq < within * within:
        k = lists.pair_count[i]
        if k < lists.pair_capacity:
            lists.pairs[i * lists.pair_capacity + k] = j
            lists.pair_distance[i * lists.pair_capacity + k] = wp.sqrt(pair_sq)
        lists.pair_count[i] = k + 1
    for c in range(args.owned.offsets[j], args.owned.offsets[j + 1]):
        face = args.owned.triangles[c]
        tri = contact.triangles[face]
        if tri[0] != i and tri[1] != i and tri[2] != i:
            xa = args.x[tri[0]]
            xb = args.x[tri[1]]
            xc = args.x[tri[2]]
            if not outside_grown_box(xi, xa, xb, xc, within):
                near = wp.min(wp.length_sq(rest_i - contact.rest[tri[0]]),
                              wp.min(wp.length_sq(rest_i - contact.rest[tri[1]]),
                                     wp.length_sq(rest_i - contact.rest[tri[2]])))
                if near >= exclusion_sq:  # before the closest point: cheaper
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
    owned: OwnedTriangles,
    # State in:
    x: wp.array(dtype=wp.vec3),  # the positions the table was just built over
    # In:
    table: SpatialHash,
    reach: wp.array(dtype=float),  # [1], owner_reach's at these positions (0 without triangles)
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
        lists.moved[1] = 0.0
        lists.box[0] = wp.vec3(0.0)
        lists.box[1] = wp.vec3(0.0)
    lists.x_build[i] = x[i]
    lists.displacement[i] = wp.vec3(0.0)
    lists.pair_count[i] = 0
    lists.face_count[i] = 0
    args = ListPass()
    args.contact = contact
    args.x = x
    args.radius = contact.thickness + lists.margin + reach[0]
    args.owned = owned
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
        args = NearbyPass(contact=contact, inv_mass=inv_mass, x=x, x_search=lists.x_build, v=v, dt=dt,
                          radius=contact.thickness + lists.margin + lists.reach[0], dx=dx, dv=dv, count=count)
        sum_dx, sum_dv, touching = contacts_near(table, lists.x_build[i], args.radius, i, args)
    else:
        # A distance from i to a particle or a point of a triangle has changed by at most |d_i - d|, d in the
        # box (module docstring): at most |d_i| + moved, and at most the distance from d_i to the box's
        # farthest corner (near zero for a cloth moving as a whole). The slack covers float rounding.
        moved_i = lists.displacement[i]  # xi - x_build[i]
        corner = wp.max(moved_i - lists.box[0], lists.box[1] - moved_i)
        bound = wp.min(wp.length(moved_i) + lists.moved[0], wp.length(corner)) * (1.0 + MOVED_SLACK)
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
                # Its distance has changed by at most a corner's displacement relative to i's: cloth moving together
                # (a creeping fold) keeps far candidates out; the check wrote them: three reads, not six.
                near = gap <= 0.0
                if not near:
                    relative = wp.max(wp.length_sq(lists.displacement[tri[0]] - moved_i),
                                      wp.max(wp.length_sq(lists.displacement[tri[1]] - moved_i),
                                             wp.length_sq(lists.displacement[tri[2]] - moved_i)))
                    near = gap * gap < relative * (1.0 + MOVED_SLACK)
                if near:  # no box test first: it all but never rejects a face that got this far
                    a, b, c = triangle_response(contact, inv_mass, v, dt, i, tri, xi, x[tri[0]], x[tri[1]], x[tri[2]],
                                                dx, dv, count)
                    sum_dx += a
                    sum_dv += b
                    touching += c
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
