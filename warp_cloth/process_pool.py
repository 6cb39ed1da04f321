"""Batches on this machine's CPU cores: worker processes, each advancing its share of the batches.

Warp's CPU backend runs a launch on one thread, so a batched run of many worlds uses one core. A
``ProcessPool`` runs whole batches in worker processes (the spawn start method, so Warp starts
cleanly in each), one batch per worker at a time. Each worker keeps its Warp kernel cache loaded
across batches and calls, so only its first batch pays for loading the kernels. A batch computes
the same numbers in a worker as in this process (the same Warp kernels on the same inputs): the
results are bitwise those of the in-process run with the same batches.

    wc.search(task, candidates, metric="hang_height", batch_size=64, executor="processes")    # all usable cores
    wc.search(task, candidates, metric="hang_height", executor="processes:2")
    with wc.executors.ProcessPool(4) as pool:                                                  # yours to close
        wc.dataset.generate(cloth, "db", grasps=..., materials=..., executor=pool)

The work crosses to the workers by pickle: a task must be importable there (a library callable, a
``functools.partial`` of one, or a function at the top level of a module; a script that makes a
pool needs the ``if __name__ == "__main__":`` guard of the spawn start method).

Failures: a batch that raises is one failed outcome (its reason) and the others go on; a worker that
dies (killed, out of memory, a crash in native code) breaks the pool: the pool starts again and the
batches that were unfinished run again, up to ``retries`` times each, then are reported failed. Ctrl-C
stops the workers (they ignore SIGINT themselves, so only the caller sees it) and leaves no process.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import pickle
import signal
from collections.abc import Callable, Iterator

from .errors import ConfigurationError

__all__ = ["ProcessPool", "shared_pool", "split_for_workers", "usable_cores"]

_shared: dict = {}  # workers -> ProcessPool made from a string ("processes:N"), kept warm until exit


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, as taskset or a container limits it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _worker_start(environment: dict) -> None:
    """In each new worker: only the caller handles Ctrl-C; the environment says it is a quiet worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(environment)


def _ready() -> int:
    import warp_cloth  # noqa: F401  (Warp started once, quietly, before the first batch)

    return os.getpid()


