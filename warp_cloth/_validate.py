"""Boundary checks that turn bad input into a ConfigurationError naming the argument.

``Spec`` is one typed value (kind, unit, range or choices, help) checked the same way from Python, a
scene file and the command line; warp_cloth.options builds every solver option from it.
"""

import difflib
import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError


def positive_float(name: str, value, *, allow_zero: bool = False) -> float:
    """``value`` as a float > 0 (``>= 0`` with ``allow_zero``); never a bool or a string."""
    return float(Spec(float, low=0.0, low_open=not allow_zero).check(name, _scalar(value)))


def check_bool(name: str, value) -> bool:
    """``value`` if it is True or False (not a string, not 0/1), else ConfigurationError naming ``name``."""
    return Spec(bool).check(name, value)


def check_int(name: str, value, low=None, high=None) -> int:
    """``value`` as an int in [low, high]; never a bool or a float (``1.0`` is refused, not truncated)."""
    return int(Spec(int, low=low, high=high).check(name, value))


def check_number(name: str, value, low=None, high=None, *, low_open: bool = False, high_open: bool = False,
                 unit: str = "") -> float:
    """``value`` as a finite float in its range; never a bool or a string."""
    spec = Spec(float, unit=unit, low=low, high=high, low_open=low_open, high_open=high_open)
    return float(spec.check(name, _scalar(value)))


def _scalar(value):
    """A 0-d numpy array as its scalar (``np.float32(1)`` and ``np.array(1.0)`` are numbers too)."""
    return value[()] if isinstance(value, np.ndarray) and value.ndim == 0 else value


def check_choice(name: str, value, choices) -> str:
    """``value`` if it is one of the strings ``choices``, else ConfigurationError with a close match."""
    return Spec(str, choices=tuple(choices)).check(name, value)


def check_text(name: str, value, *, empty: bool = False) -> str:
    """``value`` if it is a string (non-empty unless ``empty``): a label, not a number or None."""
    if not isinstance(value, str) or (not empty and not value):
        raise ConfigurationError(f"{name} must be a {'' if empty else 'non-empty '}string, got {value!r}")
    return value


def check_identifier(name: str, value) -> str:
    """``value`` if it is a plain identifier string (letters, digits, _)."""
    if not isinstance(value, str) or not value.isidentifier():
        raise ConfigurationError(f"{name} must be a plain identifier (letters, digits, _), got {value!r}")
    return value


def _numeric_array(name: str, value, what: str) -> np.ndarray:
    """``value`` as a float64 array, refusing strings, booleans and None elements (numpy would convert them)."""
    if isinstance(value, (str, bytes)) or value is None:
        raise ConfigurationError(f"{name} must be {what}, got {value!r}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be {what}, got {value!r}") from None
    if raw.dtype.kind in "iuf" and not isinstance(value, np.ndarray) and _holds_bool(value):
        raise ConfigurationError(f"{name} must be {what} (no booleans), got {value!r}")
    if raw.dtype.kind == "O":
        flat = raw.reshape(-1)
        if any(isinstance(v, (bool, np.bool_, str, bytes)) or v is None for v in flat):
            raise ConfigurationError(f"{name} must be {what} (no strings, booleans or None), got {value!r}")
    elif raw.dtype.kind not in "iuf":
        raise ConfigurationError(f"{name} must be {what}, got {value!r} (dtype {raw.dtype})")
    try:
        return np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be {what}, got {value!r}") from None


def _holds_bool(value) -> bool:
    """Whether a nested list or tuple holds a bool (numpy would read True as 1)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value)


def finite_vector(name: str, value, length: int = 3) -> tuple:
    array = _numeric_array(name, value, f"{length} numbers").reshape(-1)
    if array.shape != (length,):
        raise ConfigurationError(f"{name} must have {length} components, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ConfigurationError(f"{name} must be finite, got {tuple(array)}")
    return tuple(float(c) for c in array)


def finite_points(name: str, value, count: int | None = None) -> np.ndarray:
    """An (n, 3) float32 array with no NaN or inf; ``count`` fixes n."""
    array = _numeric_array(name, value, "an (n, 3) array of numbers")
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
    """Integer particle indices in 0..particle_count-1, shape (k,); floats and booleans are refused."""
    array = np.asarray(value).reshape(-1)
    if array.size and (array.dtype.kind == "b" or not np.issubdtype(array.dtype, np.integer)):
        raise ConfigurationError(f"{name} must be integer particle indices (not floats or booleans), "
                                 f"got {value!r} (dtype {array.dtype})")
    array = array.astype(np.int64)
    out_of_range = (array < 0) | (array >= particle_count)
    if out_of_range.any():
        raise ConfigurationError(
            f"{name} has index {int(array[out_of_range][0])} out of range: the cloth has "
            f"{particle_count} particles (valid indices 0..{particle_count - 1})"
        )
    return array


# --- typed values: one check for Python, scene files and the command line -----------------------------------
NONE_WORD = "none"
"""How TOML (which has no null) and the command line write Python's None."""


