"""Where batches run: in this process (the default), or as Ray tasks, one device each, across a cluster.

Search, material fitting and the dataset generator cut their work into batches (each one batched
Simulator run) and hand them to an executor through one ``BatchDriver``: it chunks the jobs,
picks the executor and the device, shows progress, and turns a failed batch into one failure row
per job. Results come back as batches finish, in whatever order; a batch that raises, or whose
worker dies, is retried ``retries`` times and then reported as failed with its reason while the
others go on.

    wc.search(task, candidates, metric="coverage", executor="ray")            # ray.init() as configured
    wc.search(task, candidates, metric="coverage", executor="ray://head:10001")
    wc.dataset.generate(cloth, "db", grasps=..., materials=..., executor=wc.executors.RayExecutor("local"))
    wc.search(task, candidates, metric="coverage", executor="processes")      # every CPU core of this machine

``"processes"`` / ``"processes:N"`` / ``ProcessPool(N)`` (warp_cloth.process_pool) run the batches in N
worker processes of this machine: Warp's CPU backend uses one core per launch, so this is how a batch
uses more. With fewer batches than workers, the driver splits them so each worker has work.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from .errors import ConfigurationError
from .process_pool import ProcessPool, shared_pool, split_for_workers

__all__ = ["BatchDriver", "BatchOutcome", "InProcessExecutor", "ProcessPool", "RayExecutor", "build_each",
           "failure_reason", "resolve", "run_separable"]


@dataclass
class BatchOutcome:
    """One batch's end: its position in the submitted list, its value, or why it failed."""

    index: int
    value: object = None
    error: str | None = None


class InProcessExecutor:
    """Runs each batch here, one after another; a batch that raises is reported, not re-raised."""

    retries = 0

    def device_for(self, device):
        """The device batches simulate on: the caller's choice (None: Warp's default)."""
        return device

    def map(self, function: Callable, batches: list) -> Iterator[BatchOutcome]:
        for index, batch in enumerate(batches):
            try:
                yield BatchOutcome(index, function(batch))
            except Exception as error:  # a failed batch is a result, as on Ray
                yield BatchOutcome(index, error=f"{type(error).__name__}: {error}")


