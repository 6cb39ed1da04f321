"""The CPU's gradient of a run without grippers or contact: one forward launch, the losses, one reverse launch.

``kernels/diff_fused.py::run_serial`` runs every step of a segment in one thread and keeps what
the reverse needs (each step's rows, its springs' inverse lengths and extensions, and the strain
limiter's sweep log: ``keep_bytes_per_step``); the losses are launched on a ``wp.Tape`` over the
positions it copied out at the loss's steps; ``kernels/diff_reverse.py::reverse_serial`` walks the
steps backward by a hand-written adjoint. No arrays are made per step and no launch is made per
step, so the cost is the arithmetic; the rows a run kept (up to ``REUSE_BYTES``) stay allocated for
the next run of the same shapes, which writes them before it reads them (a fit calls
``value_and_grad`` again and again: fresh pages cost a fault each).

Memory: the rows of the steps taped at once (all, or a segment of ``checkpoint_every``) are kept
when they fit in ``KEEP_BYTES`` (``SEGMENT_KEEP_BYTES`` for a segment); otherwise each step keeps
only its end State and the reverse runs the step forward again (into one step's scratch) before
differentiating it. With ``checkpoint_every=k`` a first launch keeps the State of every k-th step;
then segment by segment, from the last, the k steps are run again (into buffers every segment
reuses) and walked backward, the adjoint of the segment's first State handed to the segment before.
Every way adds the same terms in the same order: the loss and the gradients are the same to the bit
with and without checkpointing or kept rows.
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from ..kernels import diff_fused, diff_reverse
from .replay import set_argument

__all__ = ["KEEP_BYTES", "REUSE_BYTES", "SEGMENT_KEEP_BYTES", "FusedRun", "fuses", "keep_bytes_per_step", "memory"]

KEEP_BYTES = 512 * 2**20
"""Kept rows (all steps of the whole tape) up to this many bytes; beyond it each step is run again in the reverse."""
SEGMENT_KEEP_BYTES = 64 * 2**20
"""Under ``checkpoint_every``, a segment's kept rows up to this many bytes; beyond it each step is run again."""
REUSE_BYTES = 64 * 2**20
"""A run's kept rows, logs and States up to this many bytes stay allocated for the next run that asks for the same
shapes (a fit's iterations): fresh memory costs a page fault per 4 kB on first touch and its release on free, which on a
small cloth is as much as the forward's arithmetic."""

_reusable: dict = {}
"""(device, shape, dtype) -> arrays the last run left for the next (``REUSE_BYTES`` in all)."""


def _empty(shape, dtype, device):
    """``wp.empty(shape, dtype, device)``, or an array of that shape the last run left (contents undefined);
    ``dtype`` a Warp type (``wp.int32``, not ``int``), as the arrays left are keyed by theirs."""
    try:  # one list.pop, not a test and a pop: two threads' runs never take the same array
        return _reusable.get((device.alias, shape, dtype), []).pop()
    except IndexError:
        return wp.empty(shape, dtype=dtype, device=device)


def _leave(arrays) -> None:
    """Leave ``arrays`` (a run's, no longer read) for the next run in place of what was left before, the largest
    first that fit in ``REUSE_BYTES`` in all."""
    _reusable.clear()
    room = REUSE_BYTES
    for array in sorted(arrays, key=lambda a: -a.capacity):
        if array.shape[0] > 1 and array.capacity <= room:
            room -= array.capacity
            _reusable.setdefault((array.device.alias, array.shape, array.dtype), []).append(array)


def fuses(problem) -> bool:
    """Whether ``problem``'s run takes this path: the serial CPU step, fusing on, no grippers, no contact stages."""
    return problem.serial_strain_limit and problem.fuse_steps and problem.grippers is None \
        and not problem.contact.active


def _width(problem) -> int:
    return diff_fused.ROWS_LIMITED if problem.sweeps else diff_fused.ROWS_FREE


def _log_width(problem) -> int:
    return problem.iterations * problem.model.limit_count if problem.sweeps else 1


def keep_bytes_per_step(problem) -> int:
    """Bytes one step's kept rows, spring geometry and sweep log hold [B] (vec3 12 B; a spring's inverse length
    and extension 8 B; a logged move 16 B, room for every visit: only the moves made are written, and pages
    never written are not touched)."""
    return _width(problem) * problem.count * 12 + _log_bytes(problem) + problem.spring_count * 8


def _log_bytes(problem) -> int:
    """One step's sweep log [B] (none without strain limiting)."""
    return _log_width(problem) * 16 + 4 if problem.sweeps else 0


