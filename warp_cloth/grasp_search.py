"""Search over grasps and paths (the module behind `wc.search`): candidate tasks simulated as worlds of batches, ranked.

The source paper's loop (simulate, change the grasp point, simulate again until the handling
succeeds) as one batched run per chunk of candidates:

    towel = wc.garments.towel(0.72, 0.32, 0.08, material=wc.materials.SEED_TABLE_I)
    result = wc.search(functools.partial(wc.tasks.Hang, towel, height=0.6),
                       [{"grasp": name} for name in ("bottom_left", "bottom_right", "top_left")],
                       metric="hang_height")
    print(result.format_table())
    result.replay(usd="best.usd")
"""

from __future__ import annotations

import functools
import operator
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ._validate import check_choice
from .errors import ConfigurationError, WarpClothError
from .executors import BatchDriver, build_each, run_separable
from .options import resolve as resolve_options
from .simulator import RunResult
from .tasks import _with_step, run_batch

__all__ = ["METRIC_DIRECTIONS", "SearchResult", "search"]

# Metrics whose better direction is known (True: larger is better).
METRIC_DIRECTIONS = {"coverage": True, "fold_error": False, "hang_height": True, "hang_width": True}


@dataclass
class SearchResult:
    """A ranked search: ``table`` holds one row per candidate, best first, failures last.

    Each row: ``rank`` (1 = best; None for failures), ``index`` (the candidate's place in the
    input), ``candidate`` (its keyword arguments), ``score``, ``metrics`` (the task's and the
    simulator's), ``failed`` and ``reason``, and the ``dt`` [s] and ``duration`` [s] it ran with.
    """

    table: list
    metric: str
    maximize: bool
    task: Callable
    options: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    refinement: dict | None = None
    """With ``method="gradient"``: the best candidate's paths refined by gradient (grasp_refine.refine_best)."""

    @property
    def best(self) -> dict:
        """The best row (raises if every candidate failed)."""
        if not self.table or self.table[0]["failed"]:
            reasons = "; ".join(f"{row['candidate']}: {row['reason']}" for row in self.table[:3])
            raise WarpClothError(f"every candidate failed ({reasons})")
        return self.table[0]

    def replay(self, row: dict | None = None, *, usd=None, device=None, fps: float = 30.0,
               progress: bool = False, task=None) -> RunResult:
        """Simulate one candidate (default the best) alone, as it ran in the batch, optionally to USD
        (``progress``: a bar over its frames). ``task``: run this task instead of the row's candidate
        rebuilt, with the row's step and duration (the refinement's ``refinement["task"]``).

        Returns the run's RunResult with the task's metrics added; on the CPU its score equals the
        batch's to the bit.
        """
        row = row or self.best
        options = dict(self.options)
        default_device = options.pop("device", None)
        task = self.task(**row["candidate"]) if task is None else task
        return task.run(dt=row["dt"], fps=fps, usd=usd, duration=row["duration"],
                        device=device if device is not None else default_device, progress=progress, **options)

    def format_table(self, top: int | None = None) -> str:
        """The ranking as text: rank, score, the candidate, or the failure's reason."""
        lines = [f"{'rank':>4}  {self.metric:>12}  candidate"]
        for row in self.table[:top]:
            if row["failed"]:
                lines.append(f"{'-':>4}  {'failed':>12}  {row['candidate']}: {row['reason']}")
            else:
                lines.append(f"{row['rank']:>4}  {row['score']:>12.5g}  {row['candidate']}")
        return "\n".join(lines)


