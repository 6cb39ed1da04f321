"""SoftGym's cloth measures, on our z-up positions: covered area, fold distance, distance to a flat target.

SoftGym (Lin et al. 2020, github.com/Xingyu-Lin/softgym) is y-up; its horizontal plane (x, z) is our
(x, y). Each function says which SoftGym function it follows; the code is ours.
"""

from __future__ import annotations

import numpy as np

__all__ = ["covered_area", "drop_distance", "flat_measures", "fold_groups", "fold_measures", "fold_measures_worlds",
           "normalized_performance"]

GRID = 100  # SoftGym's rasterisation: 100 x 100 cells over the cloth's bounding box
_FLAT = {}  # (id, rest shape digest, radius) -> (cloth, covered_area, coverage) of cloths laid flat lately
_FLAT_KEPT = 4096  # cloths remembered (an env of W worlds with per-episode sizes makes W new cloths a reset)


def flat_measures(cloth, particle_radius: float) -> tuple:
    """(SoftGym's covered area, ``wc.tasks.coverage``) [m^2] of ``cloth`` laid flat at its rest positions.

    The same numbers as calling the two functions, remembered per cloth: a ClothFlatten reset asks
    them for every world (25-40 ms each for a 40 x 40 towel) and they depend only on the cloth. The
    key holds the rest positions' and faces' digest, so a cloth whose positions were changed is
    measured again."""
    import hashlib

    from ..tasks import coverage

    flat = cloth.positions.astype(np.float64)
    faces = b"" if cloth.faces is None else np.ascontiguousarray(cloth.faces).tobytes()
    key = (id(cloth), hashlib.blake2b(flat.tobytes() + faces, digest_size=16).digest(), float(particle_radius))
    kept = _FLAT.get(key)
    if kept is None or kept[0] is not cloth:
        if len(_FLAT) >= _FLAT_KEPT:
            _FLAT.clear()
        kept = _FLAT[key] = (cloth, covered_area(flat, particle_radius), coverage(cloth, flat))
    return kept[1], kept[2]


def covered_area(positions, particle_radius: float) -> float:
    """Area [m^2] the cloth covers seen from above, as SoftGym's ``ClothFlattenEnv._get_current_covered_area``.

    ``positions``: (n, 3) [m]. The bounding box of the particles' horizontal positions is cut into
    100 x 100 cells; each particle marks the cells from ``round((offset - r) / span)`` up to (not
    including) ``round((offset + r) / span)`` on each axis (at least its first one, and the flat
    index ``100 i + j`` clipped to the grid, as SoftGym's ``vectorized_range`` and ``np.clip`` do);
    the area is the marked cells times a cell's area. ``particle_radius`` r [m] is SoftGym's
    ``cloth_particle_radius``, the lattice spacing.
    """
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)[:, :2]
    low = x.min(axis=0)
    span = (x.max(axis=0) - low) / GRID
    span = np.where(span > 0.0, span, np.finfo(np.float64).tiny)  # a degenerate box covers no area
    offset = x - low
    start = np.maximum(np.round((offset - particle_radius) / span).astype(np.int64), 0)
    stop = np.minimum(np.round((offset + particle_radius) / span).astype(np.int64), GRID)
    count = np.maximum(stop - start, 1)  # an empty range still marks its first cell
    grid = np.zeros(GRID * GRID, dtype=bool)
    width = int(count.max())
    steps = np.arange(width)
    for axis_i in range(width):  # cells along x: mark every (i, j) of the particle's block
        i = start[:, 0] + axis_i
        keep = axis_i < count[:, 0]
        j = start[keep, 1][:, None] + steps[None, :]
        valid = steps[None, :] < count[keep, 1][:, None]
        flat = (i[keep][:, None] * GRID + j)[valid]
        grid[np.clip(flat, 0, GRID * GRID - 1)] = True
    return float(grid.sum() * span[0] * span[1])


def fold_groups(nx: int, ny: int) -> tuple:
    """SoftGym's ``ClothFoldEnv._reset`` halves of an nx x ny lattice (particle (i, j) = j nx + i).

    Group a: the columns i < nx // 2; group b: their mirrors (column nx - 1 - i), row by row.
    Returns two index arrays of one length.
    """
    grid = np.arange(nx * ny).reshape(ny, nx)
    half = nx // 2
    return grid[:, :half].reshape(-1), np.flip(grid, axis=1)[:, :half].reshape(-1)


def fold_measures(positions, start_positions, groups) -> dict:
    """SoftGym's ``ClothFoldEnv._get_info``: the mean distance [m] between the halves, how far group b has
    moved from its start [m], and ``performance = -group_distance - 1.2 fixation_distance``."""
    x = np.asarray(positions, dtype=np.float64)
    start = np.asarray(start_positions, dtype=np.float64)
    a, b = groups
    group = float(np.mean(np.linalg.norm(x[a] - x[b], axis=1)))
    fixation = float(np.mean(np.linalg.norm(x[b] - start[b], axis=1)))
    return {"group_distance": group, "fixation_distance": fixation, "performance": -group - 1.2 * fixation}


def fold_measures_worlds(positions, start_positions, groups) -> dict:
    """``fold_measures`` of W worlds at once: ``positions``, ``start_positions`` (W, n, 3) [m], one ``groups``.
    Returns each measure as (W,) float64, world w's equal to ``fold_measures`` of world w bitwise (each
    row is reduced from contiguous memory, as numpy reduces one world's)."""
    x = np.asarray(positions, dtype=np.float64)
    start = np.asarray(start_positions, dtype=np.float64)
    a, b = groups
    group = np.mean(np.ascontiguousarray(np.linalg.norm(x[:, a] - x[:, b], axis=2)), axis=1)
    fixation = np.mean(np.ascontiguousarray(np.linalg.norm(x[:, b] - start[:, b], axis=2)), axis=1)
    return {"group_distance": group, "fixation_distance": fixation, "performance": -group - 1.2 * fixation}


def drop_distance(positions, target_positions) -> float:
    """SoftGym's ``ClothDropEnv._get_current_dist``: mean distance [m] of the particles to their flat targets."""
    x = np.asarray(positions, dtype=np.float64)
    target = np.asarray(target_positions, dtype=np.float64)
    return float(np.mean(np.linalg.norm(x - target, axis=1)))


def normalized_performance(performance: float, initial: float, best: float) -> float:
    """SoftGym's ``normalized_performance``: (p - p_0) / (p_best - p_0); 0 at the start, 1 at the best."""
    denominator = best - initial
    return float((performance - initial) / denominator) if denominator != 0.0 else 0.0
