"""All warp-cloth exceptions."""

__all__ = ["ConfigurationError", "SimulationDiverged", "WarpClothError"]


class WarpClothError(Exception):
    """Base class of every error warp-cloth raises on purpose."""


class ConfigurationError(WarpClothError, ValueError):
    """A bad argument or scene description; the message names the argument and what to do."""


class SimulationDiverged(WarpClothError, RuntimeError):
    """The state became non-finite or ran away.

    Attributes: ``step`` (substeps taken), ``time`` [s], ``particle`` (worst particle index),
    ``suggested_dt`` [s] (a step that should be stable for this model).
    """

    def __init__(self, message: str, *, step: int, time: float, particle: int, suggested_dt: float):
        super().__init__(message)
        self.step = step
        self.time = time
        self.particle = particle
        self.suggested_dt = suggested_dt
