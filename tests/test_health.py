"""Health, per world: each measure against a hand-computed case, each policy (warn, raise, freeze),
and the run refusals (dt longer than a frame or the run; dt="auto" capped at a frame)."""

import dataclasses
import warnings

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.colliders import Box
from warp_cloth.health import HealthViolation, HealthWarning

SPACING = 0.05
NO_DRAG = dataclasses.replace(wc.materials.SEED_TABLE_I, air_damping=0.0)


def _stretched_scene(factor=1.5, n=4):
    """An n x n grid pinned but for particle 5 (inside), to be stretched by ``factor`` (``_stretch``).

    Particle 5 lies between pinned neighbours 1.5 spacings apart on each side: wherever the limiter puts
    it, one of two opposite springs is at least ``factor`` rest lengths long, so the strain stays >= 0.5.
    """
    cloth = wc.Cloth.grid(nx=n, ny=n, spacing=SPACING)
    scene = wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False)
    scene.pin([p for p in range(cloth.particle_count) if p != 5])
    return scene


def _stretch(sim, factor=1.5, world=0):
    sim.set_positions(sim.scenes[world].cloth.positions * factor, world=world)


def test_strain_beyond_tau_without_limiting_is_reported_not_flagged(device):
    sim = wc.Simulator(_stretched_scene(), device=device, strain_limit=None)
    _stretch(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        health = sim.run(0.1, 30).metrics["health"]
    assert 0.5 - 1e-5 <= health["max_strain"] < 0.55  # particle 5 drifts a little (bending springs pull it)
    assert health["bounds"]["max_strain"] is None and health["ok"]
    assert health["steps"] == 100


def test_strain_limiter_that_cannot_hold_tau_warns_by_default(device):
    # Springs with both ends pinned are out of the limiter's reach: strain stays 0.5 against tau 0.1.
    sim = wc.Simulator(_stretched_scene(), device=device, strain_limit=0.1)
    _stretch(sim)
    with pytest.warns(HealthWarning, match=r"world 0: max_strain = \d\.\d+ is above its bound 0\.2 .*strain"):
        result = sim.run(0.1, 30)
    health = result.metrics["health"]
    assert health["max_strain"] >= 0.5 - 1e-5
    assert not health["ok"] and [v["measure"] for v in health["violations"]] == ["max_strain"]
    assert result.failed == {}


def test_raise_policy_raises_with_the_measure(device):
    sim = wc.Simulator(_stretched_scene(), device=device, strain_limit=0.1, on_violation="raise")
    _stretch(sim)
    with pytest.raises(HealthViolation) as caught:
        sim.run(0.1, 30)
    assert (caught.value.world, caught.value.measure) == (0, "max_strain")
    assert caught.value.value >= 0.5 - 1e-5 and caught.value.bound == pytest.approx(0.2)
    assert isinstance(caught.value, wc.WarpClothError)


def test_freeze_policy_freezes_only_the_bad_world(device):
    sim = wc.Simulator([_stretched_scene(), _stretched_scene()], device=device, strain_limit=0.1,
                       on_violation="freeze")
    _stretch(sim, world=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = sim.run(0.1, 30)
    assert list(result.failed) == [1] and "max_strain" in result.failed[1]
    np.testing.assert_array_equal(sim.positions(1), sim.scenes[1].cloth.positions.astype(np.float32))
    assert result.world_metrics[0]["health"]["ok"] and not result.world_metrics[1]["health"]["ok"]
    assert result.world_metrics[1]["health"]["steps"] == 33  # frozen after its first frame (1/30 s at 1 ms: 33 steps)
    assert result.world_metrics[0]["health"]["steps"] == 100


def test_jitter_within_a_centimetre_is_oscillation(device):
    """Hand-made frames: velocities of +-90 m/s while nothing moved score 90 m/s once it lasts two frames;
    the divergence check passes them."""
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=SPACING)
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False), device=device)
    sim.health.begin()
    v = np.zeros((cloth.particle_count, 3))
    v[:, 2] = np.where(np.arange(cloth.particle_count) % 2, 90.0, -90.0)
    sim.set_velocities(v)
    messages = []
    for frame in range(2):
        sim.time += 1.0 / 30.0  # a frame in which the particles went nowhere
        sim.check()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sim.health.frame()
        messages += [str(w.message) for w in caught if w.category is HealthWarning]
        if frame == 0:  # one frame is a spike, not jitter
            assert sim.health.report(0)["oscillation"] == 0.0
    assert any("world 0: oscillation = 90 m/s is above its bound 10 m/s" in m for m in messages)
    report = sim.health.report(0)
    assert report["oscillation"] == pytest.approx(90.0) and report["max_speed"] == pytest.approx(90.0)


def test_steady_motion_is_no_oscillation(device):
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=SPACING, material=NO_DRAG)
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False), device=device, strain_limit=None)
    sim.set_velocities(np.tile([0.0, 0.0, 3.0], (cloth.particle_count, 1)))
    health = sim.run(0.2, 30).metrics["health"]
    assert health["max_speed"] == pytest.approx(3.0, rel=1e-4)
    assert abs(health["oscillation"]) < 1e-3
    # kinetic energy is conserved, gravity off: no energy gain beyond float rounding
    assert health["energy_gain"] < 1e-6 and health["ok"]


