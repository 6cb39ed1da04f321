"""Comparison: how far a simulated frame is from an observation (silhouette, depth image or point cloud).

The paper's dissimilarity (100 (1 - IoU) of two silhouettes, in percent), Chamfer distances
(nearest points found by a Warp kernel) and ``compare``, which picks the metrics an observation
allows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from ..errors import ConfigurationError
from ..kernels import camera as camera_kernels
from .camera import Camera, point_cloud
from .images import read_png
from .rendering import _frame_mesh, render_depth

__all__ = ["chamfer", "compare", "dissimilarity"]


def _is_point_cloud(observed: np.ndarray) -> bool:
    """Whether an observation is points (n, 3) [m] rather than an image."""
    return observed.ndim == 2 and observed.shape[1] == 3 and observed.dtype != bool


def dissimilarity(silhouette_a, silhouette_b) -> float:
    """The paper's dissimilarity, as we define it: 100 (1 - IoU) of two silhouettes, in percent.

    0 for identical silhouettes, 100 for disjoint ones (and 0 when both are empty).
    """
    a, b = np.asarray(silhouette_a, dtype=bool), np.asarray(silhouette_b, dtype=bool)
    if a.shape != b.shape:
        raise ConfigurationError(f"silhouettes differ in size: {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 0.0
    return float(100.0 * (1.0 - np.logical_and(a, b).sum() / union))


def chamfer(points_a, points_b, *, one_sided: bool = False, device=None) -> float:
    """Chamfer distance [m]: mean nearest distance from a to b plus from b to a, averaged (or a to b only).

    ``one_sided=True`` is the form for a partial view: every observed point (a) should lie on the
    simulated cloth (b), not the other way round.
    """
    forward, backward = _nearest_means(points_a, points_b, both=not one_sided, device=device)
    return forward if one_sided else 0.5 * (forward + backward)


def _nearest_means(points_a, points_b, *, both: bool, device=None) -> tuple:
    """Mean nearest distance [m] from a to b, and (if ``both``) from b to a, else None."""
    a = np.asarray(points_a, dtype=np.float32).reshape(-1, 3)
    b = np.asarray(points_b, dtype=np.float32).reshape(-1, 3)
    if not len(a) or not len(b):
        raise ConfigurationError("chamfer needs two non-empty point clouds")
    device = wp.get_device(device)

    def mean_nearest(p, q):
        out = wp.zeros(len(p), dtype=float, device=device)
        wp.launch(camera_kernels.nearest_distances, dim=len(p),
                  inputs=[wp.array(p, dtype=wp.vec3, device=device), wp.array(q, dtype=wp.vec3, device=device)],
                  outputs=[out], device=device)
        return float(out.numpy().mean())

    return mean_nearest(a, b), mean_nearest(b, a) if both else None


def compare(frame, observed, *, camera: Camera | None = None, include_robot: bool = False) -> dict:
    """Compare a simulated frame with an observation: a silhouette (bool image or PNG), a depth image, or points.

    ``frame``: a Simulator or ``(positions, faces)``. Silhouettes and depth images need the
    ``camera`` that saw them. Returns ``{"dissimilarity_percent": ...}`` for a silhouette; for a
    depth image also ``depth_rmse_m`` over pixels both see and ``chamfer_one_sided_m`` (observed
    points to the simulated cloth); for a point cloud ``chamfer_m`` and ``chamfer_one_sided_m``.
    """
    if isinstance(observed, (str, Path)):
        observed = read_png(observed)
    observed = np.asarray(observed)
    if _is_point_cloud(observed):
        vertices, _ = _frame_mesh(frame, include_robot=False)
        forward, backward = _nearest_means(observed, vertices, both=True)  # each direction once
        return {"chamfer_m": 0.5 * (forward + backward), "chamfer_one_sided_m": forward}
    if camera is None:
        raise ConfigurationError("comparing with an image needs the camera that took it: pass camera=")
    if observed.shape != (camera.height, camera.width):
        raise ConfigurationError(f"the observed image is {observed.shape}, the camera {camera.height} x {camera.width}")
    simulated = render_depth(frame, camera, include_robot=include_robot)
    if observed.dtype == bool:
        return {"dissimilarity_percent": dissimilarity(simulated > 0, observed)}
    both = (simulated > 0) & (observed > 0)
    out = {"dissimilarity_percent": dissimilarity(simulated > 0, observed > 0),
           "depth_rmse_m": float(np.sqrt(np.mean((simulated[both] - observed[both]) ** 2))) if both.any() else None}
    if (observed > 0).any() and (simulated > 0).any():
        out["chamfer_one_sided_m"] = chamfer(point_cloud(observed, camera), point_cloud(simulated, camera),
                                             one_sided=True)
    return out
