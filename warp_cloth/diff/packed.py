"""Many small arrays as views of one: one allocation (and one gradient's) instead of one per array.

A Problem is made on every ``value_and_grad`` call, and on the CPU each Warp array costs tens of
microseconds to make (a gradient as much again): for a small cloth its arrays cost as much as the
run. Views of one array hold the same float32s, so every result is the same to the bit.
"""

from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["packed", "zeros_packed"]


def packed(values: dict, dtype, device, requires_grad: bool) -> dict:
    """name -> a view of one array holding each entry of ``values`` (rows of float32, 3 wide for ``wp.vec3``) in
    turn, with ``requires_grad`` (its gradient a view of the one gradient array)."""
    width = (3,) if dtype is wp.vec3 else ()
    parts = [np.asarray(v, dtype=np.float32).reshape(-1, *width) for v in values.values()]
    parts.append(np.zeros((1, *width), dtype=np.float32))  # a spare entry: Warp refuses an empty slice at the end
    whole = wp.array(np.concatenate(parts), dtype=dtype, device=device, requires_grad=requires_grad)
    return _views(whole, values, [len(part) for part in parts[:-1]])


def zeros_packed(sizes: dict, device) -> dict:
    """name -> a view of one float array of zeros (with requires_grad) of ``sizes[name]`` entries."""
    whole = wp.zeros(sum(sizes.values()) + 1, dtype=float, device=device, requires_grad=True)
    return _views(whole, sizes, list(sizes.values()))


def _views(whole: wp.array, names, lengths: list) -> dict:
    starts = np.cumsum([0, *lengths]).tolist()
    return {name: whole[begin:end] for name, begin, end in zip(names, starts, starts[1:], strict=False)}
