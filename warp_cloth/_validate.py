"""Boundary checks that turn bad input into a ConfigurationError naming the argument."""

import math

import numpy as np

from .errors import ConfigurationError


def positive_float(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigurationError(f"{name} must be finite, got {number}")
    if number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigurationError(f"{name} must be {bound}, got {number}")
    return number


def finite_vector(name: str, value, length: int = 3) -> tuple:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be {length} numbers, got {value!r}") from None
    if array.shape != (length,):
        raise ConfigurationError(f"{name} must have {length} components, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ConfigurationError(f"{name} must be finite, got {tuple(array)}")
    return tuple(float(c) for c in array)


def finite_points(name: str, value, count: int | None = None) -> np.ndarray:
    """An (n, 3) float32 array with no NaN or inf; ``count`` fixes n."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be an (n, 3) array of numbers") from None
    if array.ndim != 2 or array.shape[1] != 3:
        raise ConfigurationError(f"{name} must have shape (n, 3), got {array.shape}")
    if count is not None and array.shape[0] != count:
        raise ConfigurationError(f"{name} must have {count} rows (one per particle), got {array.shape[0]}")
    bad = ~np.all(np.isfinite(array), axis=1)
    if bad.any():
        raise ConfigurationError(
            f"{name} holds NaN or inf at particle {int(np.argmax(bad))} ({int(bad.sum())} rows in all)"
        )
    return array.astype(np.float32)


def particle_indices(name: str, value, particle_count: int) -> np.ndarray:
    array = np.asarray(value).reshape(-1)
    if array.size and not np.issubdtype(array.dtype, np.integer):
        raise ConfigurationError(f"{name} must be integer particle indices, got dtype {array.dtype}")
    array = array.astype(np.int64)
    out_of_range = (array < 0) | (array >= particle_count)
    if out_of_range.any():
        raise ConfigurationError(
            f"{name} has index {int(array[out_of_range][0])} out of range: the cloth has "
            f"{particle_count} particles (valid indices 0..{particle_count - 1})"
        )
    return array
