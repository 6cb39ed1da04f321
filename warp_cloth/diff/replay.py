"""Kernels launched once per step with a few arguments changing: packed once, replayed, adjoints on the tape.

``wp.launch`` packs every argument of every launch, and a tape packs them again (with their
gradients) for the backward pass; for a small cloth that Python work is most of a step. A
``Replayed`` kernel records its forward and adjoint launches once (``record_cmd``) and, per call,
sets only the arguments that change (the step's State arrays); the backward launch is recorded on
the tape as one callable that sets the same arrays and their gradients, then launches the adjoint.
"""

from __future__ import annotations

import warp as wp

__all__ = ["Replayed", "set_argument"]


def set_argument(launch, index: int, value, adjoint: bool) -> None:
    """Set one argument of a recorded launch: an array by its packed form, skipping Warp's type checks (the
    recorded launch already holds an array of that type there), anything else as Warp packs it."""
    if isinstance(value, wp.array):
        launch.set_param_at_index_from_ctype(index, value.__ctype__(), adjoint=adjoint)
    else:
        launch.set_param_at_index(index, value, adjoint=adjoint)


def _gradient(value):
    return value.grad if isinstance(value, wp.array) else None


class Replayed:
    """``kernel`` over ``dim`` threads with ``inputs`` and ``outputs`` (the first call's), to be replayed.

    Args of ``__call__``: ``tape`` (a wp.Tape to record the adjoint on, or None), ``before_backward``
    (called first when the adjoint runs: to refill scratch inputs), and the changed arguments by
    name; every other argument keeps its recorded value. Arrays named in a call must
    carry gradients when ``tape`` is given.
    """

    def __init__(self, kernel, dim, inputs: list, outputs: list, device):
        self.index = {arg.label: i for i, arg in enumerate(kernel.adj.args)}
        self.forward = wp.launch(kernel, dim, inputs, outputs, device=device, record_cmd=True)
        self._inputs, self._outputs, self._device, self._dim, self._kernel = inputs, outputs, device, dim, kernel
        self._adjoint = None

    def _adjoint_launch(self):
        """The adjoint launch, recorded on first use with the fixed arguments' gradients."""
        if self._adjoint is None:
            self._adjoint = wp.launch(
                self._kernel, self._dim, self._inputs, self._outputs,
                adj_inputs=[_gradient(a) for a in self._inputs], adj_outputs=[_gradient(a) for a in self._outputs],
                adjoint=True, device=self._device, record_cmd=True)
        return self._adjoint

    def __call__(self, tape, before_backward=None, **changed) -> None:
        index = self.index
        forward = self.forward
        for name, value in changed.items():
            set_argument(forward, index[name], value, False)
        forward.launch()
        if tape is None:
            return
        adjoint = self._adjoint_launch()

        def backward():
            if before_backward is not None:
                before_backward()
            for name, value in changed.items():
                set_argument(adjoint, index[name], value, False)
                if isinstance(value, wp.array):
                    set_argument(adjoint, index[name], value.grad, True)  # None (no gradient) packs a null array
            adjoint.launch()

        tape.record_func(backward, [v for v in changed.values() if isinstance(v, wp.array) and v.requires_grad])