class RayExecutor:
    """Runs each batch as a Ray task that owns one GPU (when the cluster has GPUs) or one CPU.

    Args:
        address: None (``ray.init()`` with its usual discovery: RAY_ADDRESS, a cluster running on
            this machine, or a new local one), "local" (always start a new local cluster on this
            machine, even beside a running one), or a cluster address
            ("auto", "ray://head:10001"). Ignored when Ray is already initialised.
        retries: how often a batch that raises or whose worker dies is run again before it is
            reported as failed.
        num_gpus: GPUs per task; None takes 1 if the cluster has any GPU, else runs on CPUs.
        init_options: more keyword arguments for ``ray.init`` (``num_cpus=2`` for a small local cluster).
    """

    def __init__(self, address: str | None = None, *, retries: int = 2, num_gpus: float | None = None,
                 **init_options):
        try:
            import ray
        except ImportError:
            raise ConfigurationError(
                f"executor={address or 'ray'!r} needs Ray: pip install 'warp-cloth[ray]' (or pip install ray)"
            ) from None
        if isinstance(address, str) and address.startswith("ray://"):
            _check_ray_client(address)
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ConfigurationError(f"retries must be an integer >= 0, got {retries!r}")
        self.ray = ray
        self.retries = retries
        if not ray.is_initialized():
            options = {"include_dashboard": False, "logging_level": "ERROR", **init_options}
            if address is not None:  # "local" is Ray's own word for a new local cluster, even beside a running one
                options["address"] = address
            try:
                ray.init(**options)
            except ConnectionError as error:  # Ray's message names its own --address flag
                reason = str(error).split(". ")[0].rstrip(".")
                raise ConfigurationError(
                    f"executor={address or 'ray'!r} found no Ray cluster to join ({reason}): start one "
                    "(ray start --head), give its address (RAY_ADDRESS, or ray://HOST:10001), or use "
                    "executor='local' for a cluster of this machine only") from None
        gpus = ray.cluster_resources().get("GPU", 0.0)
        self.num_gpus = (1.0 if gpus >= 1.0 else 0.0) if num_gpus is None else float(num_gpus)
        self.device = "cuda" if self.num_gpus > 0 else "cpu"
        """The device each task simulates on."""

    def device_for(self, device):
        """The device batches simulate on: the caller's choice, else the one each task owns."""
        return self.device if device is None else device

    def map(self, function: Callable, batches: list) -> Iterator[BatchOutcome]:
        ray = self.ray
        from ._output import worker_environment  # workers follow the caller's verbosity, print no compile notice

        remote = ray.remote(_call).options(num_gpus=self.num_gpus, num_cpus=0 if self.num_gpus else 1,
                                           max_retries=self.retries, retry_exceptions=True,
                                           runtime_env={"env_vars": worker_environment()})
        pending = {remote.remote(function, batch): index for index, batch in enumerate(batches)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for reference in done:
                index = pending.pop(reference)
                try:
                    yield BatchOutcome(index, ray.get(reference))
                except Exception as error:  # RayTaskError (the batch raised), WorkerCrashedError...
                    cause = getattr(error, "cause", None) or error
                    yield BatchOutcome(index, error=f"{type(cause).__name__}: {cause} "
                                                    f"(after {self.retries + 1} tries)")


def _check_ray_client(address: str) -> None:
    """A ray:// address goes through Ray Client, which needs grpcio (``ray[client]``): say what to install."""
    try:
        import grpc  # noqa: F401
    except ImportError:
        raise ConfigurationError(
            f"executor={address!r} connects through Ray Client, which is not installed: "
            "pip install 'warp-cloth[ray]' (or pip install 'ray[client]')") from None


def _call(function, batch):
    return function(batch)


def resolve(executor):
    """An executor from None (in process), "processes" or "processes:N" (N worker processes of this machine;
    no N: the usable cores), "ray", a Ray address ("local", "auto", "ray://..."), or an executor."""
    if executor is None:
        return InProcessExecutor()
    if isinstance(executor, (InProcessExecutor, RayExecutor, ProcessPool)):
        return executor
    if isinstance(executor, str) and (executor == "processes" or executor.startswith("processes:")):
        count = executor.partition(":")[2]
        if executor != "processes" and not (count.isdigit() and int(count) >= 1):
            raise ConfigurationError(f'executor={executor!r}: give the worker count as "processes:N", N >= 1, '
                                     'or "processes" for every usable core')
        return shared_pool(int(count) if count else None)
    if isinstance(executor, str):
        return RayExecutor(None if executor == "ray" else executor)
    raise ConfigurationError('executor must be None, "processes", "processes:N", "ray", a Ray address or an '
                             f'executor, got {executor!r}')


class BatchDriver:
    """The one batch loop of search, material fitting and the dataset: chunk, run, report failures, show progress.

    Args:
        executor: as for ``resolve`` (None: this process).
        device: the caller's device; ``self.device`` is the one batches simulate on (a Ray
            executor's task device when None).
    """

    def __init__(self, executor=None, device=None):
        self.executor = resolve(executor)
        self.device = self.executor.device_for(device)

    @staticmethod
    def chunk(jobs, size: int | None, key: Callable | None = None) -> list:
        """Consecutive batches of at most ``size`` jobs (None: one batch); with ``key``, jobs of one key only.

        Keyed groups come in the order their first job appears; an empty job list gives no batch.
        """
        jobs = list(jobs)
        groups = [jobs]
        if key is not None:
            keys = list(dict.fromkeys(key(job) for job in jobs))
            groups = [[job for job in jobs if key(job) == k] for k in keys]
        out = []
        for group in groups:
            step = size or len(group)
            out += [group[i:i + step] for i in range(0, len(group), step)]
        return out

    def run(self, work: Callable, batches: list, *, failed: Callable, progress: tuple | None = None,
            done: int = 0) -> Iterator[tuple]:
        """Run ``work(batch)`` for every batch; yield ``(batch, results)`` as each finishes.

        ``results`` is what ``work`` returned, or, for a batch that failed as a whole,
        ``[failed(job, reason) for job in batch]`` with reason "its batch failed: <why>".
        ``progress``: None, ``(description, unit)`` for a bar over the jobs, or a ``_progress.JobBar``
        that several calls share (closed by its owner); ``done`` jobs count as finished before the
        first batch (a resumed run). In this process a batch's frames move the bar as they finish.
        On a ``ProcessPool`` with fewer batches than workers, the batches are first cut into near-equal
        consecutive parts (``process_pool.split_for_workers``): the yielded batches are those parts.
        """
        from . import _progress

        bar, own_bar = (progress, False) if isinstance(progress, _progress.JobBar) else (None, True)
        if progress is not None and bar is None:
            description, unit = progress
            bar = _progress.job_bar(done + sum(len(b) for b in batches), description, unit, initial=done)
        if getattr(self.executor, "split", False):  # too few batches for the workers: cut them
            batches = split_for_workers(batches, self.executor.workers)
        if bar is not None and isinstance(self.executor, InProcessExecutor):
            work = functools.partial(bar.call, work)
        try:
            for outcome in self.executor.map(work, batches):
                batch = batches[outcome.index]
                if outcome.error is None:
                    yield batch, outcome.value
                else:
                    yield batch, [failed(job, f"its batch failed: {outcome.error}") for job in batch]
                if bar is not None:
                    bar.done(len(batch))
        finally:
            if bar is not None and own_bar:
                bar.close()


def failure_reason(error: BaseException) -> str:
    """How a failure row says why: ``<class>: <message>``."""
    return f"{type(error).__name__}: {error}"


def build_each(jobs, build: Callable) -> tuple[list, list]:
    """Build every job's task alone: ``([(job, built)], [(job, reason)])``.

    A job whose ``build`` raises (ConfigurationError, UnreachableTarget, a bad index, any
    Exception of a user's factory) fails alone with its reason; the others are kept in order.
    """
    built, failed = [], []
    for job in jobs:
        try:
            built.append((job, build(job)))
        except Exception as error:  # the job's own failure, reported in its row
            failed.append((job, failure_reason(error)))
    return built, failed


def run_separable(run: Callable, items: list, probe: Callable, *, raised: Exception | None = None) -> tuple:
    """``run(items)`` as one batch; if it raises, find the items that fail alone and run the rest.

    Returns ``((items_run, value), [(item, reason)])``, ``items_run`` being the items ``value``
    covers, in order (None when none was left). When the batch raises, ``probe(item)`` (building
    that item's Simulator alone) is tried for each item: those that raise fail alone with their
    own reason and the batch is run again without them. If no item fails alone, the batch's error
    is re-raised (the driver then reports the whole batch as failed). A batch that runs gives the
    same value as before: nothing is probed. ``raised``: the error ``run(items)`` already raised
    (the first run is then skipped).
    """
    failed = []
    items = list(items)
    while items:
        try:
            if raised is not None:
                raise raised
            return (items, run(items)), failed
        except Exception as error:
            raised = None
            alone = []
            for item in items:
                try:
                    probe(item)
                except Exception as problem:
                    alone.append((item, failure_reason(problem)))
            if not alone:
                raise error
            failed += alone
            refused = {id(item) for item, _ in alone}
            items = [item for item in items if id(item) not in refused]
    return None, failed
