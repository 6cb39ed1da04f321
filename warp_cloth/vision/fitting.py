"""Material fitting: scale a material's coefficients until a simulation matches an observation of the cloth.

Each round simulates candidate scales as worlds of one batched run (through an executor, so a
round can spread over a Ray cluster) and scores each against the observation; a parabola
through the best three gives the answer. A scale that fails (its scene cannot be built, the
Simulator refuses it, its world diverges, its score cannot be taken) fails alone: it is listed in
``MaterialFit.failed`` with its reason and the fit goes on with the others; only when every scale
fails does the fit raise ``FitFailed``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._progress import job_bar
from .._validate import check_choice
from ..errors import ConfigurationError, WarpClothError
from ..executors import BatchDriver, build_each, failure_reason, run_separable
from .camera import Camera, point_cloud
from .comparison import _is_point_cloud, chamfer, dissimilarity
from .images import read_png
from .rendering import render_depth

__all__ = ["FIT_METHODS", "FIT_PARAMETERS", "FitFailed", "MaterialFit", "fit_material"]

FIT_METHODS = ("grid", "gradient")
"""``fit_material``'s methods: the batched grid search (default) and Adam through ``wc.diff``."""


FIT_PARAMETERS = {
    "stiffness": ("k_structural", "k_shear", "k_bending"),
    "structural": ("k_structural",),
    "shear": ("k_shear",),
    "bending": ("k_bending",),
    "density": ("density",),
}


def _scaled(material, parameter: str, scale: float):
    return dataclasses.replace(material, **{name: getattr(material, name) * scale
                                            for name in FIT_PARAMETERS[parameter]})


def _score(positions, faces, observed, camera) -> float:
    """The number to minimise: Chamfer [m] for points, one-sided Chamfer for depth, dissimilarity [%] otherwise."""
    observed = np.asarray(observed)
    if _is_point_cloud(observed):
        return chamfer(observed, positions)
    simulated = render_depth((positions, faces), camera)
    if observed.dtype == bool:
        return dissimilarity(simulated > 0, observed)
    if not (simulated > 0).any():
        return float("inf")
    return chamfer(point_cloud(observed, camera), point_cloud(simulated, camera), one_sided=True)


def _fit_batch(scales, *, make_scene, material, parameter, observed, camera, duration, dt, device,
               sim_options) -> list:
    """(scale, score, reason) for each candidate scale, simulated as worlds of one batch; a scale that
    fails alone has score inf and its reason (the reason is empty for a scale that ran)."""
    from ..simulator import Simulator

    def split(built):
        return (built[0], built[1]) if isinstance(built, tuple) else (built, None)

    built, refused = build_each(scales, lambda s: split(make_scene(_scaled(material, parameter, s))))
    reasons = {s: f"make_scene: {reason}" for s, reason in refused}

    def simulate(items):
        sim = Simulator([scene for _, (scene, _) in items], dt=dt, device=device, on_divergence="freeze",
                        **sim_options)
        for world, (_, (_, start)) in enumerate(items):
            if start is not None:
                sim.set_positions(start, world=world)
        sim.run(duration, fps=max(1.0, 2.0 / duration))
        return sim

    def probe(item):  # this scale's Simulator alone: does it refuse the scale?
        Simulator(item[1][0], dt=dt, device=device, on_divergence="freeze", **sim_options)

    ran, alone = run_separable(simulate, built, probe) if built else (None, [])
    reasons.update({s: reason for (s, _), reason in alone})
    scores = {}
    items, sim = ran if ran is not None else ([], None)
    for world, (s, (scene, _)) in enumerate(items):
        if world in sim.failed:
            reasons[s] = f"the run failed: {sim.failed[world]}"
            continue
        try:
            scores[s] = _score(sim.positions(world), scene.cloth.faces, observed, camera)
        except Exception as error:  # the scale's own failure (a render, a comparison), reported in its row
            reasons[s] = f"scoring: {failure_reason(error)}"
    return [(float(s), float(scores.get(s, float("inf"))), reasons.get(s, "")) for s in scales]


class FitFailed(WarpClothError, RuntimeError):
    """Every scale a material fit tried failed; ``failed`` lists each one's (scale, reason)."""

    def __init__(self, message: str, failed: list):
        super().__init__(message)
        self.failed = failed