def search(task: Callable, candidates, *, metric, maximize: bool | None = None, device=None,
           batch_size: int = 1024, duration: float | None = None, dt=None, fps: float = 30.0,
           progress: bool = False, executor=None, method: str = "batched", gradient_steps: int | None = None,
           gradient_step_size: float | None = None, **options) -> SearchResult:
    """Simulate every candidate task in batches of worlds and rank them by ``metric``.

    Args:
        task: a callable taking one candidate's keyword arguments and returning a task
            (``functools.partial(wc.tasks.Hang, towel)``, or a lambda).
        candidates: a list of dicts of keyword arguments (grasp points or names, heights, paths,
            speeds, materials: whatever ``task`` takes).
        metric: a key of the task's metrics (``"coverage"``, ``"fold_error"``, ``"hang_height"``...)
            or a callable ``metrics -> float``.
        maximize: larger is better; default known for the built-in metrics.
        device: the Warp device the batches run on.
        batch_size: worlds per batched run; more candidates run in chunks of this size.
        duration: simulated time [s]; default the longest task's duration in each chunk.
        dt, fps, options: as for ``tasks.run_batch`` and the Simulator (dt None: the options' dt,
            else "auto"; ``self_collision=True``...).
        progress: show a progress bar over the candidates (in this process it moves frame by frame).
        executor: None (this process), "ray", a Ray address ("local", "ray://head:10001") or a
            ``warp_cloth.executors`` executor: each chunk is then a Ray task on one GPU (or CPU).
            The chunks are the same either way, so are the scores and the ranking.
        method: "batched" (the ranking alone) or "gradient": then the best candidate's gripper
            paths are refined by gradient against a smooth surrogate of ``coverage`` or
            ``fold_error`` (``gradient_steps`` steps, default 5, the largest waypoint move ``gradient_step_size``
            [m], default 0.01, halved when a step does not improve the Simulator's score), reported in
            ``result.refinement`` with the gain over the batched best (warp_cloth.grasp_refine).

    A candidate whose task cannot be built (its factory raises: ConfigurationError,
    UnreachableTarget, a bad index...), whose world alone the Simulator refuses (a step beyond its
    stable step), or whose world diverges fails alone, with its reason in its row; the rest of its
    chunk runs. Candidates that cannot share one Simulator (another cloth topology or thickness)
    run in batches of their own. A chunk that still raises as a whole (a worker dies, memory runs
    out) is retried by a Ray executor and then reported: each of its candidates fails with the
    chunk's reason ("its batch failed: ...").
    """
    check_choice("method", method, ("batched", "gradient"))
    if method == "gradient":  # before any candidate runs: a bad value would waste the whole search
        from .grasp_refine import check_refinement

        gradient_steps, gradient_step_size = check_refinement(
            metric, 5 if gradient_steps is None else gradient_steps,
            0.01 if gradient_step_size is None else gradient_step_size)
    else:
        keywords = (("gradient_steps", gradient_steps), ("gradient_step_size", gradient_step_size))
        given = [name for name, value in keywords if value is not None]
        if given:
            raise ConfigurationError(f"{' and '.join(given)} refine by gradient: pass method='gradient' too, or leave "
                                     f"{'them' if len(given) > 1 else 'it'} out")
    # The Simulator's keywords, checked once here: a misspelt one would otherwise fail every candidate alone.
    resolve_options(options.get("options"), {k: v for k, v in options.items() if k not in ("options", "device")})
    candidates = list(candidates)
    if not candidates:
        raise ConfigurationError("search needs at least one candidate")
    if not all(isinstance(c, dict) for c in candidates):
        raise ConfigurationError("each candidate must be a dict of the task's keyword arguments")
    if not callable(task):
        raise ConfigurationError("task must be a callable: candidate keyword arguments -> task")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ConfigurationError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if callable(metric):
        name, score_of = getattr(metric, "__name__", "score"), metric
    else:
        name, score_of = str(metric), operator.itemgetter(str(metric))  # pickles: worker processes take it
    if maximize is None:
        if name not in METRIC_DIRECTIONS:
            raise ConfigurationError(f"say whether {name!r} is better large or small: pass maximize=True or False")
        maximize = METRIC_DIRECTIONS[name]
    driver = BatchDriver(executor, device)
    options = {**options, "device": driver.device}
    chunks = driver.chunk(enumerate(candidates), batch_size)
    rows = []
    start = time.perf_counter()
    work = functools.partial(_run_chunk, task, score_of=score_of, duration=duration, dt=dt, fps=fps, options=options)
    for _, chunk_rows in driver.run(work, chunks, failed=lambda job, reason: _failed_row(*job, reason),
                                    progress=("searching", "candidate") if progress else None):
        rows += chunk_rows
    rows.sort(key=lambda r: r["index"])
    good = sorted((r for r in rows if not r["failed"]), key=lambda r: r["score"], reverse=maximize)
    for rank, row in enumerate(good, start=1):
        row["rank"] = rank
    failed = [r for r in rows if r["failed"]]
    result = SearchResult(table=good + failed, metric=name, maximize=maximize, task=task, options=options,
                          wall_time_s=time.perf_counter() - start)
    if method == "gradient":
        from .grasp_refine import refine_best

        result.refinement = refine_best(result, steps=gradient_steps, step_size=gradient_step_size, fps=fps)
    return result


def _failed_row(index: int, candidate: dict, reason: str) -> dict:
    return {"rank": None, "index": index, "candidate": candidate, "score": None, "metrics": {},
            "failed": bool(reason), "reason": reason, "dt": None, "duration": None}


def _run_chunk(task, chunk, *, score_of, duration, dt, fps, options) -> list:
    """One chunk's rows. A candidate whose task cannot be built, or whose world alone the Simulator
    refuses, fails alone with its reason; candidates that cannot share a Simulator (another
    topology, thickness or ground) run as batches of their own kind."""
    from .simulator import Simulator

    rows = {index: _failed_row(index, candidate, "") for index, candidate in chunk}
    built, refused = build_each(chunk, lambda job: task(**job[1]))
    for (index, _), reason in refused:
        rows[index].update(failed=True, reason=reason)

    def run(items):
        return run_batch([t for _, t in items], dt=dt, duration=duration, fps=fps, **options)

    def probe(item):
        Simulator(item[1].scene, on_divergence="freeze", **_with_step(dt, options))

    runs, alone = [], []
    try:  # the usual case: the chunk runs as one batch, exactly as it always did
        if built:
            runs.append((built, run(built)))
    except Exception as error:
        groups = _shareable_groups(built)
        for members in groups:
            ran, refused = run_separable(run, members, probe, raised=error if len(groups) == 1 else None)
            alone += refused
            runs += [ran] if ran is not None else []
    for ((index, _), _), reason in alone:
        rows[index].update(failed=True, reason=reason)
    for items, (sim, result, run_time) in runs:
        for world, ((index, _), t) in enumerate(items):
            row = rows[index]
            row.update(dt=sim.dt, duration=run_time)
            if world in result.failed:
                row.update(failed=True, reason=result.failed[world])
                continue
            metrics = {**result.world_metrics[world], **t.metrics(sim, world)}
            row.update(metrics=metrics, score=float(score_of(metrics)))
    return list(rows.values())


def _shareable_groups(built: list) -> list:
    """The built (job, task) pairs in groups whose worlds can share one Simulator, in order of first appearance."""
    from .model import _check_same_world

    groups = []  # [(first task, [(job, task)])]
    for job, t in built:
        for first, members in groups:
            try:
                _check_same_world([first.scene, t.scene])
            except WarpClothError:
                continue
            members.append((job, t))
            break
        else:
            groups.append((t, [(job, t)]))
    return [members for _, members in groups]
