"""An extremes sweep with nothing silent: a tiny cloth for every integrator, stiffness x particle mass x dt
(coarse, both ends of each range), with and without strain limiting, forced past the stable-step check.

Each run must either stay within its contract (checked here independently of warp_cloth.health: a
finite state, strain within (1 + tolerance) tau when limiting, no speed that gravity cannot explain)
or say that it did not: HealthViolation, SimulationDiverged or ConfigurationError.
"""

import dataclasses
import itertools

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.health import HealthViolation

INTEGRATORS = ("symplectic_euler", "explicit_euler", "rk4", "implicit_euler", "xpbd")
STIFFNESS = (1e-3, 1e2, 1e6)  # N/m
MASS = (1e-5, 1e-2, 10.0)  # kg per particle
# dt [s] -> (fps, duration): two frames each, so that a run is a few hundred steps at most
STEPS = {1e-5: (1000.0, 0.002), 1e-3: (100.0, 0.02), 0.1: (10.0, 0.2)}
TAU = 0.1
G = 9.81


def _scene(k, mass):
    material = dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=k, k_shear=k, k_bending=0.1 * k)
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.05, material=material, origin=(0.0, 0.0, 1.0), particle_mass=mass)
    scene = wc.Scene(cloth)
    scene.pin([0, 3])
    return scene


def _outcome(integrator, k, mass, dt, strain_limit, device="cpu"):
    """'ok', or the name of the library's error that reported the run."""
    fps, duration = STEPS[dt]
    scene = _scene(k, mass)
    try:
        sim = wc.Simulator(scene, device=device, integrator=integrator, dt=dt, force=True, strain_limit=strain_limit,
                           on_violation="raise")
        result = sim.run(duration, fps)
    except (HealthViolation, wc.SimulationDiverged, wc.ConfigurationError) as error:
        return type(error).__name__
    # The run says it kept its contract: check that independently.
    x, v = sim.positions().astype(np.float64), sim.velocities().astype(np.float64)
    where = f"{integrator} k={k:g} m={mass:g} dt={dt:g} tau={strain_limit}"
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)), f"silent non-finite state: {where}"
    if strain_limit is not None:
        strain = scene.cloth.strain(x, ("structural", "shear")).max()
        bound = (1.0 + sim.health.strain_tolerance) * strain_limit + 1e-6
        assert strain <= bound, f"silent strain {strain:.3g} against tau: {where}"
    # Nothing drives this cloth: gravity explains at most g t of speed, the oscillation bound a little more.
    speed = np.linalg.norm(v, axis=1).max()
    assert speed <= G * duration + sim.health.max_oscillation, f"silent speed {speed:.3g} m/s: {where}"
    assert result.metrics["health"]["ok"] and result.metrics["health"]["steps"] == result.metrics["steps"]
    return "ok"


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_no_silent_outcome(device, integrator):
    outcomes = {}
    for k, mass, dt, tau in itertools.product(STIFFNESS, MASS, STEPS, (TAU, None)):
        outcomes[(k, mass, dt, tau)] = _outcome(integrator, k, mass, dt, tau, device)
    # the sweep reaches both kinds of outcome: gentle corners run clean, harsh ones are reported
    assert outcomes[(1e2, 1e-2, 1e-5, TAU)] == "ok"
    assert set(outcomes.values()) - {"ok"}, f"{integrator}: nothing reported anywhere in the sweep"
