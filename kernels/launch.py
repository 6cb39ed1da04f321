"""How the wrappers beside each kernel launch it: now, or recorded for replay; never for a zero count.

Also the compile-time variants of a kernel: a generic kernel's overload for concrete argument
types (a spring topology), and builds with CUDA fast math or without Warp's grid-stride loop,
each made once and cached (as MuJoCo Warp's ``@cache_kernel``).
"""

import warp as wp


def launch(kernel: wp.Kernel, dim, inputs: list, outputs: list, device, record: bool = False):
    """Launch ``kernel`` over ``dim`` threads; with ``record``, return a zero-argument callable replaying it.

    A zero count (``dim == 0``) launches nothing and returns None; so does a launch made now.
    """
    if dim == 0:
        return None
    command = wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, record_cmd=record)
    return command.launch if record else None


_VARIANTS: dict = {}


def variant(kernel: wp.Kernel, arg_types: dict | None = None, *, fast_math: bool = False,
            grid_stride: bool = True) -> wp.Kernel:
    """``kernel`` as compiled for one case, made once.

    arg_types: for a generic kernel, its ``{parameter: concrete type}`` (e.g. the spring struct).
    fast_math: approximate square root and division, denormals flushed to zero (CUDA only; the
        CPU build is unchanged). grid_stride=False: one thread per launched item, no grid-stride
        loop (less per-thread overhead). Either builds the kernel in a module of its own.
    """
    build = (kernel.key, bool(fast_math), bool(grid_stride))
    base = kernel
    if fast_math or not grid_stride:
        base = _VARIANTS.get(build)
        if base is None:
            name = kernel.key + ("_fast_math" if fast_math else "") + ("" if grid_stride else "_lean")
            base = wp.kernel(kernel.func, name=name, module="unique", grid_stride=grid_stride,
                             module_options={"fast_math": bool(fast_math), "enable_backward": False})
            # Every overload the original declares, now: adding one after the module has loaded would
            # rebuild it under launches already recorded from it.
            for overload in list(kernel.overloads.values()):
                wp.overload(base, [arg.type for arg in overload.adj.args])
            _VARIANTS[build] = base
    if not arg_types:
        return base
    return wp.overload(base, arg_types)
