"""``fit_material(..., method="gradient")``: L-BFGS or Adam on log-parameters through the differentiable run
(``wc.diff.fit``).

Each Material field named in ``fields`` is fitted on its own (not one scale for a group, as the
grid search does). The observation is compared through the renderer's smooth surrogate: a depth
image (or a sequence at ``times``) by ``wc.diff.DepthLoss``, a silhouette by
``wc.diff.SilhouetteLoss``, points by ``wc.diff.ChamferLoss``. Several starts (scales of the
starting material) run as worlds of one batch; the best one's values are returned.

``horizons`` fits in stages of growing length (continuation in time): a long swing's depth loss
has local minima that a short one lacks (a 0.8 s swing from 2x off stalled at 4.5 mm RMS, where
its first 0.4 s leads to the basin), so each stage fits the images up to its horizon, starting
from the stage before.

``polish`` ends with Levenberg-Marquardt iterations over the whole run (``optimizer="lm"`` of
``wc.diff.fit``, warp_cloth/diff/gauss_newton.py): L-BFGS brings the fit into the basin but then
stalls in a narrow valley where the weak dampings trade against ~1 % stiffness errors (a depth
fit of all seven fields stopped at 10x the truth's loss, d_structural 42 % off); Gauss-Newton
steps on the depth residuals cross it (to the truth's loss, every field within 0.5 %, in three
iterations).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from .._validate import check_int, check_number, finite_points
from ..errors import ConfigurationError

__all__ = ["GRADIENT_OPTIONS", "fit_by_gradient"]

GRADIENT_OPTIONS = ("fields", "times", "starts", "iterations", "learning_rate", "optimizer", "initial_velocities",
                    "edge_softness", "depth_temperature", "horizons", "polish")
"""Keywords of ``fit_material`` that only ``method="gradient"`` takes."""

_FIELDS = ("k_structural", "k_shear", "k_bending", "d_structural", "d_shear", "d_bending", "density", "air_damping")


def _fields(fields, group: tuple) -> tuple:
    if fields is None:
        return tuple(group)
    names = [fields] if isinstance(fields, str) else list(fields) if isinstance(fields, (list, tuple)) else None
    if not names:
        raise ConfigurationError(f"fields must name Material fields to fit ({', '.join(_FIELDS)}), got {fields!r}")
    for name in names:
        if name not in _FIELDS:
            raise ConfigurationError(f"fields names {name!r}, which the gradient fit cannot fit; choose from "
                                     f"{', '.join(_FIELDS)}")
    if len(set(names)) != len(names):
        raise ConfigurationError(f"fields names a field twice: {names}")
    return tuple(names)


def _starts(starts) -> list:
    values = np.atleast_1d(np.asarray(starts, dtype=object)).reshape(-1)
    if values.size == 0:
        raise ConfigurationError("starts must hold at least one scale of the starting material (e.g. (1.0,))")
    return [check_number("starts", s, low=0.0, low_open=True) for s in values]


def _stages(horizons, times, duration: float) -> list:
    """[(horizon [s], the indices of the observations at times within it, or None for all)], the last over the
    whole duration."""
    if horizons is None:
        return [(duration, None)]
    if times is None:
        raise ConfigurationError("horizons cuts an observation sequence: pass times= (one per image) too")
    values = np.atleast_1d(np.asarray(horizons, dtype=object)).reshape(-1)
    if values.size == 0:
        raise ConfigurationError("horizons must hold at least one time [s] shorter than duration, e.g. (0.4,)")
    ends = [check_number("horizons", h, low=0.0, low_open=True, high=duration, unit="s") for h in values]
    if any(b <= a for a, b in itertools.pairwise(ends)):
        raise ConfigurationError(f"horizons must increase, got {list(ends)}")
    if ends[-1] < duration:
        ends.append(duration)
    try:
        moments = np.asarray(times, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigurationError(f"times must be numbers [s], one per image, got {times!r}") from None
    stages = []
    for end in ends:
        seen = [k for k, t in enumerate(moments) if t <= end + 1e-9]
        if not seen:
            raise ConfigurationError(f"horizons: no observation time lies within the first {end:g} s; the "
                                     f"first is at {moments.min():g} s")
        stages.append((end, seen if end < duration else None))
    return stages


def _loss(observed, camera, times, soft: dict):
    from ..diff import ChamferLoss, DepthLoss, SilhouetteLoss
    from .comparison import _is_point_cloud

    if _is_point_cloud(observed) or (observed.ndim == 3 and observed.shape[-1] == 3 and camera is None):
        return ChamferLoss(list(observed) if observed.ndim == 3 else observed, times=times), "chamfer_m2"
    if observed.dtype == bool:
        return SilhouetteLoss(observed, camera, times=times, **soft), "silhouette_loss"
    return DepthLoss(observed, camera, times=times, **soft), "depth_loss_m2"


def fit_by_gradient(make_scene, material, observed, *, camera, group: tuple, duration: float, dt: float, device,
                    progress: bool, options: dict, sim_options: dict):
    """The gradient method of ``fit_material`` (its docstring gives the arguments); returns a MaterialFit."""
    from .._progress import job_bar
    from ..diff import fit
    from .fitting import MaterialFit

    unknown = sorted(set(sim_options) - {"strain_limit", "strain_limit_iterations"})
    if unknown:
        raise ConfigurationError(f"method='gradient' takes no Simulator option {unknown[0]!r} (only strain_limit "
                                 f"and strain_limit_iterations); drop it or use method='grid'")
    fields = _fields(options.get("fields"), group)
    starts = _starts((1.0,) if options.get("starts") is None else options["starts"])
    iterations = 100 if options.get("iterations") is None else options["iterations"]
    optimizer = "lbfgs" if options.get("optimizer") is None else options["optimizer"]
    rate = (0.05 if optimizer == "adam" else 0.3) if options.get("learning_rate") is None else options["learning_rate"]
    soft = {name: options[name] for name in ("edge_softness", "depth_temperature") if options.get(name) is not None}
    times = options.get("times")
    stages = _stages(options.get("horizons"), times, duration)
    polish = 0 if options.get("polish") is None else check_int("polish", options["polish"], low=0)
    if optimizer == "lm" and polish:
        raise ConfigurationError("polish adds Levenberg-Marquardt iterations after optimizer='lbfgs' or 'adam'; "
                                 "with optimizer='lm' raise iterations instead, or drop polish")
    if (polish or optimizer == "lm") and _loss(observed, camera, times, soft)[1] == "chamfer_m2":
        raise ConfigurationError(f"{'polish' if polish else 'optimizer'}: Levenberg-Marquardt fits squared "
                                 f"residuals, which points compared by Chamfer distance have not; observe a depth "
                                 f"image or silhouette, or drop {'polish' if polish else 'optimizer'}")
    runs = [(horizon, seen, optimizer, iterations) for horizon, seen in stages]
    if polish:
        runs.append((duration, None, "lm", polish))
    built = make_scene(material)
    scene, start_positions = built if isinstance(built, tuple) else (built, None)
    n = scene.cloth.particle_count
    if start_positions is not None:
        start_positions = finite_points("make_scene's start positions", start_positions, n)
    velocities = options.get("initial_velocities")
    if velocities is not None:
        velocities = finite_points("initial_velocities", velocities, n)
    start = [{name: getattr(material, name) * s for name in fields} for s in starts]
    bar = job_bar(sum(int(count) + 1 for *_, count in runs), "fitting", "iteration") if progress else None
    tick = None if bar is None else (lambda iteration, losses: bar.done(1))
    history, simulated = [], 0.0
    try:
        for horizon, seen, how, count in runs:
            part = observed if seen is None else observed[seen]
            loss, score_name = _loss(part, camera, times if seen is None else [times[k] for k in seen], soft)
            result = fit(scene, loss, start, duration=horizon, dt=dt, iterations=count, learning_rate=rate,
                         device=device, initial_velocities=velocities, initial_positions=start_positions,
                         optimizer=how, on_iteration=tick, **sim_options)
            history += result.history
            simulated += result.world_runs * horizon
            start = [dict(result.values)]  # the next stage starts from this one's best
    finally:
        if bar is not None:
            bar.close()
    fitted = dataclasses.replace(material, **result.values)
    trials = [(i, float(np.min(losses))) for i, (losses, _) in enumerate(history)]
    return MaterialFit(material=fitted, scale=float(result.values[fields[0]] / getattr(material, fields[0])),
                       score=result.loss, score_name=score_name, trials=trials, method="gradient",
                       values=dict(result.values), history=history, simulated_s=simulated)
