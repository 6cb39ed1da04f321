"""Single against double precision on the paper's hanging experiment."""

import numpy as np
from reference64 import DoublePrecisionReference

import warp_cloth as wc
from warp_cloth.experiments import seed_hanging_scene

# Chosen from the measured difference (benchmarks/precision.py): float32 rounding grows to 4.2 mm
# while the cloth falls and buckles (t = 1.1 s), then both runs settle to one rest shape (0.15 mm).
DURING_FALL_TOLERANCE = 1.0e-2  # [m], max over particles and steps
AT_REST_TOLERANCE = 5.0e-4  # [m], max over particles after 4 s


def test_float32_simulator_stays_within_tolerance_of_a_float64_twin(device):
    scene = seed_hanging_scene()
    sim = wc.Simulator(scene, dt=1e-3, strain_limit=0.1, device=device)
    reference = DoublePrecisionReference(sim.model, scene.cloth.positions, dt=1e-3, strain_limit=0.1,
                                         iterations=sim.solver.strain_limit_iterations)
    worst = 0.0
    for step in range(1, 4001):
        sim.step(1)
        reference.step()
        if step % 50 == 0:
            worst = max(worst, float(np.abs(sim.positions() - reference.x).max()))
    at_rest = float(np.abs(sim.positions() - reference.x).max())
    assert 0.0 < worst < DURING_FALL_TOLERANCE  # nonzero: the twin is really float64
    assert at_rest < AT_REST_TOLERANCE
    assert np.array_equal(sim.positions()[scene.pinned], scene.cloth.positions[scene.pinned])
