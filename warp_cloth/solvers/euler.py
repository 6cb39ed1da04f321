"""Symplectic and forward Euler: one fused kernel per step (``kernels.integrate.integrate_euler``); on the CPU,
for a small cloth, whole runs of steps in one launch (``fused.FusedSteps``, ``kernels.fused_step``)."""

from __future__ import annotations

from ..errors import ConfigurationError
from ..kernels import forces, integrate, tile_springs
from ..model import Control, Model, State
from .base import EULER_INTEGRATORS, INTEGRATORS, Solver
from .fused import FusedSteps, check_fused

__all__ = ["EulerSolver"]


class EulerSolver(Solver):
    """Symplectic (the seed paper's equation 3) or forward Euler, one fused kernel per step.

    Args (beyond Solver's):
        integrator: "symplectic_euler" or "explicit_euler" ("forward_euler").
        serial: run the spring pass as one thread visiting particles in order, each spring
            evaluated once (fastest on a CPU), or one thread per particle gathering its springs
            (the GPU's way). None picks serial on the CPU and parallel on CUDA. Both give the
            same physics; the sum order differs, so results agree to float rounding.
        fast_math: compile the parallel spring pass with CUDA fast math (approximate square root
            and division, denormals flushed): faster on a GPU, forces differ at float rounding.
            No effect on the CPU.
        grid_stride: launch the parallel spring pass with Warp's grid-stride loop (True) or one
            thread per item (False, less overhead per thread): a benchmark switch.
        fused: on the CPU, run steps through one single-thread launch (``fused.FusedSteps``: the same
            passes, bitwise the same results); True refuses a setup it cannot run, None ("auto") fuses
            where it can and the cloth has at most ``fused.FUSED_MAX_PARTICLES`` particles.
    """

    def __init__(self, model: Model, *, integrator: str = "symplectic_euler", serial: bool | None = None,
                 fast_math: bool = False, grid_stride: bool = True, fused: bool | None = None, **options):
        if integrator not in EULER_INTEGRATORS:
            raise ConfigurationError(f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}")
        super().__init__(model, **options)
        # spring_kernel="lattice_tiles": the parallel lattice pass from shared-memory tiles (kernels.tile_springs).
        self.tiles = options.get("spring_kernel") == "lattice_tiles"
        if self.tiles and serial:
            raise ConfigurationError("spring_kernel='lattice_tiles' is a parallel pass: leave serial unset or False")
        self.fast_math = bool(fast_math)
        self.grid_stride = bool(grid_stride)
        self.integrator = integrator
        self.serial = model.device.is_cpu and not self.tiles if serial is None else bool(serial)
        self._force_accumulator = self._scratch() if self.serial else None
        self._use_old_velocity = EULER_INTEGRATORS[integrator]
        # The serial pass's forward rows, each row's values side by side (built once; the Model's
        # rows never change in a run). The lattice needs none.
        self._forward_rows = forces.pack_csr_springs(model.forward) if self.serial and not self.use_lattice else None
        self.fused = FusedSteps(self) if check_fused(self, fused) else None
        """The fused CPU steps (fused.FusedSteps), or None where each step replays its recorded plan."""

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """Advance one step of ``dt`` seconds from ``state_in`` into ``state_out`` (fused where ``self.fused``)."""
        if self.fused is not None:
            self.fused.step(state_in, state_out, control, dt)
        else:
            super().step(state_in, state_out, control, dt)

    def advance(self, states: list, control: Control, dt: float, substeps: int) -> None:
        """``Solver.advance``; fused, a run of steps is one launch (more only where self-contact lists are rebuilt)."""
        if self.fused is not None:
            self.fused.advance(states, control, dt, substeps)
        else:
            super().advance(states, control, dt, substeps)

    def _record(self, state_in: State, state_out: State, control: Control, dt: float) -> list:
        model = self.model
        if self.tiles:
            return [tile_springs.integrate_euler_tiles(
                model.lattice_springs, model.particles, state_in.x, state_in.v, control.inputs, dt,
                self._use_old_velocity, state_out.x, state_out.v, fast_math=self.fast_math, record=True)]
        # The serial pass scatters each spring from its lower-index end: CSR rows of forward springs.
        springs = self._forward_rows if self._forward_rows is not None else self._springs()
        return [integrate.integrate_euler(
            springs, model.particles, state_in.x, state_in.v, control.inputs, dt, self._use_old_velocity,
            state_out.x, state_out.v, force_accumulator=self._force_accumulator, fast_math=self.fast_math,
            grid_stride=self.grid_stride, record=True)]