@dataclass
class MaterialFit:
    """What ``fit_material`` found: the fitted material, its scale on the start, the remaining score, every trial."""

    material: object
    scale: float
    score: float
    score_name: str
    trials: list
    failed: list = dataclasses.field(default_factory=list)
    """(scale, reason) of each scale that failed alone (its score in ``trials`` is inf)."""
    method: str = "grid"
    values: dict = dataclasses.field(default_factory=dict)
    """The gradient method's fitted fields, name -> value (the grid search: empty)."""
    history: list = dataclasses.field(default_factory=list)
    """The gradient method's path: per iteration (loss per start, {name: value per start}) (``wc.diff.fit``)."""
    simulated_s: float = 0.0
    """Simulated time [s] of every world's forward run (the gradient method's L-BFGS and Adam runs each add a
    backward pass over it; its Levenberg-Marquardt runs are forward only)."""


def fit_material(make_scene, material, observed, *, camera: Camera | None = None, parameter: str = "stiffness",
                 duration: float = 2.0, dt: float = 1e-3, rounds: int = 3, points: int = 9, span: float = 4.0,
                 device=None, executor=None, batch_size: int | None = None, progress: bool = False,
                 method: str = "grid", fields=None, times=None, starts=None, iterations: int | None = None,
                 learning_rate: float | None = None, optimizer: str | None = None, initial_velocities=None,
                 edge_softness: float | None = None, depth_temperature: float | None = None, horizons=None,
                 polish: int | None = None, **sim_options) -> MaterialFit:
    """Fit a material parameter so a simulation matches an observation of the cloth, all candidates in one batch.

    Args:
        make_scene: ``material -> Scene`` (or ``(Scene, start_positions)``) building the observed set-up
            (cloth, grasp or pins) with a candidate material.
        material: the starting guess.
        observed: points (n, 3) [m], a depth image [m] or a silhouette (bool image or PNG path).
        camera: the camera of an image observation.
        parameter: which coefficients scale together: "stiffness" (all three spring types),
            "structural", "shear", "bending" or "density".
        rounds, points, span: each round simulates ``points`` scales, spaced geometrically over
            ``span`` times either way of the best so far (first round: of 1), as worlds of one batch;
            each later round narrows the span to one step of the last; a parabola through the best
            three (log scale) gives the answer.
        executor, batch_size: run each round's candidates in batches of ``batch_size`` (default:
            one batch) through an executor ("ray", an address, ``warp_cloth.executors``).
        progress: show one progress bar over every round's candidate scales (``rounds * points + 1``;
            the gradient method: over its iterations).
        method: "grid" (the search above) or "gradient": L-BFGS (or Adam) on the logarithms of ``fields``
            through the differentiable run (``wc.diff.fit``; warp_cloth/vision/gradient_fitting.py), each
            field on its own. Only the gradient method takes: ``fields`` (Material fields, default those of
            ``parameter``), ``times`` [s] (an observation sequence (T, ...) at these times; default: one at
            the end), ``starts`` (scales of ``material``, run as worlds of one batch; default (1.0,)),
            ``iterations`` (runs after the start's, default 100: ``trials`` lists iterations + 1),
            ``optimizer`` ("lbfgs", the default, "adam" or "lm", Levenberg-Marquardt; ``wc.diff.fit``),
            ``learning_rate`` (log-parameter: Adam's first step, default 0.05; L-BFGS's largest first
            step, default 0.3), ``initial_velocities`` (n, 3)
            [m s^-1], ``edge_softness`` [px] and ``depth_temperature`` [m] (the render surrogate's,
            ``wc.diff.DepthLoss``), ``horizons`` (increasing times [s] below ``duration``: fit in stages,
            stage i over the images at ``times`` up to horizons[i] and that long, then one over the whole
            run, each from the last one's result, ``iterations`` runs each; for long swings, whose loss
            has local minima a short one lacks; ``trials`` then lists every stage's runs), ``polish``
            (Levenberg-Marquardt iterations over the whole run after the last stage, default 0: Gauss-Newton
            steps on the residuals, forward runs only, 2p + 3 world-runs each for p fields; for the narrow
            valley where L-BFGS stalls with weak dampings off; ``trials`` lists polish + 1 more). Its
            sim_options: only strain_limit, strain_limit_iterations; no executor.
    Returns a MaterialFit: ``material``, ``scale`` (the last round's interpolated scale, or the best scale
    tried where that one scores better: the score is not quadratic near its minimum), the remaining
    ``score`` (Chamfer [m] or dissimilarity [%]), every trial (scale, score; inf for a scale that failed)
    and ``failed``, (scale, reason) for each scale that failed alone. Raises FitFailed when every scale failed.
    """
    if parameter not in FIT_PARAMETERS:
        raise ConfigurationError(f"parameter must be one of {sorted(FIT_PARAMETERS)}, got {parameter!r}")
    method = check_choice("method", method, FIT_METHODS)
    gradient_options = {"fields": fields, "times": times, "starts": starts, "iterations": iterations,
                        "learning_rate": learning_rate, "optimizer": optimizer,
                        "initial_velocities": initial_velocities,
                        "edge_softness": edge_softness, "depth_temperature": depth_temperature,
                        "horizons": horizons, "polish": polish}
    if method == "grid":
        given = [name for name, value in gradient_options.items() if value is not None]
        if given:
            raise ConfigurationError(f"{given[0]} is an option of method='gradient' only; pass method='gradient' "
                                     f"or drop it")
    elif executor is not None or batch_size is not None:
        raise ConfigurationError("method='gradient' runs its starts as one batch here: drop executor and batch_size")
    if isinstance(observed, (str, Path)):
        observed = read_png(observed)
    observed = np.asarray(observed)
    is_points = _is_point_cloud(observed) or (method == "gradient" and observed.ndim == 3 and camera is None)
    if not is_points and camera is None:
        raise ConfigurationError("fitting to an image needs the camera that took it: pass camera=")
    if method == "gradient":
        from .gradient_fitting import fit_by_gradient

        return fit_by_gradient(make_scene, material, observed, camera=camera, group=FIT_PARAMETERS[parameter],
                               duration=duration, dt=dt, device=device, progress=progress,
                               options=gradient_options, sim_options=sim_options)
    score_name = "chamfer_m" if is_points or observed.dtype != bool else "dissimilarity_percent"
    trials, failed = [], []
    driver = BatchDriver(executor, device)
    work = functools.partial(_fit_batch, make_scene=make_scene, material=material, parameter=parameter,
                             observed=observed, camera=camera, duration=duration, dt=dt, device=driver.device,
                             sim_options=sim_options)

    bar = job_bar(rounds * points + 1, "fitting", "scale") if progress else None

    def whole_batch_failed(scale, reason):  # an executor's failure (a crashed worker): each scale of it
        return float(scale), float("inf"), reason

    def simulate(scales):
        for _, results in driver.run(work, driver.chunk(scales, batch_size), failed=whole_batch_failed,
                                     progress=bar):
            for scale, score, reason in results:
                trials.append((scale, score))
                if reason:
                    failed.append((scale, reason))
        if not any(np.isfinite(score) for _, score in trials):
            raise FitFailed(f"material fitting: every {parameter} scale tried failed ({len(failed)} of them); the "
                            f"first, scale {failed[0][0]:.4g}: {failed[0][1]}", failed)

    center, step = 1.0, np.log(span)
    for _ in range(rounds):
        logs = np.log(center) + np.linspace(-step, step, points)
        simulate(np.exp(logs))
        best = min(trials, key=lambda t: t[1])
        center, step = best[0], 2.0 * step / (points - 1)
    ordered = sorted(dict(trials).items())  # each round re-runs the last best: one entry per scale
    scales = np.array([t[0] for t in ordered])
    scores = np.array([t[1] for t in ordered])
    k = int(np.argmin(scores))
    estimate = scales[k]
    if 0 < k < len(scales) - 1 and np.all(np.isfinite(scores[k - 1:k + 2])):
        x, y = np.log(scales[k - 1:k + 2]) - np.log(scales[k]), scores[k - 1:k + 2]  # centred: well conditioned
        a, b, _ = np.polyfit(x, y, 2)
        if a > 0:
            estimate = float(scales[k] * np.exp(np.clip(-b / (2 * a), x[0], x[2])))
    simulate([estimate])
    if bar is not None:
        bar.close()
    score = trials[-1][1]
    best_scale, best_score = min(trials, key=lambda trial: trial[1])
    if not best_score >= score:  # the interpolated scale failed or scores worse (a V-shaped score): the best tried
        estimate, score = float(best_scale), float(best_score)
    fitted = _scaled(material, parameter, estimate)
    return MaterialFit(material=fitted, scale=float(estimate), score=score, score_name=score_name,
                       trials=trials, failed=failed, simulated_s=len(trials) * float(duration))
