"""Run state lives in the Simulator, State and Control: a run writes no Model array and leaves its descriptions
(Scene, Gripper, Collider, Task) as they were, so one Task or one Scene run twice repeats itself to the bit."""

import ctypes
import dataclasses
import hashlib

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc

DEVICE = type(wp.get_device("cpu"))
BRITTLE = dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=1e6)  # diverges at dt = 1 ms


def _towel(material=wc.materials.SEED_TABLE_I):
    return wc.garments.towel(0.3, 0.2, 0.05, material=material)


def fingerprint(obj, path: str = "", out: dict | None = None, seen: set | None = None) -> dict:
    """path -> digest of every wp.array, numpy array and plain value reachable from ``obj``'s attributes,
    lists, dicts and Warp structs (callables, such as a collider's trajectory, are left out)."""
    out = {} if out is None else out
    seen = set() if seen is None else seen
    if isinstance(obj, wp.array):
        out[path] = (obj.dtype, obj.shape, hashlib.sha256(obj.numpy().tobytes()).hexdigest())
    elif isinstance(obj, np.ndarray):
        out[path] = (obj.dtype.str, obj.shape, hashlib.sha256(np.ascontiguousarray(obj).tobytes()).hexdigest())
    elif isinstance(obj, (bool, int, float, str, type(None), np.generic, DEVICE)):
        out[path] = repr(obj)
    elif isinstance(obj, ctypes.Array):  # wp.vec3 and friends
        out[path] = repr(tuple(obj))
    elif isinstance(obj, (list, tuple)):
        out[path] = f"{type(obj).__name__} of {len(obj)}"
        for k, item in enumerate(obj):
            fingerprint(item, f"{path}[{k}]", out, seen)
    elif isinstance(obj, dict):
        out[path] = f"dict of {len(obj)}"
        for key, item in obj.items():
            fingerprint(item, f"{path}[{key!r}]", out, seen)
    elif isinstance(obj, wp.Mesh):
        fingerprint(obj.points, f"{path}.points", out, seen)
        fingerprint(obj.indices, f"{path}.indices", out, seen)
    elif callable(obj) or id(obj) in seen:
        return out
    elif hasattr(obj, "__dict__"):
        seen.add(id(obj))
        for name, value in vars(obj).items():
            if name != "_ctype":  # a Warp struct's packed copy of the fields walked here
                fingerprint(value, f"{path}.{name}", out, seen)
    return out


def changed(before: dict, after: dict) -> list:
    return sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


def _batch_with_a_frozen_world(arm_colliders: bool, device):
    """World 0 hangs a towel from a UR5's gripper; world 1 is the same with springs far too stiff for dt: it
    diverges and is frozen. With ``arm_colliders`` the arms' links are moving capsule colliders."""
    tasks = [wc.tasks.Hang(_towel(m), grasp="bottom_left", height=0.3, arm_colliders=arm_colliders)
             for m in (wc.materials.SEED_TABLE_I, BRITTLE)]
    sim = wc.Simulator([t.scene for t in tasks], dt=1e-3, device=device, force=True, on_divergence="freeze")
    for k, t in enumerate(tasks):
        sim.set_positions(t.start_positions, world=k)
    return tasks, sim


def _run_and_check_the_model_is_unchanged(arm_colliders: bool, device):
    tasks, sim = _batch_with_a_frozen_world(arm_colliders, device)
    assert sim.model.colliders_moving == arm_colliders
    before = fingerprint(sim.model, "model")
    assert len([k for k, v in before.items() if isinstance(v, tuple)]) > 20  # the walk found the arrays
    assert "model.inv_mass" in before and "model.inv_mass_host" in before and "model.particles.drag" in before
    start = sim.positions(0)
    result = sim.run(0.3, fps=30)
    corner = tasks[0].cloth.points["bottom_left"]
    assert sim.positions(0)[corner, 2] > start[corner, 2] + 0.1  # the gripper held and lifted the corner
    assert list(result.failed) == [1]  # world 1 diverged and was frozen
    assert np.array_equal(sim.positions(1), tasks[1].cloth.positions)
    written = changed(before, fingerprint(sim.model, "model"))
    assert not written, f"the run wrote these Model fields: {written}"


def test_a_run_with_grippers_and_a_frozen_world_writes_no_model_array(device):
    _run_and_check_the_model_is_unchanged(arm_colliders=False, device=device)


def test_a_run_with_moving_colliders_grippers_and_a_frozen_world_writes_no_model_array(device):
    _run_and_check_the_model_is_unchanged(arm_colliders=True, device=device)


@pytest.mark.parametrize("spring_kernel", ["auto", "csr"])
@pytest.mark.parametrize("integrator", ["symplectic_euler", "explicit_euler", "rk4", "implicit_euler", "xpbd"])
def test_no_integrator_nor_contact_pass_writes_the_model(device, integrator, spring_kernel):
    """Each solver, on the lattice and the CSR spring passes, with self-collision and a box table, in a batch."""
    tasks = [wc.tasks.Hang(_towel(), grasp=g, height=0.3, table="box") for g in ("top_left", "bottom_right")]
    sim = wc.Simulator([t.scene for t in tasks], integrator=integrator, dt=1e-3, device=device, self_collision=True,
                       spring_kernel=spring_kernel)
    assert sim.model.colliders is not None and sim.contacts.self_collision
    for k, t in enumerate(tasks):
        sim.set_positions(t.start_positions, world=k)
    before = fingerprint(sim.model, "model")
    sim.run(0.1, fps=30)
    assert np.abs(sim.positions() - np.concatenate([t.start_positions for t in tasks])).max() > 1e-3  # it ran
    written = changed(before, fingerprint(sim.model, "model"))
    assert not written, f"the run wrote these Model fields: {written}"


