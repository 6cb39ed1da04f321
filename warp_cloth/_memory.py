"""Memory estimates checked before allocation: refuse a cloth or model that cannot fit, with the numbers.

A rough but conservative model (it over-estimates): a lattice cloth has about 6 springs per particle
(structural, shear and bending along both axes), a mesh cloth about the same. On the host, building a
cloth keeps positions (float64 and float32), masses, areas, faces and the spring pairs, plus the
temporaries numpy makes on the way (index grids, int64 pairs before their int32 copy): at most
``HOST_BYTES_PER_PARTICLE`` per particle and ``HOST_BYTES_PER_SPRING`` per spring. On the device a
Model with its two States and Control holds, per particle and world, positions, velocities (two
States), masses, inverse masses, drag areas, pin velocities and scratch (``DEVICE_BYTES_PER_PARTICLE``),
and per spring every layout: the pair list, the CSR adjacency (both directions), the forward CSR, the
strain-limit set, each with rest length, stiffness and damping (``DEVICE_BYTES_PER_SPRING``).

Measured on the CPU for a 1000 x 1000 grid: building the cloth peaks at 244 MB of numpy arrays
(the estimate says 783 MB); building its Model peaks at 657 MB of numpy arrays on the host, and a
Model is checked against host plus device estimates together (1662 MB) when its device is the CPU.

The available memory is the host's physical RAM that is free (``psutil`` when installed, else
``os.sysconf``), and for CUDA the device's free memory (``wp.get_device(...).free_memory``). Where it
cannot be read nothing is refused.
"""

from __future__ import annotations

import functools
import os

from .errors import ConfigurationError

__all__ = [
    "DEVICE_BYTES_PER_PARTICLE", "DEVICE_BYTES_PER_SPRING", "HOST_BYTES_PER_PARTICLE", "HOST_BYTES_PER_SPRING",
    "available_device_bytes", "available_host_bytes", "check_cloth_fits", "check_model_fits", "device_bytes",
    "host_bytes",
]

HOST_BYTES_PER_PARTICLE = 400  # float64/float32 positions, masses, areas, faces, index grids, temporaries
HOST_BYTES_PER_SPRING = 64     # int64 pairs before the int32 copy, concatenations, rest lengths
DEVICE_BYTES_PER_PARTICLE = 160
DEVICE_BYTES_PER_SPRING = 120
SPRINGS_PER_PARTICLE = 6       # a lattice: 2 structural + 2 shear + 2 bending per particle


def host_bytes(particles: int, springs: int | None = None) -> int:
    """Bytes [B] building a cloth of ``particles`` (and ``springs``, default 6 per particle) needs on the host."""
    springs = SPRINGS_PER_PARTICLE * particles if springs is None else springs
    return HOST_BYTES_PER_PARTICLE * particles + HOST_BYTES_PER_SPRING * springs


def device_bytes(particles: int, springs: int, worlds: int = 1) -> int:
    """Bytes [B] a Model of ``worlds`` copies of a cloth, with its States and Control, needs on its device."""
    return worlds * (DEVICE_BYTES_PER_PARTICLE * particles + DEVICE_BYTES_PER_SPRING * springs)


@functools.cache
def _psutil():
    """The psutil module, or None where it is not installed (looked up once: a failed import costs ~0.5 ms a time)."""
    try:
        import psutil
    except ImportError:
        return None
    return psutil


def available_host_bytes() -> int | None:
    """Free (available) physical memory of this host [B], or None when it cannot be read."""
    psutil = _psutil()
    if psutil is not None:
        return int(psutil.virtual_memory().available)
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def available_device_bytes(device) -> int | None:
    """Free memory [B] of a Warp CUDA device, None for the CPU (the host's RAM counts there) or when unknown."""
    if not getattr(device, "is_cuda", False):
        return None
    free = getattr(device, "free_memory", None)
    return int(free) if free else None


def _gib(count: int) -> str:
    return f"{count / 2**30:.3g} GiB"


def _refuse(what: str, needed: int, available: int, where: str, advice: str) -> None:
    if available is not None and needed > available:
        raise ConfigurationError(f"{what} needs about {_gib(needed)} of {where} memory and {_gib(available)} is "
                                 f"available; {advice}")


def check_cloth_fits(what: str, particles: int, springs: int | None = None, *, available: int | None = -1) -> None:
    """Refuse, before allocating, a cloth whose host memory estimate exceeds the available RAM.

    ``available`` [B] overrides the measured free RAM (for tests); -1 measures it.
    """
    free = available_host_bytes() if available == -1 else available
    _refuse(what, host_bytes(particles, springs), free, "host", "use fewer particles (a larger spacing)")


def check_model_fits(particles: int, springs: int, worlds: int, device, *, available: int | None = -1) -> None:
    """Refuse, before allocating, a Model that its device (or the host) cannot hold.

    Building a Model makes numpy copies of every world on the host (``host_bytes``) and Warp arrays
    on the device (``device_bytes``). On the CPU both live in RAM and are compared, summed, with the
    available RAM; on CUDA the device part is compared with the device's free memory. ``particles``
    and ``springs`` are one world's; ``available`` [B] overrides the measured memory (tests), -1 measures.
    """
    cuda = getattr(device, "is_cuda", False)
    what = f"a Model of {worlds} world(s) x {particles} particles and {springs} springs"
    on_device = device_bytes(particles, springs, worlds)
    on_host = host_bytes(particles * worlds, springs * worlds)
    if cuda:
        free = available_device_bytes(device) if available == -1 else available
        _refuse(what, on_device, free, "device", "use fewer worlds or particles, or another device")
        _refuse(what, on_host, available_host_bytes() if available == -1 else None, "host",
                "use fewer worlds or particles")
    else:
        free = available_host_bytes() if available == -1 else available
        _refuse(what, on_host + on_device, free, "host", "use fewer worlds or particles")