def test_energy_gain_is_flagged(device):
    """Velocities set mid-way (energy from nowhere) exceed the budget of a cloth with no drivers."""
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=SPACING, material=NO_DRAG)
    sim = wc.Simulator(wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False), device=device, strain_limit=None)
    sim.health.begin()
    sim.set_velocities(np.tile([0.0, 0.0, 5.0], (cloth.particle_count, 1)))
    sim.step(33)
    sim.check()
    with pytest.warns(HealthWarning, match="energy_gain"):
        sim.health.frame()
    mass = float(cloth.masses.sum())
    assert sim.health.report(0)["energy_gain"] == pytest.approx(0.5 * mass * 25.0, rel=1e-4)


def test_a_gripper_lifting_the_cloth_is_no_energy_gain(device):
    cloth = wc.Cloth.grid(nx=5, ny=5, spacing=SPACING)
    task = wc.tasks.Hang(cloth, height=0.3, speed=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error", HealthWarning)
        result = task.run(duration=1.0, device=device, health_energy_tolerance=0.0)
    health = result.metrics["health"]
    assert health["ok"], health["violations"]
    # the lift put energy in (the cloth rose ~0.3 m, swinging): counted by the budget M (g rise + 2 v^2)
    lift = float(cloth.masses.sum()) * 9.81 * 0.3
    assert 0.25 * lift < health["energy_gain"] <= health["energy_budget"] < 3.0 * lift


def test_particle_pushed_into_a_box_reports_its_depth(device):
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=SPACING)
    scene = wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False)
    scene.pin(list(range(cloth.particle_count)))  # held: the collider pass leaves them where they are
    centre = cloth.positions[4] - [0.0, 0.0, 0.09]  # particle 4 sits 0.09 m above the box centre
    scene.add_collider(Box(centre, (0.01, 0.01, 0.1)))
    sim = wc.Simulator(scene, device=device)
    with pytest.warns(HealthWarning, match="collider_penetration = 0.01 m"):
        health = sim.run(0.1, 30).metrics["health"]
    assert health["collider_penetration"] == pytest.approx(0.01, abs=1e-6)


def test_layers_closer_than_the_thickness_report_self_penetration(device):
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=SPACING)
    scene = wc.Scene(cloth, gravity=(0.0, 0.0, 0.0), ground=False)
    scene.pin(list(range(cloth.particle_count)))
    sim = wc.Simulator(scene, device=device, self_collision=True)  # thickness 2 mm: bound 1 mm
    x = cloth.positions.copy()
    x[15] = x[0] + [0.0, 0.0, 0.0005]  # the far corner folded onto particle 0, 0.5 mm above it
    sim.set_positions(x)
    with pytest.warns(HealthWarning, match="self_penetration = 0.0015 m is above its bound 0.001 m"):
        health = sim.run(0.1, 30).metrics["health"]
    assert health["self_penetration"] == pytest.approx(0.0015, abs=1e-6)


def test_valid_run_is_bitwise_the_same_and_healthy(device):
    cloth = wc.Cloth.grid(nx=6, ny=6, spacing=SPACING)
    scene = wc.Scene(cloth)
    scene.pin([0, 5])
    sim = wc.Simulator(scene, device=device)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = sim.run(0.3, 30)
    other = wc.Simulator(scene, device=device)
    other.step(result.metrics["steps"])
    np.testing.assert_array_equal(sim.positions(), other.positions())
    assert result.metrics["health"]["ok"] and result.metrics["health"]["steps"] == 300


@pytest.mark.parametrize(("dt", "duration", "fps", "named"), [
    (0.05, 1.0, 30.0, r"dt = 0\.05 s is longer than a frame \(1 / fps"),
    (0.02, 0.015, 50.0, r"dt = 0\.02 s is longer than the run \(duration = 0\.015 s\)"),
    (0.009, 0.008, 100.0, r"dt = 0\.009 s is longer than the run \(duration = 0\.008 s\)"),
])
def test_a_dt_longer_than_a_frame_or_the_run_is_refused(dt, duration, fps, named):
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=SPACING)
    sim = wc.Simulator(wc.Scene(cloth), device="cpu", dt=dt, integrator="implicit_euler")
    with pytest.raises(wc.ConfigurationError, match=named):
        sim.run(duration, fps)
    assert sim.steps == 0


def test_auto_dt_is_capped_at_the_frame(device):
    """A soft, heavy cloth: dt="auto" would pick seconds; the run takes at most one frame per step."""
    material = wc.Material(density=50.0, k_structural=1e-3, k_shear=1e-3, k_bending=1e-3,
                           d_structural=0.0, d_shear=0.0, d_bending=0.0)
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=SPACING, material=material)
    sim = wc.Simulator(wc.Scene(cloth, ground=False), device=device, dt="auto", strain_limit=None)
    assert sim.dt > 1.0
    result = sim.run(0.5, 30)
    assert sim.dt == pytest.approx(1.0 / 30.0) and result.metrics["steps"] == 15