@contextlib.contextmanager
def _environment(variables: dict):
    """``os.environ`` with ``variables`` while workers spawn (they import warp_cloth before any initializer)."""
    saved = {key: os.environ.get(key) for key in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


class ProcessPool:
    """Runs batches in ``workers`` processes of this machine, one batch per worker at a time.

    Args:
        workers: worker processes; None: the usable cores (``os.sched_getaffinity``).
        retries: how often the unfinished batches run again after a worker died, before they are
            reported as failed (a batch that raises is reported at once: it would raise again).
        split: when there are fewer batches than workers, split them so every worker has work
            (``split_for_workers``); False keeps the batches as given.

    The workers start with the first batch and stay until ``close()`` (or the ``with`` block's end,
    or the interpreter's exit). ``executor="processes"`` / ``"processes:N"`` share one pool per N.
    """

    def __init__(self, workers: int | None = None, *, retries: int = 1, split: bool = True):
        if workers is None:
            workers = usable_cores()
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigurationError(f"workers must be an integer >= 1 (or None: the usable cores), got {workers!r}")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ConfigurationError(f"retries must be an integer >= 0, got {retries!r}")
        self.workers = workers
        self.retries = retries
        self.split = bool(split)
        self._pool = None

    def __repr__(self) -> str:
        return f"ProcessPool({self.workers})"

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def device_for(self, device):
        """The device batches simulate on: the caller's choice, else the CPU (the cores are the point)."""
        return "cpu" if device is None else device

    def start(self) -> list:
        """Start the workers now (the first batch would); returns their process ids."""
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        from ._output import worker_environment

        if self._pool is None:
            environment = worker_environment()
            with _environment(environment):
                self._pool = ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"),
                                                 initializer=_worker_start, initargs=(environment,))
                for future in [self._pool.submit(_ready) for _ in range(self.workers)]:  # each spawns a worker
                    future.result()
        return sorted(process.pid for process in (self._pool._processes or {}).values())

    def close(self, *, kill: bool = False) -> None:
        """Stop the workers (``kill``: at once, dropping their batches) and wait for them to exit."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list((pool._processes or {}).values())
        if kill:
            for process in processes:
                with contextlib.suppress(Exception):
                    process.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        for process in processes:
            process.join(timeout=5)

    def map(self, function: Callable, batches: list) -> Iterator:
        """Run ``function(batch)`` in the workers; yield a ``BatchOutcome`` per batch as it finishes."""
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        from .executors import BatchOutcome

        try:
            pickle.dumps(function)
        except Exception as error:
            raise ConfigurationError(
                f"executor={self!r} sends the work to other processes by pickle, and it does not pickle "
                f"({type(error).__name__}: {error}): use a library task, a functools.partial of one, or a function "
                "at the top level of a module") from None
        tries = dict.fromkeys(range(len(batches)), 0)
        waiting = list(range(len(batches)))
        try:
            while waiting:
                try:
                    self.start()
                    pending = {self._pool.submit(function, batches[index]): index for index in waiting}
                except BrokenProcessPool:  # a worker died while the pool was idle: start a fresh one
                    self.close(kill=True)
                    self.start()
                    pending = {self._pool.submit(function, batches[index]): index for index in waiting}
                waiting = []
                broken = False
                while pending:
                    done, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)  # Ctrl-C gets in
                    for future in done:
                        index = pending.pop(future)
                        outcome = None
                        try:
                            outcome = BatchOutcome(index, future.result())
                        except BrokenProcessPool:
                            broken = True
                            tries[index] += 1
                            if tries[index] > self.retries:
                                outcome = BatchOutcome(index, error=f"its worker process died (after "
                                                                    f"{tries[index]} tries)")
                            else:
                                waiting.append(index)
                        except Exception as error:  # the batch raised in its worker: a result, as on Ray
                            outcome = BatchOutcome(index, error=f"{type(error).__name__}: {error}")
                        if outcome is not None:
                            yield outcome
                if broken:
                    self.close(kill=True)
                    waiting.sort()
        except BaseException:  # Ctrl-C, or the caller stopped reading: no batch left running, no process left
            self.close(kill=True)
            raise


def shared_pool(workers: int | None) -> ProcessPool:
    """The pool ``executor="processes[:N]"`` means: one per worker count, warm across calls, closed at exit."""
    workers = usable_cores() if workers is None else workers
    pool = _shared.get(workers)
    if pool is None:
        pool = _shared[workers] = ProcessPool(workers)
    return pool


@atexit.register
def _close_shared() -> None:
    for pool in list(_shared.values()):
        pool.close(kill=True)
    _shared.clear()


def split_for_workers(batches: list, workers: int) -> list:
    """Batches cut so that ``workers`` workers all have work, when there are fewer batches than workers.

    Each batch is cut into consecutive, near-equal parts of at most ``ceil(total jobs / workers)``
    jobs (256 jobs on 2 workers: 128 + 128; on 3: 86 + 85 + 85); with as many batches as workers or
    more, the batches are kept. Parts of a batch keep its order and its kind (a keyed batch's parts
    share its key), so each part is a valid batch. The results are those of an in-process run with
    the same parts as batches.
    """
    if len(batches) >= workers:
        return list(batches)
    total = sum(len(batch) for batch in batches)
    most = max(1, math.ceil(total / workers))
    out = []
    for batch in batches:
        parts = max(1, math.ceil(len(batch) / most))
        size, extra = divmod(len(batch), parts)
        start = 0
        for part in range(parts):
            stop = start + size + (1 if part < extra else 0)
            out.append(batch[start:stop])
            start = stop
    return out
