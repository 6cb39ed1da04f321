"""Batched worlds: each world runs as it would alone, worlds never touch, and search ranks candidates."""

import dataclasses
import functools

import numpy as np
import pytest
from conftest import assert_same_run

import warp_cloth as wc
from warp_cloth import cli, colliders

TOWEL = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
GRASPS = ["bottom_left", "bottom_right", "top_left", "top_right", 1, 6, 13, 22]


def hang(grasp, **options):
    return wc.tasks.Hang(TOWEL, grasp=grasp, height=0.3, speed=0.5, **options)


def lone_run(task, duration, device="cpu", **options):
    sim = wc.Simulator(task.scene, dt=1e-3, device=device, **options)
    sim.set_positions(task.start_positions)
    sim.run(duration, fps=30)
    return sim.positions(), sim.velocities()


@pytest.mark.parametrize("worlds", [1, 3, 17])
def test_a_world_in_a_batch_matches_its_lone_run_to_the_bit(device, worlds):
    grasps = [GRASPS[k % len(GRASPS)] for k in range(worlds)]
    tasks = [hang(g) for g in grasps]
    sim = wc.Simulator([t.scene for t in tasks], dt=1e-3, device=device)
    assert sim.world_count == worlds and sim.positions().shape == (worlds * TOWEL.particle_count, 3)
    for k, task in enumerate(tasks):
        sim.set_positions(task.start_positions, world=k)
    result = sim.run(0.4, fps=30)
    assert len(result.world_metrics) == worlds
    for k in sorted({0, worlds // 2, worlds - 1}):
        x, v = lone_run(hang(grasps[k]), 0.4, device)
        assert np.array_equal(sim.positions(k), x)
        assert np.array_equal(sim.velocities(k), v)


def test_batched_worlds_with_self_collision_and_colliders_match_their_lone_runs(device):
    def task(k):
        ball = colliders.Sphere((0.15, 0.1, 0.75 + 0.02 * k), 0.05)
        t = hang(GRASPS[k], table="box")
        t.scene.add_collider(ball)
        return t

    tasks = [task(k) for k in range(3)]
    sim = wc.Simulator([t.scene for t in tasks], dt=1e-3, device=device, self_collision=True)
    for k, t in enumerate(tasks):
        sim.set_positions(t.start_positions, world=k)
    sim.run(0.3, fps=30)
    for k in range(3):
        x, _ = lone_run(task(k), 0.3, device, self_collision=True)
        assert_same_run(sim.positions(k), x, device, contact_sums=True)


def test_moving_one_worlds_gripper_changes_no_particle_of_another(device):
    still = [wc.tasks.Hang(TOWEL, grasp="bottom_left", height=1e-3, speed=0.01) for _ in range(3)]
    moving = hang("bottom_left")
    scenes = [still[0].scene, moving.scene, still[1].scene]
    sim = wc.Simulator(scenes, dt=1e-3, device=device, self_collision=True)
    for k, t in enumerate([still[0], moving, still[1]]):
        sim.set_positions(t.start_positions, world=k)
    sim.run(0.4, fps=30)
    x_alone, _ = lone_run(wc.tasks.Hang(TOWEL, grasp="bottom_left", height=1e-3, speed=0.01), 0.4, device,
                          self_collision=True)
    assert_same_run(sim.positions(0), x_alone, device, contact_sums=True)
    assert_same_run(sim.positions(2), x_alone, device, contact_sums=True)
    assert sim.positions(1)[:, 2].max() > x_alone[:, 2].max() + 0.1  # the moving one did lift


def test_worlds_must_share_topology_and_world_constants():
    a = wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))
    with pytest.raises(wc.ConfigurationError, match="scene 1 of the batch has 16 particles"):
        wc.Simulator([a, wc.Scene(wc.Cloth.grid(nx=4, ny=4, spacing=0.1))], device="cpu")
    with pytest.raises(wc.ConfigurationError, match="gravity"):
        wc.Simulator([a, wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1), gravity=(0, 0, -1))], device="cpu")
    # One wind per Simulator: a second world's own wind would be dropped in silence (wc.diff takes one per world).
    with pytest.raises(wc.ConfigurationError, match=r"scene 1 of the batch has wind \(1.0, 0.0, 0.0\)"):
        wc.Simulator([a, wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1), wind=(1, 0, 0))], device="cpu")
    sim = wc.Simulator([a, wc.Scene(wc.Cloth.grid(nx=3, ny=3, spacing=0.1))], device="cpu")
    with pytest.raises(wc.ConfigurationError, match=r"world must be an integer in 0\.\.1"):
        sim.positions(world=2)


def test_different_materials_per_world_run_on_the_csr_pass_and_match_alone(device):
    soft = wc.materials.SEED_TABLE_I
    stiff = dataclasses.replace(wc.materials.COTTON, thickness=soft.thickness)
    scenes = [wc.Scene(wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=m, plane="xz")).pin([0, 4])
              for m in (soft, stiff)]
    sim = wc.Simulator(scenes, dt=1e-4, device=device)
    assert sim.model.lattice is None  # one lattice kernel reads one set of coefficients
    sim.step(300)
    for k, material in enumerate((soft, stiff)):
        alone = wc.Simulator(wc.Scene(wc.Cloth.grid(nx=5, ny=4, spacing=0.05, material=material, plane="xz"))
                             .pin([0, 4]), dt=1e-4, device=device, spring_kernel="csr")
        alone.step(300)
        assert np.array_equal(sim.positions(k), alone.positions())


