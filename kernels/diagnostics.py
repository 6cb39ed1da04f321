"""Cheap whole-state checks, run once per frame: is anything non-finite or running away?"""

import warp as wp

from .launch import launch

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})

# Stand-in magnitude for a non-finite value, so that atomic_max sees it.
NON_FINITE = 1.0e30


@wp.kernel
def measure_state_extremes(
    # State in:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    # Out: [max |x| m, max |v| m/s], reset to 0 by the caller
    extremes: wp.array(dtype=float),
):
    """Fold each particle's |x| and |v| (non-finite ones as NON_FINITE) into ``extremes`` by atomic max."""
    i = wp.tid()
    position = wp.length(x[i])
    speed = wp.length(v[i])
    # NaN fails every comparison, so "not <=" catches it.
    if not (position <= NON_FINITE):
        position = NON_FINITE
    if not (speed <= NON_FINITE):
        speed = NON_FINITE
    wp.atomic_max(extremes, 0, position)
    wp.atomic_max(extremes, 1, speed)


def measure_extremes(x: wp.array, v: wp.array, extremes: wp.array, *, record: bool = False):
    """Fold max |x| and max |v| into ``extremes`` (zeroed by the caller) (``measure_state_extremes``)."""
    return launch(measure_state_extremes, x.shape[0], [x, v], [extremes], x.device, record)
