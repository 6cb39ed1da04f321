"""Numpy geometry of a cloth's triangles that the contact passes size themselves by (host side): edge
lengths, the reach of a point of a triangle to its corners, the triangles' owners for the neighbour lists,
and the CSR index that lists items by particle."""

import numpy as np
import warp as wp

__all__ = ["corner_reach", "csr", "device_ints", "longest_edge", "shortest_edge", "triangle_owners"]


def csr(keys: np.ndarray, n: int, device, per: int = 1) -> tuple:
    """(offsets [n + 1], items) as device arrays: key k's items are items[offsets[k]:offsets[k + 1]], item
    m being entry m // per of the entries ``keys`` names (in order: a stable sort); never empty arrays."""
    order = (np.argsort(keys, kind="stable") // per).astype(np.int32)
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(keys, minlength=n), out=offsets[1:])
    return wp.array(offsets, dtype=int, device=device), device_ints(order, device)


def device_ints(values: np.ndarray, device) -> wp.array:
    """``values`` (int32) as a device int array, one 0 if there are none (a kernel argument is never empty)."""
    return wp.array(values if len(values) else np.zeros(1, np.int32), dtype=int, device=device)


def triangle_owners(points: np.ndarray, tris: np.ndarray) -> tuple:
    """Each triangle's owner (k,) int32, the corner whose farthest other corner is nearest in ``points`` (a
    right triangle's right angle; kernels/neighbours.py lists a triangle through it), and the owner reach [m],
    the farthest a corner is from its owner (``kernels.neighbours.owner_reach`` without its rounding hair)."""
    if len(tris) == 0:
        return np.zeros(0, dtype=np.int32), 0.0
    corners = points[tris].astype(np.float64)
    farthest = np.stack([np.maximum(np.linalg.norm(corners[:, k] - corners[:, (k + 1) % 3], axis=1),
                                    np.linalg.norm(corners[:, k] - corners[:, (k + 2) % 3], axis=1))
                         for k in range(3)], axis=1)
    pick = farthest.argmin(axis=1)
    return tris[np.arange(len(tris)), pick].astype(np.int32), float(farthest[np.arange(len(tris)), pick].max())


def longest_edge(points: np.ndarray, faces: np.ndarray) -> float:
    """The longest edge [m] of the polygons ``faces`` (k, corners) over ``points`` (n, 3)."""
    corners = points[faces]
    return float(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max())


def shortest_edge(points: np.ndarray, tris: np.ndarray) -> float:
    """The shortest edge [m] of the triangles ``tris`` (k, 3) over ``points`` (n, 3)."""
    corners = points[tris]
    return float(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).min())


def corner_reach(points: np.ndarray, tris: np.ndarray) -> float:
    """The largest distance [m] from a point of a triangle (k, 3) to its nearest corner, as
    ``kernels.triangle_contact.corner_reach_sq``: circumradius if acute, half the longest edge if not."""
    if len(tris) == 0:
        return 0.0
    a, b, c = (points[tris[:, k]].astype(np.float64) for k in range(3))
    ab, bc, ca = (np.sum(e * e, axis=1) for e in (b - a, c - b, a - c))
    longest = np.maximum(ab, np.maximum(bc, ca))
    acute = ab + bc + ca - longest > longest
    area16 = 2.0 * (ab * bc + bc * ca + ca * ab) - (ab * ab + bc * bc + ca * ca)
    with np.errstate(divide="ignore", invalid="ignore"):
        circum = np.minimum(ab * bc * ca / area16, longest / 3.0)
    return float(np.sqrt(np.where(acute, circum, 0.25 * longest).max()))
