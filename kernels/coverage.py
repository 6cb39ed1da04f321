"""The cloth's area seen from above, for every world at once: SoftGym's covered area and the faces' union.

Two rasterisations, the same arithmetic as the numpy references (float64, in the same order, no
fused multiply-add: ``fuse_fp`` is off for this module), so the counts are the same cell for cell:

- ``warp_cloth.envs.rewards.covered_area`` (SoftGym's ``_get_current_covered_area``): the particles'
  bounding box cut into GRID x GRID cells, each particle marking the block of cells within its radius
  (flat index ``GRID i + j`` clipped to the grid, as SoftGym's);
- ``warp_cloth.tasks.coverage``: grid points ``cell`` apart from the box's low corner (numpy's
  ``arange``, element for element), a point covered when it is inside (or on the edge of) a face.

Four launches for all worlds, none per world: ``world_bounds`` (each world's box), ``mark_cells`` (one
thread per particle and per triangle), ``count_cells`` (one thread per chunk of a world's cells, each
cell cleared as it is counted) and ``finish_scores`` (the areas; every scratch array reset for the
next call). A world whose box is not finite or degenerate, or whose point grid exceeds ``capacity``,
is flagged in ``valid`` and not rasterised: the caller scores it with the numpy function.
"""

import warp as wp

from .launch import launch

wp.set_module_options({"enable_backward": False, "fuse_fp": False})

__all__ = ["GRID", "count_cells", "finish_scores", "mark_cells", "score_worlds_launch", "world_bounds"]

GRID = 100  # SoftGym's grid: GRID x GRID cells over the bounding box
CHUNK = 256  # cells a count_cells thread sums
MAX_SOFTGYM_BLOCK = 1.0e6  # particle radius / cell side beyond which a world is left to the numpy path


@wp.func
def softgym_span(low: wp.vec2d, high: wp.vec2d) -> wp.vec2d:
    """The side [m] of a SoftGym cell on each axis: (high - low) / GRID."""
    return wp.vec2d((high[0] - low[0]) / wp.float64(GRID), (high[1] - low[1]) / wp.float64(GRID))


@wp.func
def softgym_valid(span: wp.vec2d, radius: wp.float64) -> bool:
    return span[0] > wp.float64(0.0) and span[1] > wp.float64(0.0) and radius / span[0] < wp.float64(
        MAX_SOFTGYM_BLOCK) and radius / span[1] < wp.float64(MAX_SOFTGYM_BLOCK)


@wp.func
def point_count(low: wp.float64, high: wp.float64, cell: wp.float64) -> wp.float64:
    """len(np.arange(low, high + cell, cell)), as a float (it may be too large for an int)."""
    return wp.ceil(((high + cell) - low) / cell)


@wp.func
def point_at(low: wp.float64, cell: wp.float64, index: int) -> wp.float64:
    """np.arange(low, high + cell, cell)[index] + 0.5 cell: numpy fills it as low, low + cell, then
    low + i ((low + cell) - low)."""
    value = low
    if index == 1:
        value = low + cell
    elif index > 1:
        value = low + wp.float64(index) * ((low + cell) - low)
    return value + wp.float64(0.5) * cell


@wp.func
def first_at_least(low: wp.float64, cell: wp.float64, count: int, value: wp.float64, inclusive: int) -> int:
    """np.searchsorted over the points: the number of points < value ("left", inclusive 0) or <= value
    ("right", inclusive 1)."""
    lo = int(0)
    hi = count
    while lo < hi:
        mid = (lo + hi) // 2
        p = point_at(low, cell, mid)
        below = p < value
        if inclusive == 1:
            below = p <= value
        if below:
            lo = mid + 1
        else:
            hi = mid
    return lo


@wp.func
def cross2(u: wp.vec2d, v: wp.vec2d) -> wp.float64:
    return u[0] * v[1] - u[1] * v[0]


@wp.func
def grid_shape(low: wp.vec2d, high: wp.vec2d, cell: wp.float64, capacity: int) -> wp.vec2i:
    """(columns, rows) of a world's point grid, or (0, 0) when it has more than ``capacity`` points."""
    nx = point_count(low[0], high[0], cell)
    ny = point_count(low[1], high[1], cell)
    shape = wp.vec2i(0, 0)
    if nx * ny <= wp.float64(capacity):
        shape = wp.vec2i(int(nx), int(ny))
    return shape


@wp.func
def world_box(low: wp.array2d(dtype=float), high: wp.array2d(dtype=float), world: int):
    """World w's horizontal box (low corner, high corner) [m] as float64, from ``world_bounds``' sums."""
    return (wp.vec2d(wp.float64(low[world, 0]), wp.float64(low[world, 1])),
            wp.vec2d(wp.float64(high[world, 0]), wp.float64(high[world, 1])))


