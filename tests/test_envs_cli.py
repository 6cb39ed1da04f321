"""``warp-cloth envs --demo NAME --garment G``: the garment reaches the scripted episode and its step count."""

import pytest

from warp_cloth import cli
from warp_cloth.envs import scripted
from warp_cloth.errors import ConfigurationError


def test_the_garment_flag_reaches_evaluate_and_is_printed(monkeypatch, capsys):
    seen = {}

    def evaluate(name, episodes, **options):
        seen.update(options, name=name, episodes=episodes)
        return {"episodes": 1, "successes": 1, "success_rate": 1.0, "normalized_performance": 0.9}

    monkeypatch.setattr(scripted, "evaluate", evaluate)
    assert cli.main(["envs", "--demo", "Spread", "--garment", "pants", "--device", "cpu"]) == 0
    assert seen["name"] == "Spread" and seen["garment"] == "pants"
    assert "Spread (pants) with LiftAndLay: 1/1 episodes" in capsys.readouterr().out
    assert cli.main(["envs", "--demo", "Spread", "--device", "cpu"]) == 0
    assert seen["garment"] == "towel"  # the task's first garment when none is given


def test_steps_of_names_a_task_and_refuses_anything_else():
    assert scripted.steps_of("Spread", "pants") > scripted.steps_of("Spread", "towel") == scripted.STEPS["Spread"]
    with pytest.raises(ConfigurationError, match="name must be a task's name"):
        scripted.steps_of(object())
