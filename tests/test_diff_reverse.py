"""The CPU's hand-written reverse (``kernels/diff_reverse.py``) against Warp's generated adjoints of the taped path.

``fuse_steps = False`` runs the same physics as one launch per stage and step on a ``wp.Tape``
(``diff_step``'s kernels, differentiated by Warp): an independent derivative of the same forward
(the loss of both is the same to the bit). The scene is one where Provot's limiter holds many
springs at their limit (asserted from a Simulator run), two worlds of different stiffness in one
batch. The ways the fused run keeps its data (rows kept, steps run again, checkpoints) add the same
terms in the same order: the same bits.
"""

import dataclasses

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.diff import fused_run
from warp_cloth.diff import problem as diff_problem
from warp_cloth.diff import run as diff_run
from warp_cloth.diff.loss_plan import LossPlan

DT = 1e-3
STEPS = 120
TAU = 0.1
ALL = [name for name in wc.diff.PARAMETERS if name not in wc.diff.CONTACT_PARAMETERS]


def corner_scene(k_scale=1.0, height=0.5):
    """A 6 x 4 Table I cloth at 80 mm hung by one corner from rest in the xz plane, falling and swinging."""
    material = wc.materials.SEED_TABLE_I
    material = dataclasses.replace(material, k_structural=material.k_structural * k_scale)
    cloth = wc.Cloth.grid(nx=6, ny=4, spacing=0.08, material=material, origin=(0.0, 0.0, height), plane="xz")
    scene = wc.Scene(cloth, ground=True, wind=(0.5, 0.2, 0.0))
    scene.pin([0])
    return scene


def run(scenes, every=None, fused=True, monkeypatch=None, tau=TAU):
    targets = scenes[0].cloth.positions + np.array([0.02, 0.0, -0.05])
    loss = wc.diff.PositionLoss(np.stack([targets] * 3), times=[0.04, 0.08, 0.12])
    arguments = {"duration": STEPS * DT, "dt": DT, "device": "cpu", "strain_limit": tau, "checkpoint_every": every}
    if fused:
        return wc.diff.value_and_grad(scenes, loss, ALL, **arguments)
    with monkeypatch.context() as patch:
        patch.setattr(diff_problem.Problem, "fuse_steps", property(lambda self: False, lambda self, v: None),
                      raising=False)
        return wc.diff.value_and_grad(scenes, loss, ALL, **arguments)


def held_fraction(scene) -> float:
    """The share of limit springs at their limit at the run's end, from the Simulator."""
    sim = wc.Simulator(scene, dt=DT, strain_limit=TAU, device="cpu")
    sim.step(STEPS)
    x = sim.positions(0)
    model = wc.Model.from_scene(scene, "cpu")
    pairs, rest = model.limit_indices.numpy(), model.limit_rest_length.numpy()
    return float(np.mean(np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) >= (1 + TAU) * rest * (1 - 1e-4)))


def test_the_reverse_sweep_matches_warps_adjoint_where_the_limiter_holds(monkeypatch):
    scenes = [corner_scene(1.0), corner_scene(0.5)]
    assert min(held_fraction(sc) for sc in scenes) > 0.2  # the limiter is active (else this is the smooth case)
    (value, grads), (value_taped, grads_taped) = run(scenes), run(scenes, fused=False, monkeypatch=monkeypatch)
    assert np.array_equal(value, value_taped)  # the same forward
    for name in ALL:
        scale = float(np.max(np.abs(grads_taped[name])))
        assert scale > 0.0 or name in ("ground_friction", "thickness"), name  # the ground's two: off the ground
        np.testing.assert_allclose(grads[name], grads_taped[name], rtol=2e-4, atol=1e-5 * scale, err_msg=name)
    # the two worlds' stiffness gradients are their own
    assert grads["k_structural"][0] != pytest.approx(grads["k_structural"][1], rel=1e-2)


@pytest.mark.parametrize("tau", [TAU, None], ids=["limiter", "no limiter"])
def test_kept_rows_steps_run_again_and_checkpoints_give_the_same_bits(monkeypatch, tau):
    scenes = [corner_scene()]
    kept = run(scenes, tau=tau)
    checkpointed = run(scenes, every=7, tau=tau)  # each segment's rows kept
    monkeypatch.setattr(fused_run, "KEEP_BYTES", 0)  # without kept rows: each step run again in the reverse
    monkeypatch.setattr(fused_run, "SEGMENT_KEEP_BYTES", 0)
    again, checkpointed_again = run(scenes, tau=tau), run(scenes, every=7, tau=tau)
    for other in (checkpointed, again, checkpointed_again):
        assert np.array_equal(kept[0], other[0])
        for name in ALL:
            assert np.array_equal(kept[1][name], other[1][name]), name


