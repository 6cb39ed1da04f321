"""Progress bars for long calls (``progress=True``): one tqdm bar on stderr per call.

A batch loop (``executors.BatchDriver.run``) shows one bar over its jobs. Run in this process, a
batch's Simulator.run moves that bar frame by frame (a search of one batch of 1024 candidates
would otherwise sit at 0 % until its end); the batch's end sets it to the exact count. A batch
run by Ray moves it when the batch comes back.
"""

from __future__ import annotations

import contextvars
import sys

__all__ = ["JobBar", "frame_ticker", "job_bar"]

# At most this share of a batch's jobs is shown done from its frames: the batch may run more than once
# (a world refused alone is taken out and the rest run again), and its end shows the rest.
_FRAME_SHARE = 0.95
_current: contextvars.ContextVar = contextvars.ContextVar("warp_cloth_job_bar", default=None)


class JobBar:
    """A bar over ``total`` jobs that batches of them move, in whole jobs or (from their frames) in parts."""

    def __init__(self, total: int, description: str, unit: str, initial: int = 0):
        self.bar = _bar_class()(total=total, initial=initial, unit=unit, desc=description, file=sys.stderr,
                                bar_format="{desc}: {percentage:3.0f}%|{bar}| {done}/{total_fmt} {unit} "
                                           "[{elapsed}<{remaining}]")
        self._jobs = 0
        self._shown = 0.0

    def call(self, work, batch):
        """``work(batch)``, its Simulator runs moving this bar as their frames finish."""
        self._jobs, self._shown = len(batch), 0.0
        token = _current.set(self)
        try:
            return work(batch)
        finally:
            _current.reset(token)

    def _frames(self, part: float) -> None:
        step = min(part, _FRAME_SHARE * self._jobs - self._shown)
        if step > 0:
            self._shown += step
            self.bar.update(step)

    def done(self, jobs: int) -> None:
        """A batch of ``jobs`` finished (or failed): the bar counts them whole."""
        self.bar.update(jobs - self._shown)
        self._shown = 0.0
        self._jobs = 0

    def close(self) -> None:
        self.bar.close()


def _bar_class():
    """tqdm counting whole jobs done (``{done}``) while the bar itself moves in parts of a job."""
    from tqdm import tqdm

    class Bar(tqdm):
        @property
        def format_dict(self):
            values = super().format_dict
            values["done"] = int(values["n"] + 1e-9)
            return values

    return Bar


def job_bar(total: int, description: str, unit: str, initial: int = 0) -> JobBar:
    """A bar over ``total`` jobs (``initial`` already done) on stderr."""
    return JobBar(total, description, unit, initial)


def frame_ticker(frame_count: int):
    """For a Simulator.run of ``frame_count`` frames inside a batch of a JobBar: a callable to call once per
    frame, moving the bar; None outside one."""
    bar = _current.get()
    if bar is None or frame_count <= 0 or bar._jobs <= 0:
        return None
    part = bar._jobs / frame_count
    return lambda: bar._frames(part)
