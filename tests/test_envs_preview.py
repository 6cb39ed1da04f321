"""wc.envs.record and ``warp-cloth envs --demo NAME --preview PATH``: one episode's frames, drawn by the preview writer.

A 6 x 6 towel (0.2 m) and a few steps, so each recording takes about a second on the CPU.
"""

import numpy as np
import pytest
from PIL import Image

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.envs.scripted import POLICIES

TOWEL = {"width": 0.2, "height": 0.2, "spacing": 0.04}
STEPS = 6


@pytest.fixture(scope="module")
def recording():
    return wc.envs.record("Unfold", steps=STEPS, seed=3, device="cpu", **TOWEL)


def test_the_frames_are_the_episode_of_world_0_after_the_reset_and_each_step(recording):
    # The same episode stepped by hand (bitwise on the CPU): the states after the reset and after each step.
    env = wc.envs.make("Unfold", 1, device="cpu", action="picker", max_episode_steps=STEPS, **TOWEL)
    env.reset(seed=3)
    policy = POLICIES["Unfold"](env)
    expected, pickers = [env.sim.positions(0).copy()], [env.pickers.position[0].copy()]
    for _ in range(STEPS):
        env.step(policy())
        expected.append(env.sim.positions(0).copy())
        pickers.append(env.pickers.position[0].copy())
    frames = recording.frames
    assert recording.steps == STEPS and frames.count == STEPS + 1
    for got, want in zip(frames.positions, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    spheres = [(c, poses) for c, poses in frames.colliders if c.name.startswith("picker_")]
    assert len(spheres) == env.task.pickers
    for k, (_, poses) in enumerate(spheres):
        np.testing.assert_allclose([pose[:3, 3] for pose in poses], [p[k] for p in pickers])
    assert frames.ground == 0.0
    # A picker action lasts PICKER_FRAMES frames of 1/60 s: the animation plays in real time.
    from warp_cloth.envs.actions import PICKER_FRAMES
    from warp_cloth.envs.vector import FRAME_TIME

    assert frames.fps == pytest.approx(1.0 / (PICKER_FRAMES * FRAME_TIME), rel=1e-6)
    env.close()


def test_the_gif_has_one_frame_per_recorded_step_at_its_size_and_shows_the_cloth_move(recording, tmp_path):
    gif = recording.preview(tmp_path / "unfold.gif", width=80, height=60, device="cpu")
    frames = recording.frames
    # Pillow merges a frame identical to the one before into it (adding its duration): a step in which neither
    # the towel nor a picker moved (the picker's pick, at rest) shows as a longer frame, not a second one.
    pickers = np.array([[pose[:3, 3] for pose in poses] for c, poses in frames.colliders
                        if c.name.startswith("picker_")])
    still = [np.abs(frames.positions[k + 1] - frames.positions[k]).max() < 1e-5 and
             np.abs(pickers[:, k + 1] - pickers[:, k]).max() < 1e-5 for k in range(STEPS)]
    assert sum(still) == 1  # this seed's step 2: the picker picks where it stands
    with Image.open(gif) as image:
        assert image.size == (80, 60)
        assert image.n_frames == STEPS + 1 - sum(still)
        pictures, duration = [], 0
        for k in range(image.n_frames):
            image.seek(k)
            duration += image.info["duration"]
            pictures.append(np.asarray(image.convert("RGB"), dtype=np.int16))
    # one recorded step each, in real time (a GIF stores whole centiseconds)
    assert abs(duration - (STEPS + 1) * round(1000.0 / frames.fps)) <= 10 * len(pictures)
    moved = np.abs(recording.frames.positions[-1] - recording.frames.positions[0]).max()
    assert moved > 0.05  # the towel was lifted: the pictures must differ too
    assert np.abs(pictures[-1] - pictures[0]).max() > 50
    assert np.count_nonzero(np.abs(pictures[-1] - pictures[0]).sum(axis=2) > 30) > 40


def test_the_cli_writes_the_preview(tmp_path, capsys):
    sheet = tmp_path / "unfold.png"
    assert cli.main(["envs", "--demo", "Unfold", "--preview", str(sheet), "--preview-size", "64x48",
                     "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "Unfold (towel) with KeyPointRegrasp" in out and f"to {sheet}" in out
    with Image.open(sheet) as image:  # 6 frames in 3 columns, each with a 20-pixel caption
        assert image.size == (3 * 64, 2 * (48 + 20))


@pytest.mark.parametrize("extra, flag", [
    (["--preview", "x.gif"], "--preview needs --demo"),
    (["--demo", "Unfold", "--preview", "x.txt"], "--preview x.txt"),
    (["--demo", "Unfold", "--preview", "no/such/folder/x.gif"], "--preview no/such/folder/x.gif"),
    (["--demo", "Unfold", "--preview", "x.gif", "--preview-size", "64"], "--preview-size 64"),
    (["--demo", "Unfold", "--preview", "x.gif", "--evaluate", "3"], "--evaluate 3"),
])
def test_bad_preview_input_names_the_flag_before_any_episode(extra, flag, tmp_path, monkeypatch, capsys):
    import warp_cloth.envs.preview as preview

    def no_episode(*args, **kwargs):
        raise AssertionError("the episode ran before its flags were checked")

    monkeypatch.setattr(preview, "record", no_episode)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["envs", *extra]) == 1
    assert flag in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_record_refuses_bad_arguments():
    with pytest.raises(wc.ConfigurationError, match="action='picker'"):
        wc.envs.record("Unfold", action="pick_place", device="cpu", **TOWEL)
    with pytest.raises(wc.ConfigurationError, match="policy must be a callable"):
        wc.envs.record("Unfold", policy="lowest", device="cpu", **TOWEL)
    with pytest.raises(wc.ConfigurationError, match="name must be one of"):
        wc.envs.record("Unfolds", device="cpu")


def test_record_takes_any_policy_and_stops_when_the_episode_ends():
    random = wc.envs.record("ClothFold", steps=2, seed=0, device="cpu", action="pick_place",
                            policy=lambda env: env.action_space.sample(), **TOWEL)
    assert random.steps == 2 and random.frames.count == 3
    # Hang's Lift reaches the hang within its 4 lifting steps: with terminate_on_success the episode ends there.
    hang = wc.envs.record("Hang", steps=20, device="cpu", terminate_on_success=True, **TOWEL)
    assert hang.success and hang.steps <= 4 and hang.frames.count == hang.steps + 1