def test_search_ranks_candidates_and_the_best_replays_its_score(device):
    candidates = [{"grasp": g} for g in GRASPS[:5]] + [{"grasp": "no_such_point"}]
    result = wc.search(functools.partial(hang), candidates, metric="hang_height", device=device, batch_size=4,
                       dt=1e-3)
    good = [row for row in result.table if not row["failed"]]
    assert [row["rank"] for row in good] == list(range(1, 6))
    scores = [row["score"] for row in good]
    assert scores == sorted(scores, reverse=True)
    assert result.table[-1]["failed"] and "no point named" in result.table[-1]["reason"]
    replay = result.replay()
    assert replay.metrics["hang_height"] == result.best["score"]
    assert "failed" in result.format_table()


def test_search_reports_a_diverging_candidate_and_finishes_the_others(device):
    brittle = dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=1e6)  # far beyond dt = 1 ms

    def task(material):
        cloth = wc.garments.towel(0.3, 0.2, 0.05, material=material)
        return wc.tasks.Hang(cloth, grasp="bottom_left", height=0.3)

    materials = [wc.materials.SEED_TABLE_I, brittle, wc.materials.SEED_TABLE_I]
    result = wc.search(task, [{"material": m} for m in materials], metric="hang_height", device=device, dt=1e-3,
                       force=True, duration=0.3)
    failed = [row for row in result.table if row["failed"]]
    assert [row["index"] for row in failed] == [1]
    assert "diverged" in failed[0]["reason"]
    finished = [row for row in result.table if not row["failed"]]
    assert len(finished) == 2 and all(np.isfinite(row["score"]) for row in finished)


def test_cli_search_prints_the_ranking_and_writes_the_best_usd(tmp_path, capsys):
    out = tmp_path / "best.usd"
    code = cli.main(["search", "hang", "--grasp", "all-corners", "--duration", "0.3", "--device", "cpu",
                     "--out", str(out), "--no-progress", "--json", str(tmp_path / "rank.json")])
    assert code == 0
    text = capsys.readouterr().out
    assert "rank" in text and "top_right" in text and out.stat().st_size > 0
    assert cli.grasp_candidates(TOWEL, "edges") == sorted(
        p for p in range(TOWEL.particle_count) if p % 7 in (0, 6) or p // 7 in (0, 4))
    assert cli.grasp_candidates(TOWEL, "grid:3") == [0, 3, 6, 21, 24, 27]
    assert cli._values("bottom_left+bottom_right,3+4,0.5") == [("bottom_left", "bottom_right"), (3, 4), 0.5]


@pytest.mark.cuda
def test_cuda_batch_matches_lone_cuda_runs_and_the_cpu():
    import warp as wp

    assert wp.is_cuda_available(), "no CUDA device: run the cuda tests on a GPU machine"
    grasps = GRASPS[:5]
    tasks = [hang(g) for g in grasps]
    sim = wc.Simulator([t.scene for t in tasks], dt=1e-3, device="cuda:0", self_collision=True)
    for k, t in enumerate(tasks):
        sim.set_positions(t.start_positions, world=k)
    sim.run(0.4, fps=30)
    for k in (0, 4):
        task = hang(grasps[k])
        lone = wc.Simulator(task.scene, dt=1e-3, device="cuda:0", self_collision=True)
        lone.set_positions(task.start_positions)
        lone.run(0.4, fps=30)
        # Same launches, same order; only atomic contact sums may differ in rounding.
        np.testing.assert_allclose(sim.positions(k), lone.positions(), atol=1e-4)
        x_cpu, _ = lone_run(hang(grasps[k]), 0.4, self_collision=True)
        np.testing.assert_allclose(sim.positions(k), x_cpu, atol=2e-3)


def test_the_removed_grid_choice_is_refused_by_name():
    # Every world's particles share one spatial hash now; the old per-world grid choice would do
    # nothing, so it is refused rather than silently ignored.
    with pytest.raises(wc.ConfigurationError, match="unknown option 'self_collision_grids'"):
        wc.Simulator(hang(GRASPS[0]).scene, device="cpu", self_collision=True, self_collision_grids="per_world")


def test_a_batch_writes_the_chosen_worlds_usd_and_mesh(device, tmp_path):
    from pxr import Usd, UsdGeom

    tasks = [hang(g) for g in ("bottom_left", "top_right")]
    sim = wc.Simulator([t.scene for t in tasks], dt=1e-3, device=device)
    for k, t in enumerate(tasks):
        sim.set_positions(t.start_positions, world=k)
    result = sim.run(0.2, fps=10, usd=tmp_path / "world1.usda", usd_world=1, keep_frames=True)
    stage = Usd.Stage.Open(str(tmp_path / "world1.usda"))
    points = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/{TOWEL.name}")).GetPointsAttr().Get(2))
    np.testing.assert_array_equal(points, sim.positions(1))
    assert result.positions[-1].shape == (2 * TOWEL.particle_count, 3)
    result.export_mesh(tmp_path / "world1.obj", world=1)
    import trimesh

    mesh = trimesh.load(str(tmp_path / "world1.obj"), process=False)
    np.testing.assert_allclose(mesh.vertices, sim.positions(1), atol=1e-6)