@wp.func
def count_and_clear(cells: wp.array2d(dtype=wp.uint8), world: int, start: int, stop: int) -> int:
    """How many of world w's cells start .. stop - 1 are marked; each is cleared as it is counted."""
    total = int(0)
    for c in range(start, stop):
        if cells[world, c] != wp.uint8(0):
            total += 1
            cells[world, c] = wp.uint8(0)
    return total


@wp.kernel
def world_bounds(
    # In:
    positions: wp.array(dtype=wp.vec3),
    particles: int,
    # Scratch:
    low: wp.array2d(dtype=float),
    high: wp.array2d(dtype=float),
    bad: wp.array(dtype=wp.int32),
):
    """low/high[w] (W, 2): each world's horizontal box (they start at +inf / -inf); bad[w] = 1 where a
    particle is not finite. One thread per particle of every world (W n)."""
    tid = wp.tid()
    world = tid // particles
    x = positions[tid]
    if not (wp.isfinite(x[0]) and wp.isfinite(x[1]) and wp.isfinite(x[2])):
        bad[world] = 1
    wp.atomic_min(low, world, 0, x[0])
    wp.atomic_min(low, world, 1, x[1])
    wp.atomic_max(high, world, 0, x[0])
    wp.atomic_max(high, world, 1, x[1])


