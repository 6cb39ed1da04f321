"""The spatial hash that the self-contact passes search, its builds and its one query loop.

Particles are binned into cubic cells of a chosen width; each (cell, world) is hashed into a
power-of-two table of slots and the particles are sorted by slot (ascending index within one), so
a slot's particles are ``ids[slot_start[slot]:slot_end[slot]]``. A query visits every cell that
its box overlaps and keeps only the entries whose cell and world are its own, so a hash collision
costs a comparison, never a wrong or a repeated candidate. The hash mixes the three cell
coordinates, so a sheet lying in an axis plane spreads over the whole table (a modulo grid folds
it onto a slice).

Every build reads a gate (an int array of one): it rebuilds only where gate[0] != 0, so the
neighbour lists (neighbours.py) rebuild the table inside a recorded plan or captured graph only
when a particle has moved far enough; an always-open gate rebuilds every time.

Two builds give the same table: on the CPU one serial counting sort (``build_spatial_hash_serial``:
Warp's ``HashGrid.build`` spends ~140 us per build in a 65536-bucket radix sort whatever the
count, half a 30 x 30 cloth's bare step); on CUDA keys (``hash_particles``), a stable radix sort
and ``find_slot_ranges``.
"""

from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class SpatialHash:
    """The table a query reads (built each substep by the kernels below).

    inv_cell: 1 / cell width [m^-1].
    mask: slots - 1 (the slot count is a power of two).
    world_particles: particles per world; a query meets only its own world's particles.
    slot_start, slot_end: each slot's range of ``ids``, shape [slots].
    ids: particle indices sorted by slot, ascending within a slot, shape [particle_count].
    cells: the cell of ``ids[k]``, shape [particle_count], vec3i.
    points: the position [m] of ``ids[k]`` when the table was built, shape [particle_count].
    """

    inv_cell: float
    mask: int
    world_particles: int
    slot_start: wp.array(dtype=int)
    slot_end: wp.array(dtype=int)
    ids: wp.array(dtype=int)
    cells: wp.array(dtype=wp.vec3i)
    points: wp.array(dtype=wp.vec3)


# A query visits at most this many cells a side. Cells are sized to the query radius at rest, so only a
# triangle stretched ~40-fold (a diverged run) reaches that far; the divergence check then stops the run.
MAX_QUERY_CELLS = wp.constant(32)


@wp.func
def cell_of(inv_cell: float, p: wp.vec3):
    """The integer coordinates of the cell holding p."""
    return wp.vec3i(int(wp.floor(p[0] * inv_cell)), int(wp.floor(p[1] * inv_cell)), int(wp.floor(p[2] * inv_cell)))


# The world's hash constant: above int32's range, so a typed constant (a uint32(...) literal is emitted as an int32 and
# converted, which clang warns about on every CPU build; the bits are the same).
WORLD_PRIME = wp.constant(wp.uint32(2654435761))


@wp.func
def slot_of(cell: wp.vec3i, world: int, mask: int):
    """The table slot of (cell, world): the coordinates times large odd constants, xor-ed (Teschner et al. 2003)."""
    h = (wp.uint32(cell[0]) * wp.uint32(73856093)) ^ (wp.uint32(cell[1]) * wp.uint32(19349663))
    h = h ^ (wp.uint32(cell[2]) * wp.uint32(83492791)) ^ (wp.uint32(world) * WORLD_PRIME)
    return int(h & wp.uint32(mask))


def neighbour_loop(visit):
    """The one query loop: a wp.func ``loop(table, p, radius, i, args)`` that calls
    ``visit(args, i, j)`` once for every particle j of particle i's world closer than ``radius`` to p
    (j = i included), and returns the sums of what visit returns, a (vec3, vec3, float) triple.

    ``args`` is any struct that ``visit`` reads (and whose arrays it may write). Each visit gets
    its own loop (``wp.static``): there is no function pointer to pay for at run time. Distances
    are tested on the table's sorted copy of the positions, so a rejected candidate costs one
    contiguous read; the table must have been built over the positions the visits read.
    """

    @wp.func
    def loop(table: SpatialHash, p: wp.vec3, radius: float, i: int, args: Any):
        world = i / table.world_particles
        base = world * table.world_particles
        radius_sq = radius * radius
        pad = wp.vec3(radius * 1.00001)  # a hair over, so rounding never drops a cell a candidate lies in
        lower = cell_of(table.inv_cell, p - pad)
        upper = cell_of(table.inv_cell, p + pad)
        # At most MAX_QUERY_CELLS a side: a diverged state (an infinite reach) must not spin forever.
        span = wp.vec3i(MAX_QUERY_CELLS - 1)
        upper = wp.vec3i(wp.min(upper[0], lower[0] + span[0]), wp.min(upper[1], lower[1] + span[1]),
                         wp.min(upper[2], lower[2] + span[2]))
        sum_a = wp.vec3(0.0)
        sum_b = wp.vec3(0.0)
        sum_c = float(0.0)
        for cz in range(lower[2], upper[2] + 1):
            for cy in range(lower[1], upper[1] + 1):
                for cx in range(lower[0], upper[0] + 1):
                    cell = wp.vec3i(cx, cy, cz)
                    slot = slot_of(cell, world, table.mask)
                    for k in range(table.slot_start[slot], table.slot_end[slot]):
                        if wp.length_sq(table.points[k] - p) < radius_sq:
                            j = table.ids[k]
                            # a slot may hold other cells and worlds: keep only this cell's, of i's world
                            if table.cells[k] == cell and j >= base and j < base + table.world_particles:
                                a, b, c = wp.static(visit)(args, i, j)
                                sum_a += a
                                sum_b += b
                                sum_c += c
        return sum_a, sum_b, sum_c

    return loop