def memory(problem, steps: int, every: int | None, loss_steps: int) -> dict:
    """This path's bytes: per step, whether rows are kept, and the peak (rows or States, checkpoints, scratch, loss
    positions)."""
    taped = steps if every is None else min(every, steps)
    keep = taped * keep_bytes_per_step(problem) <= (KEEP_BYTES if every is None else SEGMENT_KEEP_BYTES)
    state = 2 * problem.count * 12
    # the adjoint's rows (5, and 2 + 2 for a segment's end and start), a step run again (when not kept), a log and
    # each spring's inverse length and extension (8 B)
    scratch = ((0 if keep else 2 * _width(problem)) + 9) * problem.count * 12 + _log_bytes(problem) \
        + problem.spring_count * 8
    losses = max(loss_steps, 1) * problem.count * 24
    per_step = keep_bytes_per_step(problem) if keep else state
    checkpoints = 0 if every is None else (steps // every + 1) * state
    return {"bytes_per_step": per_step, "keeps_rows": keep,
            "peak_bytes": (taped + 1) * per_step + checkpoints + scratch + losses}


def _stand_ins(device) -> tuple:
    """Arrays the kernels are given but do not read or write in that run (limit springs, colour starts and
    1-row vec3 rows, a 1-wide sweep log): shared by every run on ``device``."""
    return _stand_ins_on(device.alias)


@functools.cache
def _stand_ins_on(device: str) -> tuple:
    log = diff_fused.SweepLog()
    log.moves = wp.zeros((1, 1), dtype=wp.vec3, device=device)
    log.springs = wp.zeros((1, 1), dtype=int, device=device)
    log.counts = wp.zeros(1, dtype=int, device=device)
    return (wp.zeros(1, dtype=wp.vec2i, device=device), wp.zeros(1, dtype=float, device=device),
            wp.zeros(2, dtype=int, device=device), wp.zeros((1, 1), dtype=wp.vec3, device=device), log,
            wp.zeros((1, 1), dtype=wp.vec2, device=device))


class FusedRun:
    """A Problem's run of ``steps`` steps with a LossPlan, forward and reverse, on the CPU (``fuses(problem)``)."""

    def __init__(self, problem, plan, steps: int):
        self.problem, self.plan, self.steps = problem, plan, steps
        model, device = problem.model, problem.device
        self.device, self.count = device, problem.count
        self.width = _width(problem)
        self._made = []  # the arrays from _empty: left for the next run at the end
        zeros = self._zeros
        stand_ins = _stand_ins(device)
        if problem.sweeps:
            limit = [model.limit_indices, model.limit_rest_length,
                     wp.array(model.limit_color_starts, dtype=int, device=device), problem.colour_count]
        else:  # stand-ins the kernels do not read without strain limiting
            limit = [*stand_ins[:3], 1]
        self.model_args = [problem.world_particles, problem.free, model.gravity, model.ground_enabled,
                           model.spring_indices, model.spring_rest_length, problem.spring_coefficient, *limit]
        p = problem.parameters
        self.control_args = [p["wind"], problem.pin_velocity]
        self.parameters = [p["stiffness"], p["damping"], problem.inv_mass, problem.drag, problem.floor,
                           p["ground_friction"]]
        self.constants = [problem.dt, 1.0 / problem.dt, problem.max_stretch or 1.0,
                          problem.iterations if problem.sweeps else 0]
        self.loss_steps = [t for t in plan.steps if t > 0]
        slots = np.full(steps + 1, -1, dtype=np.int32)
        slots[self.loss_steps] = np.arange(len(self.loss_steps), dtype=np.int32)
        self.slots, self.loss_slot = slots, wp.array(slots, dtype=int, device=device)
        self.loss_positions = wp.zeros((max(len(self.loss_steps), 1), self.count), dtype=wp.vec3, device=device,
                                       requires_grad=True)
        log_width = _log_width(problem)
        self.unused, self._no_log = stand_ins[3], stand_ins[4]  # never written: a log without strain limiting
        self._no_geometry = stand_ins[5]
        self.log_width = log_width
        self.step_scratch = self.unused  # a step run again (rows not kept): made on first use (_scratch)
        self.log_scratch = self._log(1, log_width)
        self.geometry_scratch = self._geometry(1)
        self._made = []  # the scratch above stays this run's
        self.adjoint = zeros(5)
        self._launches = {}  # kernel -> (recorded launch, its arguments): packed once, then changed ones set
        self._segment_buffers = None  # ((keep, steps), (rows, log, states)): reused by every segment of that length

    def _log(self, steps: int, width: int):
        if not self.problem.sweeps:
            return self._no_log
        log = diff_fused.SweepLog()
        log.moves = self._empty((steps, width), wp.vec3)
        log.springs = self._empty((steps, width), wp.int32)
        log.counts = wp.zeros(steps, dtype=int, device=self.device)
        return log

    def _empty(self, shape: tuple, dtype):
        """An array of ``shape`` this run writes before it reads; kept for the next run when this one ends."""
        array = _empty(shape, dtype, self.device)
        self._made.append(array)
        return array

    def _geometry(self, steps: int):
        """Each spring's (inverse length, extension) of ``steps`` steps, a row each."""
        return self._empty((steps, self.problem.spring_count), wp.vec2)

    def _launch(self, kernel, inputs: list, outputs: list) -> None:
        """``wp.launch(kernel, 1, inputs, outputs)``, packing only the arguments that changed since the last call."""
        arguments = [*inputs, *outputs]
        recorded = self._launches.get(kernel)
        if recorded is None:
            launch = wp.launch(kernel, 1, inputs, outputs, device=self.device, record_cmd=True)
            self._launches[kernel] = (launch, arguments)
        else:
            launch, last = recorded
            for index, value in enumerate(arguments):
                if value is not last[index]:
                    set_argument(launch, index, value, False)
                    last[index] = value
        launch.launch()

    def _zeros(self, rows: int):
        return wp.zeros((rows, self.count), dtype=wp.vec3, device=self.device)

    def _scratch(self) -> None:
        if self.step_scratch is self.unused:
            self.step_scratch = self._zeros(2 * self.width)

    def _forward(self, first: int, steps: int, x, v, keep: bool, state_every: int, segment: bool = False):
        """run_serial from State (x, v) at step ``first``: (rows, log, geometry, states) it wrote (unused ones
        1-row);
        ``segment``: a segment run again under checkpointing, into the buffers every segment reuses."""
        if not keep:
            self._scratch()
        rows, log, geometry, states = self.unused, self.log_scratch, self._no_geometry, self.unused
        if segment:
            key = (keep, steps)
            if self._segment_buffers is None or self._segment_buffers[0] != key:
                self._segment_buffers = (key, self._kept_buffers(steps) if keep else (
                    self.unused, self.log_scratch, self._no_geometry, self._states(steps)))
            rows, log, geometry, states = self._segment_buffers[1]
        elif keep:
            rows, log, geometry, _ = self._kept_buffers(steps)
        else:
            states = self._states(steps // state_every)
        self._launch(diff_fused.run_serial,
                     [*self.model_args, x, v, *self.control_args, *self.parameters, *self.constants, first, steps,
                      int(keep), state_every, self.loss_slot, self.step_scratch, self.log_scratch,
                      self.geometry_scratch],
                     [rows, log, geometry, states, self.loss_positions])
        return rows, log, geometry, states

    def _kept_buffers(self, steps: int):
        rows = self._empty(((steps + 1) * self.width, self.count), wp.vec3)
        return rows, self._log(steps + 1, self.log_width), self._geometry(steps + 1), self.unused

    def _states(self, count: int):
        return self._empty((2 * (count + 1), self.count), wp.vec3)

    def _reverse(self, first: int, steps: int, kept, keep: bool, end_adjoint, start_adjoint) -> None:
        if not keep:
            self._scratch()
        rows, log, geometry, states = kept
        p = self.problem.parameters
        gradients = [p["stiffness"].grad, p["damping"].grad, self.problem.inv_mass.grad, self.problem.drag.grad,
                     self.problem.floor.grad, p["ground_friction"].grad, p["wind"].grad]
        self._launch(diff_reverse.reverse_serial,
                     [*self.model_args, rows, log, geometry, states, *self.control_args, *self.parameters,
                      *self.constants, first, steps, int(keep), self.loss_slot, self.loss_positions.grad, end_adjoint,
                      self.step_scratch, self.log_scratch, self.geometry_scratch, self.adjoint],
                     [start_adjoint, *gradients])

    def __call__(self, x0, v0, every: int | None) -> np.ndarray:
        """Run from (x0, v0), fill the parameters' and derived arrays' ``.grad`` (and x0's, v0's); each world's loss."""
        problem, steps = self.problem, self.steps
        keep = memory(problem, steps, every, len(self.loss_steps))["keeps_rows"]
        self.loss_positions.grad.zero_()  # the losses' tape adds into it (a run before this one left its own)
        segment = steps if every is None else every
        # the whole run: its rows (or States); under checkpointing, the State of every k-th step
        kept = self._forward(0, steps, x0, v0, keep and every is None, 1 if every is None else segment)
        loss = wp.zeros(problem.world_count, dtype=float, device=self.device, requires_grad=True)
        tape = wp.Tape()
        with tape:
            for t in self.plan.steps:
                self.plan.apply(t, x0 if t == 0 else self.loss_positions[int(self.slots[t])], loss)
        value = loss.numpy().astype(np.float64)
        loss.grad.fill_(1.0)
        tape.backward()
        end_adjoint, start_adjoint = self._zeros(2), self._zeros(2)
        checkpoints = kept[3]
        for a in reversed(range(0, steps, segment)):
            b = min(a + segment, steps)
            if every is not None:  # run the segment again from its checkpoint, keeping its rows or States
                row = 2 * (a // segment)
                kept = self._forward(a, b - a, checkpoints[row], checkpoints[row + 1], keep, 1, segment=True)
            self._reverse(a, b - a, kept, keep, end_adjoint, start_adjoint)
            end_adjoint, start_adjoint = start_adjoint, end_adjoint
        wp.launch(diff_reverse.add_start_adjoint, self.count, [end_adjoint], [x0.grad, v0.grad], device=self.device,
                  record_tape=False)
        _leave(self._made)  # and hold none of them: a later call takes them (or others) again
        self._made, self._segment_buffers = [], None
        return value