@dataclass(frozen=True)
class Spec:
    """A typed value: its kind, unit, range or choices and one line of help.

    ``check(name, value)`` takes a Python or TOML value and returns it normalised (ints as float for a
    float kind) or raises ConfigurationError naming ``name`` as the user wrote it; ``parse(name, text)``
    reads command-line text the same way. A boolean is only True or False (``true``/``false`` as text),
    never a string or 0/1; an integer only an int, never a bool or a float; every number is finite and
    inside [low, high] (``low_open``/``high_open`` exclude the bound); a string one of ``choices`` (any
    string when there are none).
    ``words`` are strings allowed besides the kind (``"auto"``); ``nullable`` allows None, which TOML
    and the command line write ``"none"``.
    """

    kind: type
    help: str = ""
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    words: tuple = ()
    nullable: bool = False

    def bounds(self) -> str:
        """The range as text: "> 0", ">= 1", "in (0, 1]", "" when unbounded."""
        low = None if self.low is None else f"{self.low:g}"
        high = None if self.high is None else f"{self.high:g}"
        if low is not None and high is not None:
            return f"in {'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"
        if low is not None:
            return f"{'>' if self.low_open else '>='} {low}"
        if high is not None:
            return f"{'<' if self.high_open else '<='} {high}"
        return ""

    def describe(self) -> str:
        """What a valid value is, in words: 'a number > 0 [s], or "auto"'."""
        unit = f" [{self.unit}]" if self.unit else ""
        if self.kind is bool:
            text = "true or false"
        elif self.kind is str:
            text = "one of " + ", ".join(repr(c) for c in self.choices) if self.choices else "a string"
        else:
            bounds = self.bounds()
            text = ("an integer" if self.kind is int else "a number") + (f" {bounds}" if bounds else "") + unit
        extras = [repr(w) for w in self.words] + ([repr(NONE_WORD)] if self.nullable else [])
        return text + "".join(f", or {extra}" for extra in extras)

    def _wrong(self, name: str, value) -> ConfigurationError:
        return ConfigurationError(f"{name} must be {self.describe()}, got {value!r} ({type(value).__name__})")

    def check(self, name: str, value):
        """``value`` if valid for this spec (numbers as int or float), else ConfigurationError naming ``name``."""
        if value is None or (self.nullable and isinstance(value, str) and value == NONE_WORD):
            if self.nullable:
                return None
            raise self._wrong(name, value)
        if isinstance(value, str) and value in self.words:
            return value
        is_bool = isinstance(value, (bool, np.bool_))
        if self.kind is bool:
            if is_bool:
                return bool(value)
            raise self._wrong(name, value)
        if self.kind is str:
            if not isinstance(value, str):
                raise self._wrong(name, value)
            if self.choices and value not in self.choices:
                raise ConfigurationError(f"{name} must be {self.describe()}, got {value!r}"
                                         + did_you_mean(value, self.choices))
            return value
        numeric = (int, np.integer) if self.kind is int else (int, float, np.integer, np.floating)
        if is_bool or not isinstance(value, numeric):
            raise self._wrong(name, value)
        number = int(value) if self.kind is int else float(value)
        if not math.isfinite(number):
            raise ConfigurationError(f"{name} must be finite ({self.describe()}), got {number}")
        too_low = self.low is not None and (number <= self.low if self.low_open else number < self.low)
        too_high = self.high is not None and (number >= self.high if self.high_open else number > self.high)
        if too_low or too_high:
            unit = f" [{self.unit}]" if self.unit else ""
            raise ConfigurationError(f"{name} must be {self.bounds()}{unit}, got {number:g}")
        return number

    def parse(self, name: str, text: str):
        """Command-line ``text`` read as this spec's kind (``true``/``false``, ``none``, ...), then checked."""
        text = text.strip()
        if self.nullable and text == NONE_WORD:
            return None
        if text in self.words:
            return text
        if self.kind is bool:
            if text in ("true", "false"):
                return text == "true"
        elif self.kind is int:
            if re.fullmatch(r"[+-]?[0-9]+", text):
                return self.check(name, int(text))
        elif self.kind is float:
            try:
                number = float(text)
            except ValueError:
                pass
            else:
                return self.check(name, number)
        else:
            return self.check(name, text)
        raise ConfigurationError(f"{name} must be {self.describe()}, got {text!r}")

    def format(self, value) -> str:
        """``value`` written as the command line and TOML write it (true, none, 0.001, auto)."""
        if value is None:
            return NONE_WORD
        if isinstance(value, bool):
            return "true" if value else "false"
        return f"{value:g}" if isinstance(value, float) else str(value)


def did_you_mean(value: str, choices) -> str:
    """"; did you mean 'x'?" with the closest of ``choices`` to ``value``, or "" when none is close. A choice
    that ``value`` begins (``--fast`` for ``--fast-math``) comes first: the shortest such."""
    names = [str(c) for c in choices]
    prefixed = sorted((c for c in names if c.startswith(value) and len(value) >= 3), key=len)
    close = prefixed[:1] or difflib.get_close_matches(value, names, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""
