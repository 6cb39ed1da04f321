"""The fused CPU steps (kernels/fused_step.py, solvers/fused.py) give the recorded plan's results to the bit.

The reference is the unfused run of the same scene: each pass its own launch (the serial Euler
pass, the serial strain limiter, the neighbour check, the rebuild, the listed contact, the apply),
an independent schedule of the same physics. Each scene makes every fused pass matter (the results
differ without it), so a pass dropped or run out of order fails here.
"""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.solvers import fused as fused_module

DT = 1.0e-3


def _hung(nx=8, ny=6, spacing=0.04, **scene_options):
    cloth = wc.Cloth.grid(nx=nx, ny=ny, spacing=spacing, origin=(0.0, 0.0, 0.4), plane="xz")
    scene = wc.Scene(cloth, **scene_options)
    top = [cloth.points["top_left"], cloth.points["top_right"]]
    return scene.pin(top), top


def _squeeze(sim, top):
    """Drive the two hung corners towards each other: the cloth bunches into itself."""
    sim.set_pin_velocity([top[0]], (0.5, 0.0, 0.0))
    sim.set_pin_velocity([top[1]], (-0.5, 0.0, 0.0))


def _crumple(sim, _top):
    rng = np.random.default_rng(7)
    sim.set_velocities(rng.normal(0.0, 1.0, (sim.model.particle_count, 3)))


def _sweep(t):
    """A pose [4x4] moving at 0.5 m/s along y, through the hung cloth's middle."""
    pose = np.eye(4)
    pose[:3, 3] = (0.14, -0.1 + 0.5 * t, 0.3)
    return pose


def _scenes():
    """name -> (scenes, setup(sim, top) or None, Simulator options, calls of step(n)); each small."""
    hung, _ = _hung()
    windy, _ = _hung(nx=7, ny=5, wind=(0.5, 1.0, 0.0), ground=True, ground_height=0.33)
    flat = wc.Scene(wc.Cloth.grid(nx=9, ny=7, spacing=0.03, origin=(0.0, 0.0, 0.03)), wind=(0.3, 0.0, 0.0))
    boxed = wc.Scene(wc.Cloth.grid(nx=8, ny=8, spacing=0.03, origin=(-0.105, -0.105, 0.06)),
                     colliders=[wc.colliders.Box(center=(0.0, 0.0, 0.02), half_extents=(0.06, 0.06, 0.02))])
    swept, _ = _hung()
    swept.add_collider(wc.colliders.Sphere(center=(0.0, 0.0, 0.0), radius=0.05, trajectory=_sweep))
    return {
        # dropped on a box: the collider pass, with self-contact as it drapes
        "box": ([boxed], None, {"self_collision": True, "collision_thickness": 0.01}, [33] * 6),
        # a sphere moving through the hung cloth (Simulator.run moves it frame by frame: poses advance each step)
        "sphere": ([swept], None, {}, "run"),
        # the strain limiter holds the hung cloth (tau 0.1, 8 sweeps): off, it would sag further
        "hang": ([hung], None, {}, [33, 33, 1, 0, 7, 26]),
        # pins moving, folds into itself: listed contact, several rebuilds (launches stop and go on)
        "squeeze": ([hung], _squeeze, {"self_collision": True, "collision_thickness": 0.01}, [33] * 8),
        # wind, drag and ground contact; explicit Euler, CSR rows, no strain limit, two worlds
        "windy csr": ([windy, windy], None, {"integrator": "explicit_euler", "spring_kernel": "csr",
                                             "strain_limit": None}, [20, 13, 40]),
        # random kicks on the ground: contact with the ground and with itself, two worlds
        "crumple": ([flat, flat], _crumple, {"self_collision": True, "collision_thickness": 0.01}, [33] * 6),
    }


SCENES = _scenes()


