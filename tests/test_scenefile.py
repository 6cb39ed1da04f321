"""TOML scene files: the built-ins reproduce the Python scenes; bad files say what is wrong."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.experiments import seed_hanging_scene
from warp_cloth.scenefile import builtin_scene_files, load_scene_file


def test_the_hang_scene_file_is_the_seed_experiment():
    from_file = load_scene_file("hang")
    a = wc.Simulator(from_file.scene, device="cpu", **from_file.solver)
    b = wc.Simulator(seed_hanging_scene(), dt=1e-3, strain_limit=0.1, device="cpu")
    a.step(300)
    b.step(300)
    assert np.array_equal(a.positions(), b.positions())
    assert from_file.run == {"duration": 4.0, "fps": 30.0}


def test_a_task_scene_file_runs_its_task():
    scene_file = load_scene_file(builtin_scene_files()["towel_spread"])
    solver = dict(scene_file.solver)
    result = scene_file.task.run(dt=solver.pop("dt"), device="cpu", **solver)
    assert result.metrics["coverage"] > 0.8


@pytest.mark.parametrize(("text", "message"), [
    ("[cloth]\nkind = 'grid'\nnx = 3\nny = 3\nspacing = 0.1\ncolour = 'red'\n", r"unknown key\(s\) \['colour'\]"),
    ("[cloth]\nkind = 'grid'\nnx = 3\nny = 3\nspacing = 0.1\n[physics]\n", "unknown key.*top level"),
    ("[cloth]\nkind = 'felt'\n", "kind must be one of"),
    ("[cloth]\nkind = 'towel'\nmaterial = 'tweed'\n", "not a preset"),
    ("[world]\nground = true\n", "no \\[cloth\\]"),
    ("[cloth\nkind = 'towel'\n", "not valid TOML"),
    ("[cloth]\nkind = 'grid'\nnx = 1\nny = 3\nspacing = 0.1\n", "nx must be >= 2"),
    ("[cloth]\nkind = 'towel'\n[world]\npins = ['collar']\n", "no point named 'collar'"),
    ("[cloth]\nkind = 'towel'\n[task]\nkind = 'hang'\nlift = 1\n", r"unknown key\(s\) \['lift'\] in \[task \(hang\)\]"),
])
def test_a_bad_scene_file_says_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_scene_file(path)


def test_cli_shows_and_runs_a_scene_file(tmp_path, capsys):
    assert cli.main(["scenes", "--show", "hang"]) == 0
    text = capsys.readouterr().out
    assert "[cloth]" in text and "seed_table_i" in text
    path = tmp_path / "mine.toml"
    path.write_text(text.replace("duration = 4.0", "duration = 0.2"))
    out = tmp_path / "mine.usd"
    assert cli.main(["run", str(path), "--out", str(out), "--no-progress", "--device", "cpu"]) == 0
    assert out.stat().st_size > 0
    assert cli.main(["run", "nonsense", "--no-progress"]) == 1