@wp.kernel
def build_spatial_hash_serial(
    # In:
    x: wp.array(dtype=wp.vec3),
    inv_cell: float,
    mask: int,
    world_particles: int,
    gate: wp.array(dtype=int),  # [1]: build only if gate[0] != 0 (the neighbour lists' rebuild flag)
    # Scratch:
    keys: wp.array(dtype=int),
    # Out:
    slot_start: wp.array(dtype=int),
    slot_end: wp.array(dtype=int),
    ids: wp.array(dtype=int),
    cells: wp.array(dtype=wp.vec3i),
    points: wp.array(dtype=wp.vec3),
):
    """The whole table in one thread: a counting sort of the particles by slot (launch dim 1; for the CPU)."""
    if gate[0] == 0:
        return
    n = x.shape[0]
    for s in range(mask + 1):
        slot_end[s] = 0
    for i in range(n):
        slot = slot_of(cell_of(inv_cell, x[i]), i / world_particles, mask)
        keys[i] = slot
        slot_end[slot] = slot_end[slot] + 1
    running = int(0)
    for s in range(mask + 1):
        slot_start[s] = running
        running += slot_end[s]
        slot_end[s] = slot_start[s]  # now the slot's fill cursor
    for i in range(n):
        slot = keys[i]
        k = slot_end[slot]
        ids[k] = i
        cells[k] = cell_of(inv_cell, x[i])
        points[k] = x[i]
        slot_end[slot] = k + 1


@wp.kernel
def hash_particles(
    # In:
    x: wp.array(dtype=wp.vec3),
    inv_cell: float,
    mask: int,
    world_particles: int,
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0; else the sort gets the sorted keys back, unchanged
    # Out:
    keys: wp.array(dtype=int),
    ids: wp.array(dtype=int),
):
    """Each particle's slot and index, to be sorted by slot (the parallel build's first step)."""
    i = wp.tid()
    if gate[0] == 0:
        return
    keys[i] = slot_of(cell_of(inv_cell, x[i]), i / world_particles, mask)
    ids[i] = i


@wp.kernel
def find_slot_ranges(
    # In:
    x: wp.array(dtype=wp.vec3),
    keys: wp.array(dtype=int),
    ids: wp.array(dtype=int),
    inv_cell: float,
    count: int,
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0
    # Out:
    slot_start: wp.array(dtype=int),
    slot_end: wp.array(dtype=int),
    cells: wp.array(dtype=wp.vec3i),
    points: wp.array(dtype=wp.vec3),
):
    """Each slot's range in the sorted ``keys`` (clear_slots first), each sorted entry's cell and position."""
    k = wp.tid()
    if gate[0] == 0:
        return
    slot = keys[k]
    if k == 0 or keys[k - 1] != slot:
        slot_start[slot] = k
    if k == count - 1 or keys[k + 1] != slot:
        slot_end[slot] = k + 1
    point = x[ids[k]]
    cells[k] = cell_of(inv_cell, point)
    points[k] = point


@wp.kernel
def clear_slots(
    # In:
    gate: wp.array(dtype=int),  # [1]: only if gate[0] != 0
    # Out:
    slot_start: wp.array(dtype=int),
    slot_end: wp.array(dtype=int),
):
    """Empty every slot before the parallel build (launch one thread a slot)."""
    s = wp.tid()
    if gate[0] == 0:
        return
    slot_start[s] = 0
    slot_end[s] = 0


@wp.struct
class PairList:
    """What listing the hashed pairs reads and writes (see ``list_hashed_pairs``)."""

    capacity: int
    pairs: wp.array(dtype=wp.vec2i)
    count: wp.array(dtype=int)


@wp.func
def list_pair(args: PairList, i: int, j: int):
    """Write (i, j) if i < j (the loop keeps only those closer than the radius), up to the capacity."""
    if j > i:
        slot = wp.atomic_add(args.count, 0, 1)
        if slot < args.capacity:
            args.pairs[slot] = wp.vec2i(i, j)
    return wp.vec3(0.0), wp.vec3(0.0), 0.0


list_pairs_near = neighbour_loop(list_pair)


@wp.kernel
def list_hashed_pairs(
    # In:
    table: SpatialHash,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    capacity: int,
    # Out:
    pairs: wp.array(dtype=wp.vec2i),
    count: wp.array(dtype=int),
):
    """Every pair i < j closer than ``radius`` found through the table, up to ``capacity`` written."""
    i = wp.tid()
    args = PairList()
    args.capacity = capacity
    args.pairs = pairs
    args.count = count
    list_pairs_near(table, x[i], radius, i, args)