def _run(name, fused, **changes):
    scenes, setup, options, calls = SCENES[name]
    sim = wc.Simulator(scenes, dt=DT, device="cpu", fused_steps=fused, **{**options, **changes})
    if setup is not None:
        setup(sim, _hung()[1])
    if calls == "run":
        sim.run(0.25, fps=30.0)
    else:
        for n in calls:
            sim.step(n)
    return sim


@pytest.mark.parametrize("name", sorted(SCENES))
def test_fused_steps_give_the_recorded_plans_results_to_the_bit(name):
    fused, plain = _run(name, True), _run(name, False)
    assert fused.solver.fused is not None and plain.solver.fused is None
    assert fused.steps == plain.steps > 60
    np.testing.assert_array_equal(fused.positions(), plain.positions())
    np.testing.assert_array_equal(fused.velocities(), plain.velocities())
    moved = np.abs(plain.positions() - np.concatenate([s.cloth.positions for s in SCENES[name][0]])).max()
    assert moved > 0.01  # something happened


@pytest.mark.parametrize(("name", "change"), [
    ("hang", {"strain_limit": None}),  # the limiter's sweeps and velocity correction
    ("squeeze", {"self_collision": False}),  # the listed contact and its apply
    ("crumple", {"self_collision": False}),
    ("box", {"self_collision": False}),
])
def test_each_scene_needs_the_pass_it_checks(name, change):
    """Without the pass the results differ, so equality above would catch a fused step that skipped it."""
    assert not np.array_equal(_run(name, False).positions(), _run(name, False, **change).positions())


def test_the_collider_scenes_touch_their_colliders():
    """Without its collider each scene ends elsewhere: the fused collider pass is checked by the equality above."""
    for name in ("box", "sphere"):
        scenes, _, options, calls = SCENES[name]
        bare = [wc.Scene(scene.cloth) for scene in scenes]
        for scene, copy in zip(scenes, bare, strict=True):
            if len(scene.pinned):
                copy.pin(scene.pinned)
        without = wc.Simulator(bare, dt=DT, device="cpu", fused_steps=False, **options)
        if calls == "run":
            without.run(0.25, fps=30.0)
        else:
            without.step(sum(calls))
        assert np.abs(_run(name, False).positions() - without.positions()).max() > 0.01, name


def test_contact_scenes_stop_for_rebuilds_and_go_on():
    sim = _run("squeeze", True)
    lists = sim.contacts.neighbour_counts()
    assert lists["builds"] >= 3  # the first step's build and rebuilds as the cloth folds
    # each build stopped a launch; a call of step(n) goes on in a new one unless the stop was its last step
    fused = sim.solver.fused
    assert fused.stops == lists["builds"]
    assert fused.stops < fused.launches <= len(SCENES["squeeze"][3]) + fused.stops < sim.steps / 5


def test_a_frame_without_contact_is_one_launch():
    sim = _run("hang", True)
    calls = [n for n in SCENES["hang"][3] if n > 0]
    assert sim.solver.fused.launches == len(calls) and sim.solver.fused.stops == 0
    # and that launch calls the kernel's entry point itself (direct_cpu_call), not wp.Launch.launch's
    # per-call packing (15 us): if this Warp lays launches out otherwise, the fallback is slower
    launches = list(sim.solver.fused._launches.values())
    assert len(launches) == 2  # one a -> b, one b -> a (after an odd call)
    direct = [getattr(launch, "__self__", None) is None and bool(getattr(launch, "keep", None)) for launch in launches]
    from warp_cloth.solvers.fused import direct_calls_verified

    assert direct == [direct_calls_verified()] * 2  # a Warp it was not checked against takes the launch itself


def test_a_warp_the_direct_call_was_not_checked_against_launches_normally_with_the_same_result(monkeypatch):
    from warp_cloth.solvers import fused

    direct = _run("squeeze", True)
    monkeypatch.setattr(fused, "DIRECT_CALL_WARP_VERSIONS", ())
    launched = _run("squeeze", True)
    assert all(getattr(launch, "__self__", None) is not None for launch in launched.solver.fused._launches.values())
    np.testing.assert_array_equal(launched.positions(), direct.positions())
    np.testing.assert_array_equal(launched.velocities(), direct.velocities())