def test_the_memory_estimate_is_what_the_fused_run_allocates(monkeypatch):
    scene = corner_scene()
    held = []
    original = fused_run.FusedRun._forward

    def counting(self, first, steps, x, v, keep, state_every):
        out = original(self, first, steps, x, v, keep, state_every)
        rows, log, geometry, states = out
        held.append(sum(a.capacity for a in (rows, states, log.moves, log.springs, log.counts, geometry)
                        if a.shape[0] > 1))
        return out

    monkeypatch.setattr(fused_run.FusedRun, "_forward", counting)
    run([scene])
    estimate = wc.diff.memory_estimate(scene, duration=STEPS * DT, dt=DT, strain_limit=TAU)["cpu_fused"]
    assert estimate["keeps_rows"]
    assert held == [(STEPS + 1) * estimate["bytes_per_step"]]
    # 24 particles: 6 rows of vec3 per step, room for a logged move (a vec3 and the spring) per visit (8 sweeps),
    # each spring's inverse length and extension (2 floats)
    model = wc.Model.from_scene(scene, "cpu")
    assert estimate["bytes_per_step"] == 6 * 24 * 12 + 8 * model.limit_count * 16 + 4 + model.spring_count * 8
    checkpointed = wc.diff.memory_estimate(scene, duration=STEPS * DT, dt=DT, strain_limit=TAU,
                                           checkpoint_every=10)["cpu_fused"]
    assert checkpointed["keeps_rows"] and checkpointed["bytes_per_step"] == estimate["bytes_per_step"]
    assert checkpointed["peak_bytes"] < estimate["peak_bytes"] / 5  # 11 steps' rows of 121
    monkeypatch.setattr(fused_run, "SEGMENT_KEEP_BYTES", 10 * estimate["bytes_per_step"] - 1)  # 10 do not fit
    recomputed = wc.diff.memory_estimate(scene, duration=STEPS * DT, dt=DT, strain_limit=TAU,
                                         checkpoint_every=10)["cpu_fused"]
    assert not recomputed["keeps_rows"] and recomputed["bytes_per_step"] == 2 * 24 * 12  # the end State alone
    assert recomputed["peak_bytes"] < checkpointed["peak_bytes"]


def test_a_run_reuses_the_arrays_the_last_run_left_and_gives_the_same_bits(monkeypatch):
    scenes = [corner_scene()]
    monkeypatch.setattr(fused_run, "REUSE_BYTES", 0)
    fresh = run(scenes)  # every array new
    assert not fused_run._reusable
    monkeypatch.setattr(fused_run, "REUSE_BYTES", 64 * 2**20)
    run([corner_scene(0.5, height=0.6)])  # another run of the same shapes: leaves its arrays, its values in them
    left = {id(a) for arrays in fused_run._reusable.values() for a in arrays}
    assert left
    again = run(scenes)
    assert {id(a) for arrays in fused_run._reusable.values() for a in arrays} == left  # taken, used, left again
    assert np.array_equal(fresh[0], again[0])
    for name in ALL:
        assert np.array_equal(fresh[1][name], again[1][name]), name


def test_a_problem_run_again_reuses_its_fused_run_and_gives_the_same_bits():
    # as wc.diff.fit runs one Problem again and again: whole tape, checkpointed, whole tape again
    scene = corner_scene()
    targets = scene.cloth.positions + np.array([0.02, 0.0, -0.05])
    loss = wc.diff.PositionLoss(np.stack([targets] * 3), times=[0.04, 0.08, 0.12])
    _, problem = diff_run._setup([scene], DT, "symplectic_euler", TAU, diff_run._DEFAULT_ITERATIONS, "cpu", None,
                                 duration=STEPS * DT)
    plan = LossPlan(loss, problem, STEPS)
    runs = []
    for every in (None, 7, None):
        problem.zero_gradients()
        value = diff_run._run_and_differentiate(problem, plan, STEPS, every)
        runs.append((value, problem.gradients(ALL, world_axis=True)))
    fused = problem.fused_run
    assert fused is not None and fused.plan is plan  # made once, run three times
    fresh = run([scene])
    for value, grads in runs:
        assert np.array_equal(value, fresh[0])
        for name in ALL:
            assert np.array_equal(grads[name], fresh[1][name]), name
