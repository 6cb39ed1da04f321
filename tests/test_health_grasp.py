"""Health around a gripper's grasp at dt = 0.5 ms: the grasp (a held particle snapped from rest to the
tool's speed) is no violation, and a real instability at the same step is still reported.

The case once read as a false "gripper snap" warning (a 0.3 x 0.2 m towel, 5 cm lattice, lifted by a
corner at dt = 0.5 ms with symplectic Euler) is a real instability: the same towel hung from a fixed
pin blows up the same way, the cloth flies above the point it hangs from (impossible for a hanging
cloth), and at dt = 0.4 ms both are clean. A strain warning from the first frame of a grasp with
arm_colliders=True is real too: an arm's link capsule lies across the cloth beside the grasp.
"""

import warnings

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.health import HealthWarning

DT = 5e-4


def _run_quiet(sim, duration):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = sim.run(duration, fps=30, keep_frames=True)
    return result, sorted({str(w.message).split(" = ")[0] for w in caught if w.category is HealthWarning})


def test_a_fast_grasp_and_lift_at_half_a_millisecond_is_healthy(device):
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I, plane="xy")
    task = wc.tasks.Hang(cloth, height=0.3, speed=2.0, hold=0.2)
    sim = wc.Simulator(task.scene, dt=DT, device=device, strain_limit=0.1, health_energy_tolerance=0.0)
    sim.set_positions(task.start_positions)
    result, warned = _run_quiet(sim, task.duration)
    health = result.metrics["health"]
    assert warned == [] and health["ok"], health["violations"]
    # independently: the grasp really snapped the corner from rest to the tool's speed, and nothing ran away
    corner = task.cloth.points["bottom_right"]
    frames = np.asarray(result.positions)
    first_frame_speed = np.linalg.norm(frames[1][corner] - frames[0][corner]) * 30.0
    assert first_frame_speed > 0.5
    assert frames[-1][corner, 2] == pytest.approx(frames[0][corner, 2] + 0.3, abs=2e-3)
    assert np.abs(sim.velocities()).max() < 3.0
    assert frames[..., 2].max() <= frames[-1][corner, 2] + 1e-3  # nothing above the point it hangs from


def _small_towel_hang(how):
    """The 0.3 x 0.2 m towel (5 cm lattice, default material) hung by a corner: lifted 0.2 m by a UR5's
    gripper ("gripper") or hung vertically from a fixed pin ("pin"); returns (scene, start, lift [m])."""
    towel = wc.garments.towel(width=0.3, height=0.2, spacing=0.05)
    if how == "gripper":
        task = wc.tasks.Hang(towel, grasp="top_left", height=0.2, speed=0.5, hold=0.0)
        return task.scene, task.start_positions, 0.2
    x = towel.positions.astype(np.float64)
    hanging = np.stack([x[:, 0], np.zeros(len(x)), 1.0 + x[:, 1] - x[:, 1].max()], axis=1).astype(np.float32)
    return wc.Scene(towel, gravity=(0.0, 0.0, -9.81)).pin([towel.points["top_left"]]), hanging, 0.0


def _energy(masses, x, v, g=9.81):
    """Kinetic plus gravitational energy [J] of the particles, computed here in float64."""
    x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
    return float((0.5 * masses * (v ** 2).sum(axis=1) + masses * g * x[:, 2]).sum())


@pytest.mark.parametrize("how", ["gripper", "pin"])
def test_a_real_instability_at_half_a_millisecond_is_still_reported(device, how):
    scene, start, lift = _small_towel_hang(how)
    masses = scene.cloth.masses.astype(np.float64)
    # what the run may gain at most: the lift of the whole cloth, and the tool's kinetic energy (0.5 m/s)
    allowed = masses.sum() * (9.81 * lift + 0.5 * 0.5 ** 2)
    outcomes = {}
    for dt in (4e-4, DT):
        sim = wc.Simulator(scene, dt=dt, device=device, strain_limit=0.1)
        sim.set_positions(start)
        result, warned = _run_quiet(sim, 0.4)
        gain = _energy(masses, sim.positions(), sim.velocities()) - _energy(masses, start, np.zeros_like(start))
        outcomes[dt] = (warned, result.metrics["health"]["ok"], gain)
    warned, ok, gain = outcomes[DT]
    assert gain > 10.0 * allowed  # independent evidence of a blow-up: energy from nowhere (measured 0.27-0.34 J)
    assert not ok and {"world 0: energy_gain", "world 0: oscillation"} <= set(warned)
    warned, ok, gain = outcomes[4e-4]
    assert gain <= allowed and ok and warned == []


@pytest.mark.parametrize("arm_colliders", [False, True])
def test_an_arm_link_lying_across_the_cloth_is_a_real_strain_violation_and_says_so(device, arm_colliders):
    # Fold's first arm, as placed, lays its forearm capsule (4 cm) across the towel beside the grasp:
    # with arm_colliders the collider pass shoves those particles out while the gripper holds the
    # corner, and springs stretch far past tau from the first frame. Health's strain is true; its
    # advice names the collider.
    towel = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    task = wc.tasks.Fold(towel, arm_colliders=arm_colliders)
    sim = wc.Simulator(task.scene, dt=1e-3, device=device)
    sim.set_positions(task.start_positions)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = sim.run(0.1, fps=30, keep_frames=True)
    pairs = sim.model.spring_pairs_host
    rest = np.linalg.norm(towel.positions[pairs[:, 1]] - towel.positions[pairs[:, 0]], axis=1)
    x = np.asarray(result.positions[1], dtype=np.float64)
    first_frame_strain = float((np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) / rest - 1.0).max())
    messages = [str(w.message) for w in caught if w.category is HealthWarning]
    if not arm_colliders:
        assert first_frame_strain < 0.15 and messages == [] and result.metrics["health"]["ok"]
        return
    assert first_frame_strain > 0.5  # measured 0.61 here, against tau = 0.1
    assert [v["measure"] for v in result.metrics["health"]["violations"]] == ["max_strain"]
    assert len(messages) == 1 and "check that no collider (an arm's link capsules) overlaps the cloth" in messages[0]