@wp.kernel
def mark_cells(
    # In:
    positions: wp.array(dtype=wp.vec3),
    particles: int,
    triangles: wp.array2d(dtype=wp.int32),
    radius: wp.array(dtype=wp.float64),
    cell: wp.array(dtype=wp.float64),
    capacity: int,
    softgym: int,
    low: wp.array2d(dtype=float),
    high: wp.array2d(dtype=float),
    bad: wp.array(dtype=wp.int32),
    # Scratch:
    softgym_cells: wp.array2d(dtype=wp.uint8),
    face_cells: wp.array2d(dtype=wp.uint8),
):
    """Thread (w, k): k < n marks particle k's SoftGym block (when ``softgym``); k >= n marks the points
    inside world w's triangle k - n (``triangles`` (W, T, 3) world-local, flattened to (W T, 3))."""
    world, k = wp.tid()
    if bad[world] != 0:
        return
    lo, hi = world_box(low, high, world)
    if k < particles:
        span = softgym_span(lo, hi)
        r = radius[world]
        if softgym == 0 or not softgym_valid(span, r):
            return
        x = positions[world * particles + k]
        offset = wp.vec2d(wp.float64(x[0]) - lo[0], wp.float64(x[1]) - lo[1])
        i0 = wp.max(int(wp.rint((offset[0] - r) / span[0])), 0)
        j0 = wp.max(int(wp.rint((offset[1] - r) / span[1])), 0)
        across = wp.max(wp.min(int(wp.rint((offset[0] + r) / span[0])), GRID) - i0, 1)
        down = wp.max(wp.min(int(wp.rint((offset[1] + r) / span[1])), GRID) - j0, 1)
        for step_i in range(across):
            for step_j in range(down):
                flat = wp.clamp((i0 + step_i) * GRID + j0 + step_j, 0, GRID * GRID - 1)
                softgym_cells[world, flat] = wp.uint8(1)
        return
    h = cell[world]
    shape = grid_shape(lo, hi, h, capacity)
    if shape[0] == 0:
        return
    t = world * (triangles.shape[0] // radius.shape[0]) + k - particles
    base = world * particles
    pa = positions[base + triangles[t, 0]]
    pb = positions[base + triangles[t, 1]]
    pc = positions[base + triangles[t, 2]]
    a = wp.vec2d(wp.float64(pa[0]), wp.float64(pa[1]))
    b = wp.vec2d(wp.float64(pb[0]), wp.float64(pb[1]))
    c = wp.vec2d(wp.float64(pc[0]), wp.float64(pc[1]))
    i0 = first_at_least(lo[0], h, shape[0], wp.min(wp.min(a[0], b[0]), c[0]), 0)
    i1 = first_at_least(lo[0], h, shape[0], wp.max(wp.max(a[0], b[0]), c[0]), 1)
    j0 = first_at_least(lo[1], h, shape[1], wp.min(wp.min(a[1], b[1]), c[1]), 0)
    j1 = first_at_least(lo[1], h, shape[1], wp.max(wp.max(a[1], b[1]), c[1]), 1)
    zero = wp.float64(0.0)
    for j in range(j0, j1):
        y = point_at(lo[1], h, j)
        for i in range(i0, i1):
            p = wp.vec2d(point_at(lo[0], h, i), y)
            d1 = cross2(b - a, p - a)
            d2 = cross2(c - b, p - b)
            d3 = cross2(a - c, p - c)
            if (d1 >= zero and d2 >= zero and d3 >= zero) or (d1 <= zero and d2 <= zero and d3 <= zero):
                face_cells[world, j * shape[0] + i] = wp.uint8(1)


@wp.kernel
def count_cells(
    # In:
    cell: wp.array(dtype=wp.float64),
    capacity: int,
    low: wp.array2d(dtype=float),
    high: wp.array2d(dtype=float),
    # Scratch:
    softgym_cells: wp.array2d(dtype=wp.uint8),
    face_cells: wp.array2d(dtype=wp.uint8),
    counts: wp.array2d(dtype=wp.int32),
):
    """counts[w] += (SoftGym cells, face points) marked in thread (w, k)'s chunk of CHUNK cells, each
    cleared as it is counted: chunks first of the point grid (capacity), then of the SoftGym grid."""
    world, k = wp.tid()
    face_chunks = (capacity + CHUNK - 1) // CHUNK
    if k < face_chunks:
        lo, hi = world_box(low, high, world)
        shape = grid_shape(lo, hi, cell[world], capacity)
        start = k * CHUNK
        total = count_and_clear(face_cells, world, start, wp.min(start + CHUNK, shape[0] * shape[1]))
        if total > 0:
            wp.atomic_add(counts, world, 1, total)
    else:
        start = (k - face_chunks) * CHUNK  # softgym_cells is (W, 1) when unused
        total = count_and_clear(softgym_cells, world, start, wp.min(start + CHUNK, softgym_cells.shape[1]))
        if total > 0:
            wp.atomic_add(counts, world, 0, total)


@wp.kernel
def finish_scores(
    # In:
    radius: wp.array(dtype=wp.float64),
    cell: wp.array(dtype=wp.float64),
    capacity: int,
    softgym: int,
    # Scratch:
    low: wp.array2d(dtype=float),
    high: wp.array2d(dtype=float),
    bad: wp.array(dtype=wp.int32),
    counts: wp.array2d(dtype=wp.int32),
    # Out:
    areas: wp.array2d(dtype=wp.float64),
    valid: wp.array2d(dtype=wp.int32),
):
    """areas[w] = (SoftGym covered area, faces' coverage) [m^2], valid[w] = whether each was rasterised
    (0: score that world on the host); then the box, flag and counts are reset for the next call."""
    world = wp.tid()
    lo, hi = world_box(low, high, world)
    span = softgym_span(lo, hi)
    h = cell[world]
    ok = bad[world] == 0
    softgym_ok = ok and softgym != 0 and softgym_valid(span, radius[world])
    faces_ok = ok and grid_shape(lo, hi, h, capacity)[0] > 0
    areas[world, 0] = wp.where(softgym_ok, wp.float64(counts[world, 0]) * span[0] * span[1], wp.float64(0.0))
    areas[world, 1] = wp.where(faces_ok, wp.float64(counts[world, 1]) * h * h, wp.float64(0.0))
    valid[world, 0] = wp.where(softgym_ok, 1, 0)
    valid[world, 1] = wp.where(faces_ok, 1, 0)
    low[world, 0] = wp.inf
    low[world, 1] = wp.inf
    high[world, 0] = -wp.inf
    high[world, 1] = -wp.inf
    bad[world] = 0
    counts[world, 0] = 0
    counts[world, 1] = 0


def score_worlds_launch(positions, particles: int, triangles, radius, cell, capacity: int, softgym: bool,
                        low, high, bad, softgym_cells, face_cells, counts, areas, valid):
    """The four launches for W = ``radius.shape[0]`` worlds of ``particles`` each (the scratch arrays
    as ``finish_scores`` leaves them: boxes at +-inf, flags, counts and cells at 0)."""
    worlds = radius.shape[0]
    device = positions.device
    per_world = triangles.shape[0] // worlds
    flag = int(bool(softgym))
    launch(world_bounds, worlds * particles, [positions, particles], [low, high, bad], device)
    launch(mark_cells, (worlds, particles + per_world),
           [positions, particles, triangles, radius, cell, capacity, flag, low, high, bad],
           [softgym_cells, face_cells], device)
    chunks = (capacity + CHUNK - 1) // CHUNK + (GRID * GRID + CHUNK - 1) // CHUNK
    launch(count_cells, (worlds, chunks), [cell, capacity, low, high], [softgym_cells, face_cells, counts], device)
    launch(finish_scores, worlds, [radius, cell, capacity, flag], [low, high, bad, counts, areas, valid], device)
