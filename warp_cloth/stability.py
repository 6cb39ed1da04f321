"""Stable time steps from the model: the stiffest spring mode and the damping, per integrator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError
from .materials import SPRING_TYPES

__all__ = ["IMPLICIT_AUTO_FACTOR", "IMPLICIT_AUTO_MAX", "StableStep", "auto_dt", "stable_step"]

# Where each scheme's stability region meets the imaginary axis (|omega dt| up to this) and the
# negative real axis (|c dt| up to this). Forward Euler never contains the imaginary axis.
_IMAGINARY_REACH = {"symplectic_euler": 2.0, "rk4": 2.0 * math.sqrt(2.0)}
_REAL_REACH = {"symplectic_euler": 2.0, "explicit_euler": 2.0, "forward_euler": 2.0, "rk4": 2.785}
# dt="auto" for implicit Euler: this many times the symplectic estimate, at most a 30 fps frame.
IMPLICIT_AUTO_FACTOR, IMPLICIT_AUTO_MAX = 10.0, 1.0 / 30.0


@dataclass(frozen=True)
class StableStep:
    """The largest stable step [s] an integrator should take on a model, and why.

    ``particle`` is the particle that sets it, ``limited_by`` "springs" or "damping",
    ``spring_types`` the share of that particle's stiffness by spring type, ``note`` a sentence.
    ``dt`` is ``inf`` for implicit Euler and 0 for forward Euler without damping.
    """

    dt: float
    integrator: str
    particle: int
    limited_by: str
    spring_types: dict
    note: str


def stable_step(model, integrator: str = "symplectic_euler") -> StableStep:
    """Gershgorin bounds per free particle i: omega^2 <= 2 sum k / m, damping rate <= 2 sum d / m.

    Symplectic Euler needs omega dt < 2 and c dt < 2; RK4 omega dt < 2.83; forward Euler grows every
    undamped mode, so only damping makes it stable: dt <= c / omega^2 = sum d / sum k for the
    stiffest mode (and it says so when there is no damping).
    """
    n = model.particle_count
    pairs = model.spring_pairs_host
    k_sum, d_sum = np.zeros(n), np.zeros(n)
    for end in (0, 1):  # bincount sums per particle like np.add.at, many times faster
        k_sum += np.bincount(pairs[:, end], weights=model.spring_stiffness_host, minlength=n)
        d_sum += np.bincount(pairs[:, end], weights=model.spring_damping_host, minlength=n)
    d_sum += model.drag.numpy()
    inv_mass = model.inv_mass_host.astype(np.float64)
    free = inv_mass > 0
    omega = np.sqrt(2.0 * k_sum * inv_mass)
    rate = 2.0 * d_sum * inv_mass
    if integrator in ("implicit_euler", "xpbd"):
        worst = int(np.argmax(np.where(free, omega, -1.0)))
        what = "backward Euler" if integrator == "implicit_euler" else "XPBD"
        return StableStep(math.inf, integrator, worst, "none", _type_shares(model, worst),
                          f"{what} is unconditionally stable; accuracy, not stability, limits its step")
    with np.errstate(divide="ignore", invalid="ignore"):
        if integrator in ("explicit_euler", "forward_euler"):
            by_springs = np.where(free & (k_sum > 0), d_sum / np.where(k_sum > 0, k_sum, 1.0), np.inf)
        elif integrator in _IMAGINARY_REACH:
            by_springs = np.where(free & (omega > 0), _IMAGINARY_REACH[integrator] / omega, np.inf)
        else:
            raise ConfigurationError(f"no stability estimate for integrator {integrator!r}")
        by_damping = np.where(free & (rate > 0), _REAL_REACH[integrator] / rate, np.inf)
    limit = np.minimum(by_springs, by_damping)
    worst = int(np.argmin(limit))
    dt = float(limit[worst])
    limited_by = "springs" if by_springs[worst] <= by_damping[worst] else "damping"
    shares = _type_shares(model, worst)
    if not math.isfinite(dt):
        note = "no springs and no damping on free particles: any step is stable"
    elif integrator in ("explicit_euler", "forward_euler") and dt == 0.0:
        note = ("forward Euler adds energy to every undamped oscillation: with no damping it is unstable at any "
                "step; use symplectic_euler, rk4 or implicit_euler, or add spring damping")
    else:
        main = max(shares, key=shares.get) if shares else "none"
        note = (f"particle {worst} sets it ({limited_by}; its stiffness is {100 * shares.get(main, 0):.0f}% "
                f"{main} springs)")
    return StableStep(dt, integrator, worst, limited_by, shares, note)


def _type_shares(model, particle: int) -> dict:
    """Share of one particle's attached stiffness by spring type."""
    pairs = model.spring_pairs_host
    attached = (pairs[:, 0] == particle) | (pairs[:, 1] == particle)
    total = float(model.spring_stiffness_host[attached].sum())
    if total <= 0.0:
        return {}
    shares = {}
    start = 0
    for spring_type, count in zip(SPRING_TYPES, model.spring_type_counts, strict=True):
        chosen = attached[start:start + count]
        k = float(model.spring_stiffness_host[start:start + count][chosen].sum())
        if k > 0:
            shares[spring_type] = k / total
        start += count
    return shares


def auto_dt(model, integrator: str, safety: float) -> float:
    """The step dt="auto" takes: ``safety`` x the estimate (implicit Euler: see IMPLICIT_AUTO_*)."""
    if integrator in ("implicit_euler", "xpbd"):
        reference = stable_step(model, "symplectic_euler").dt
        return min(IMPLICIT_AUTO_MAX, IMPLICIT_AUTO_FACTOR * reference) if math.isfinite(reference) \
            else IMPLICIT_AUTO_MAX
    estimate = stable_step(model, integrator)
    if estimate.dt == 0.0:
        raise ConfigurationError(f'dt="auto" has no stable step for {integrator}: {estimate.note}')
    return safety * estimate.dt if math.isfinite(estimate.dt) else IMPLICIT_AUTO_MAX