def test_a_run_leaves_the_task_its_scene_and_grippers_as_they_were(device):
    task = wc.tasks.Fold(_towel(), table="box", arm_colliders=True)  # a box table and the arms' moving links
    before = fingerprint(task, "task")
    assert any(".grippers[1].trajectory" in k for k in before)
    assert any(".colliders[0].half_extents" in k for k in before)
    assert any(".colliders[3]._placement" in k for k in before)
    task.run(dt=1e-3, device=device, duration=0.2)
    written = changed(before, fingerprint(task, "task"))
    assert not written, f"the run wrote these fields of the task's description: {written}"


def test_one_task_run_twice_repeats_every_frame_to_the_bit(device):
    task = wc.tasks.Fold(_towel())  # grasps, carries both corners over an arc, releases them, lets go
    duration = max(g.open_at for g in task.scene.grippers) + 0.1
    first = task.run(dt=1e-3, device=device, duration=duration, keep_frames=True)
    second = task.run(dt=1e-3, device=device, duration=duration, keep_frames=True)
    assert len(first.positions) == round(30 * duration) + 1
    corner = task.cloth.points["bottom_left"]
    assert first.positions[10][corner, 2] > first.positions[0][corner, 2] + 0.01  # held and lifted
    for k, (a, b) in enumerate(zip(first.positions, second.positions, strict=True)):
        assert np.array_equal(a, b), f"frame {k} differs"
    assert first.metrics["fold_error"] == second.metrics["fold_error"]


def _lone_frames(scene, start, duration=0.4, device="cpu"):
    sim = wc.Simulator(scene, dt=1e-3, device=device)
    sim.set_positions(start)
    return sim, sim.run(duration, fps=30, keep_frames=True).positions


def test_two_simulators_from_one_scene_give_the_same_trajectory(device):
    task = wc.tasks.Hang(_towel(), grasp="top_right", height=0.3)
    a = wc.Simulator(task.scene, dt=1e-3, device=device)
    b = wc.Simulator(task.scene, dt=1e-3, device=device)
    frames = []
    for sim in (a, b):
        sim.set_positions(task.start_positions)
        frames.append(sim.run(0.4, fps=30, keep_frames=True).positions)
    corner = task.cloth.points["top_right"]
    assert frames[0][-1][corner, 2] > frames[0][0][corner, 2] + 0.1
    for k, (x, y) in enumerate(zip(*frames, strict=True)):
        assert np.array_equal(x, y), f"frame {k} differs"
    assert a.gripper_states[0][0].held.tolist() == [corner] == b.gripper_states[0][0].held.tolist()


def test_a_scene_run_in_a_batch_then_alone_gives_the_same_world(device):
    tasks = [wc.tasks.Hang(_towel(), grasp=g, height=0.3) for g in ("bottom_left", "top_right")]
    batch = wc.Simulator([t.scene for t in tasks], dt=1e-3, device=device)
    for k, t in enumerate(tasks):
        batch.set_positions(t.start_positions, world=k)
    batched = batch.run(0.4, fps=30, keep_frames=True).positions
    n = tasks[0].cloth.particle_count
    _, alone = _lone_frames(tasks[0].scene, tasks[0].start_positions, device=device)
    for k, (x, y) in enumerate(zip(batched, alone, strict=True)):
        assert np.array_equal(x[:n], y), f"frame {k} differs"


def test_one_scene_may_be_every_world_of_a_batch(device):
    task = wc.tasks.Hang(_towel(), grasp="bottom_right", height=0.3)
    sim = wc.Simulator([task.scene] * 3, dt=1e-3, device=device)
    for k in range(3):
        sim.set_positions(task.start_positions, world=k)
    sim.run(0.4, fps=30)
    lone, _ = _lone_frames(task.scene, task.start_positions, device=device)
    for k in range(3):
        assert np.array_equal(sim.positions(k), lone.positions())
        assert sim.gripper_states[k][0].held.tolist() == [task.cloth.points["bottom_right"]]
    assert sim.gripper_states[0][0] is not sim.gripper_states[1][0]


def test_a_task_takes_its_step_from_an_options_object_unless_dt_is_given(device):
    # Task.run and run_batch used to pass dt="auto" themselves, which silently replaced the dt of
    # options=SimOptions(...).
    towel = wc.garments.towel(width=0.3, height=0.2, spacing=0.05)
    task = wc.tasks.Hang(towel, grasp="top_left", height=0.2, speed=0.5, hold=0.0)
    opts = wc.SimOptions.from_values({"dt": 2.5e-4})
    result = task.run(duration=0.05, options=opts, device=device)
    assert result.metrics["dt"] == 2.5e-4
    sim, _, _ = wc.tasks.run_batch([task, task], duration=0.05, options=opts, device=device)
    assert sim.dt == 2.5e-4
    # 0.4 ms: at 0.5 ms this towel is past its stable step and health rightly warns (tests/test_health_grasp.py)
    assert task.run(duration=0.05, dt=4e-4, options=opts, device=device).metrics["dt"] == 4e-4
    assert task.run(duration=0.05, device=device).metrics["dt"] == wc.Simulator(task.scene, dt="auto").dt
