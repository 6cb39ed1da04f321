"""Classic fourth-order Runge-Kutta: four acceleration passes, three stage updates and a finish per step."""

from __future__ import annotations

from ..kernels import rk4
from ..model import Control, Model, State
from .base import Solver

__all__ = ["RK4Solver"]


class RK4Solver(Solver):
    """Classic fourth-order Runge-Kutta on positions and velocities (four force passes per step)."""

    integrator = "rk4"

    def __init__(self, model: Model, **options):
        super().__init__(model, **options)
        self._stage_x = self._scratch()
        self._stage_v = self._scratch()
        self._acceleration = self._scratch()
        self._sum_v = self._scratch()
        self._sum_a = self._scratch()

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        springs, particles, c = self._springs(), self.model.particles, control.inputs
        x0, v0, a = state_in.x, state_in.v, self._acceleration
        sums = [self._sum_v, self._sum_a]
        plan = []
        stage_x, stage_v = x0, v0
        for weight, first, h in ((1.0, 1, 0.5 * dt), (2.0, 0, 0.5 * dt), (2.0, 0, dt)):
            plan.append(rk4.eval_accelerations(springs, particles, stage_x, stage_v, c, a, record=True))
            plan.append(rk4.advance_rk4(x0, v0, stage_v, a, c, weight, first, h, *sums, self._stage_x,
                                        self._stage_v, record=True))
            stage_x, stage_v = self._stage_x, self._stage_v
        plan.append(rk4.eval_accelerations(springs, particles, stage_x, stage_v, c, a, record=True))
        plan.append(rk4.finish_rk4_step(particles, x0, v0, c, *sums, stage_v, a, dt, state_out.x, state_out.v,
                                        record=True))
        return plan