def test_solver_step_alone_matches_the_plan():
    scene, _ = _hung()
    model = wc.Model.from_scenes([scene], "cpu")
    runs = []
    for fused in (True, False):
        solver = wc.make_solver(model, fused=fused)
        states = [model.state() for _ in range(2)]
        control = model.control(scene.wind)
        for k in range(40):  # alternate dt: each (states, dt) is its own recorded launch
            solver.step(states[0], states[1], control, DT if k % 3 else 0.5 * DT)
            states.reverse()
        runs.append(states[0].x.numpy().copy())
    np.testing.assert_array_equal(*runs)


def test_solver_step_alone_matches_the_plan_through_list_rebuilds():
    runs, sims = [], []
    for fused in (True, False):
        scene, top = _hung()
        sim = wc.Simulator(scene, dt=DT, device="cpu", fused_steps=fused, self_collision=True,
                           collision_thickness=0.01)
        _squeeze(sim, top)
        states = list(sim._states)
        for _ in range(150):  # one step a call: a step that stops for a rebuild is finished by the same call
            sim.solver.step(states[0], states[1], sim.control, DT)
            states.reverse()
        runs.append((states[0].x.numpy().copy(), states[0].v.numpy().copy()))
        sims.append(sim)
    assert sims[0].solver.fused.stops >= 2
    assert sims[0].contacts.neighbour_counts()["builds"] == sims[1].contacts.neighbour_counts()["builds"]
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_auto_fuses_small_cpu_cloths_it_can_run(monkeypatch):
    scene, _ = _hung()
    assert wc.Simulator(scene, device="cpu").solver.fused is not None
    monkeypatch.setattr(fused_module, "FUSED_MAX_PARTICLES", 47)  # the cloth has 48
    assert wc.Simulator(scene, device="cpu").solver.fused is None
    assert wc.Simulator(scene, device="cpu", fused_steps=True).solver.fused is not None  # asked for
    monkeypatch.undo()
    for options in ({"serial": False}, {"self_collision": True, "self_collision_triangle_search": "bvh"},
                    {"self_collision": True, "self_collision_iterations": 2}, {"integrator": "rk4"}):
        assert getattr(wc.Simulator(scene, device="cpu", **options).solver, "fused", None) is None, options
    boxed = wc.Scene(scene.cloth, colliders=[wc.colliders.Box(center=(0, 0, 0), half_extents=(0.1, 0.1, 0.1))])
    assert wc.Simulator(boxed, device="cpu").solver.fused is not None  # colliders run fused too


@pytest.mark.parametrize(("options", "text"), [
    ({"serial": False}, "serial spring pass"),
    ({"self_collision": True, "self_collision_iterations": 2}, "one self-contact iteration"),
    ({"integrator": "rk4"}, "symplectic_euler and explicit_euler"),
])
def test_fused_true_is_refused_where_it_cannot_run(options, text):
    scene, _ = _hung()
    with pytest.raises(wc.ConfigurationError, match=f"fused_steps=True.*{text}"):
        wc.Simulator(scene, device="cpu", fused_steps=True, **options)


def test_cuda_keeps_its_graph_path(device):
    """On CUDA a frame stays one captured graph: auto does not fuse there, and True is refused."""
    import warp as wp

    scene, _ = _hung()
    sim = wc.Simulator(scene, device=device)
    if wp.get_device(device).is_cuda:
        assert sim.solver.fused is None and sim._use_graph
        with pytest.raises(wc.ConfigurationError, match="fused_steps=True runs on the CPU only"):
            wc.Simulator(scene, device=device, fused_steps=True)
    else:
        assert sim.solver.fused is not None and not sim._use_graph
    sim.step(33)
    assert np.isfinite(sim.positions()).all()
