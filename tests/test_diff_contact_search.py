"""wc.search(..., method="gradient"): the best candidate's gripper paths refined by gradient, its gain honest."""

import functools

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.grasp_refine import _simulate

MATERIAL = wc.Material(density=0.2, k_structural=2.0, k_shear=0.2, k_bending=0.02, d_structural=0.02,
                       d_shear=0.002, d_bending=0.0005, air_damping=0.3, thickness=0.002)


def fold_task():
    cloth = wc.Cloth.grid(nx=4, ny=6, spacing=0.04, material=MATERIAL, plane="xy")
    return functools.partial(wc.tasks.Fold, cloth, speed=0.6, hold=0.1)


@pytest.mark.filterwarnings("ignore")  # the health checks warn about the fold's strain; not what this tests
def test_gradient_refinement_improves_a_fold_and_reports_what_the_simulator_measures():
    # Both candidates fold the bottom corners short of the top ones (rows 4 and 3 of 6): the best still
    # leaves the halves apart, and moving its paths' waypoints lowers the fold error.
    candidates = [{"targets": (16, 19)}, {"targets": (12, 15)}]
    result = wc.search(fold_task(), candidates, metric="fold_error", method="gradient", dt=2e-3, gradient_steps=2,
                       gradient_step_size=0.02)
    report = result.refinement
    assert report["batched_score"] == result.best["score"]  # the best candidate, rebuilt, as the batch ran it
    first = report["steps"][0]
    assert first["accepted"] and report["steps"][1]["loss"] < first["loss"]  # the surrogate went down too
    assert report["gain"] > 0.02 and report["score"] == pytest.approx(report["batched_score"] - report["gain"])
    # The refined task (IK along the refined waypoints), simulated afresh, scores what the report says.
    again, _ = _simulate(report["task"], "fold_error", result.best["dt"], result.best["duration"], 30.0, {})
    assert again == report["score"]
    assert len(report["waypoints"]) == 2 and np.any(report["waypoints"][0] != wc.diff.gripper_waypoints(
        result.task(**result.best["candidate"]).scene)[0])


def test_gradient_search_needs_a_metric_with_a_surrogate_and_a_known_method():
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.04, material=MATERIAL, plane="xy")
    task = functools.partial(wc.tasks.Hang, cloth, height=0.05)
    with pytest.raises(wc.ConfigurationError, match="fold_error"):
        wc.search(task, [{"grasp": 0}], metric="hang_height", method="gradient", dt=2e-3, duration=0.05)
    with pytest.raises(wc.ConfigurationError, match="method"):
        wc.search(task, [{"grasp": 0}], metric="hang_height", method="newton", dt=2e-3, duration=0.05)


def test_gradient_keywords_without_the_gradient_method_and_misspelt_options_are_refused_before_any_run():
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.04, material=MATERIAL, plane="xy")
    task = functools.partial(wc.tasks.Hang, cloth, height=0.05)
    with pytest.raises(wc.ConfigurationError, match="gradient_steps refine by gradient: pass method='gradient'"):
        wc.search(task, [{"grasp": 0}], metric="hang_height", dt=2e-3, duration=0.05, gradient_steps=3)
    # a Simulator keyword misspelt: one error naming it, not every candidate failing alone
    with pytest.raises(wc.ConfigurationError, match="unknown option 'gradient_step'"):
        wc.search(task, [{"grasp": 0}], metric="fold_error", method="gradient", dt=2e-3, duration=0.05,
                  gradient_step=0.1)
    with pytest.raises(wc.ConfigurationError, match="did you mean 'strain_limit'"):
        wc.search(task, [{"grasp": 0}], metric="hang_height", dt=2e-3, duration=0.05, strain_limt=0.1)


@pytest.mark.filterwarnings("ignore")  # the fold's health warnings; not what this tests
def test_cli_search_method_gradient_prints_and_writes_the_refined_run(tmp_path, capsys):
    import re

    from warp_cloth import cli
    from warp_cloth.cli_commands import scene_path
    from warp_cloth.scenefile import load_scene_file

    out = tmp_path / "fold_best.usd"
    code = cli.main(["search", "fold", "--vary", "speed=0.3,0.4", "--method", "gradient", "--gradient-steps", "1",
                     "--device", "cpu", "--no-progress", "--out", str(out)])
    assert code == 0 and out.stat().st_size > 0
    line = re.search(r"fold_error ([\d.]+) batched -> ([\d.]+) refined", capsys.readouterr().out)
    assert line, "the CLI prints the batched and the refined score"
    # The same search through the API: the CLI's refined run (the USD it wrote) scores what refinement reports.
    scene_file = load_scene_file(scene_path("fold"))
    result = wc.search(scene_file.task_factory(), [{"speed": 0.3}, {"speed": 0.4}], metric="fold_error",
                       dt=scene_file.solver["dt"], device="cpu", method="gradient", gradient_steps=1,
                       strain_limit=scene_file.solver["strain_limit"],
                       self_collision=scene_file.solver["self_collision"])
    assert float(line.group(1)) == pytest.approx(result.refinement["batched_score"], rel=1e-4)
    assert float(line.group(2)) == pytest.approx(result.refinement["score"], rel=1e-4)
    assert result.refinement["score"] < result.refinement["batched_score"]


def test_a_gradient_search_that_cannot_refine_is_refused_before_any_candidate_runs():
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.04, material=MATERIAL, plane="xy")
    runs = []

    def task(**candidate):
        runs.append(candidate)
        return wc.tasks.Hang(cloth, height=0.05, **candidate)

    with pytest.raises(wc.ConfigurationError, match=r"rank by coverage .* or fold_error"):
        wc.search(task, [{"grasp": 0}], metric="hang_height", method="gradient", dt=2e-3, duration=0.05)
    with pytest.raises(wc.ConfigurationError, match="gradient_steps must be >= 1"):
        wc.search(task, [{"grasp": 0}], metric="fold_error", method="gradient", dt=2e-3, duration=0.05,
                  gradient_steps=0)
    assert runs == []  # no task was built, nothing simulated
