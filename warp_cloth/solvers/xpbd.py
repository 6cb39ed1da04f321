"""XPBD: springs as compliant distance constraints, solved colour by colour (Gauss-Seidel)."""

from __future__ import annotations

import itertools

import numpy as np
import warp as wp

from .._coloring import color_springs, interleave_by_colour
from ..errors import ConfigurationError
from ..kernels import xpbd
from ..model import Control, Model, State
from .base import Solver

__all__ = ["XPBDSolver"]


class XPBDSolver(Solver):
    """XPBD: each spring a compliant distance constraint (compliance 1/k, XPBD damping), Gauss-Seidel by colour.

    Args (beyond Solver's):
        xpbd_iterations: sweeps over all springs per step. Few sweeps leave the cloth softer than
            its springs say; the step itself never limits stability.
        serial: all sweeps in one single-thread launch (None: on the CPU) or a launch per colour
            and sweep (the GPU's way); the same updates in the same order.

    Every spring type is a constraint (bending too). Colours come from one world and repeat in
    every world, so a batched world is solved in the same order as alone.
    """

    integrator = "xpbd"

    def __init__(self, model: Model, *, xpbd_iterations: int = 8, serial: bool | None = None, **options):
        if isinstance(xpbd_iterations, bool) or not isinstance(xpbd_iterations, int) or xpbd_iterations < 1:
            raise ConfigurationError(f"xpbd_iterations must be an integer >= 1, got {xpbd_iterations!r}")
        super().__init__(model, **options)
        self.iterations = xpbd_iterations
        self.serial = model.device.is_cpu if serial is None else bool(serial)
        n, m = model.world_particles, model.world_springs
        world_pairs = model.spring_pairs_host[:m]
        colours = color_springs(world_pairs, n)
        every = np.arange(m)
        rows, starts = interleave_by_colour([(every + w * m, colours) for w in range(model.world_count)])
        device = model.device
        rest = model.spring_rest_length.numpy()
        # [pairs, rest length, stiffness, damping], ordered by colour
        self._constraints = [
            wp.array(model.spring_pairs_host[rows], dtype=wp.vec2i, device=device),
            wp.array(rest[rows], dtype=float, device=device),
            wp.array(model.spring_stiffness_host[rows], dtype=float, device=device),
            wp.array(model.spring_damping_host[rows], dtype=float, device=device),
        ]
        self._lambdas = wp.zeros(len(rows), dtype=float, device=device)
        self._color_starts = starts

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        particles, springs, lambdas = self.model.particles, self._constraints, self._lambdas
        plan = [xpbd.predict_xpbd(particles, state_in.x, state_in.v, control.inputs, dt, state_out.x, state_out.v,
                                  record=True)]
        # The step's start (state_in.x, untouched by the step) is XPBD's previous position.
        if self.serial:
            plan.append(xpbd.solve_xpbd_in_order(springs, state_in.x, control.inv_mass, dt, self.iterations, lambdas,
                                                 state_out.x, record=True))
        else:
            plan.append(lambdas.zero_)
            for _iteration in range(self.iterations):
                for begin, end in itertools.pairwise(self._color_starts):
                    plan.append(xpbd.solve_xpbd_color(springs, state_in.x, control.inv_mass, dt, begin, end,
                                                      lambdas, state_out.x, record=True))
        plan.append(xpbd.finish_xpbd(particles, state_in.x, control.inputs, dt, state_out.x, state_out.v,
                                     record=True))
        return plan
