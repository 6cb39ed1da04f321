"""wc.envs: spaces, seeding, autoreset, pickers, independent worlds, Gymnasium's checker, rewards in the loop.

Tiny towels (4 x 4 particles, 0.12 m) so every environment builds and steps in well under a second.
"""

import sys

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import warp_cloth as wc

TINY = {"width": 0.12, "height": 0.12, "spacing": 0.04}


def tiny(name, num_envs=2, device="cpu", **options):
    extra = {"variations": 1} if name == "ClothFlatten" else {}
    return wc.envs.make(name, num_envs, device=device, **{**TINY, **extra, **options})


@pytest.mark.parametrize("name", wc.envs.task_names())
def test_spaces_and_shapes(name, device):
    env = tiny(name, 3, device, observation=["keypoints", "positions", "pickers", "depth", "silhouette"],
               image_size=16)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    observations, infos = env.reset(seed=1)
    assert observations["keypoints"].shape == (3, 4, 3) and observations["positions"].shape == (3, 16, 3)
    pickers = 1 if name == "Hang" else 2  # SoftGym's cloth tasks have two; the paper's hang one arm
    assert observations["pickers"].shape == (3, pickers, 4) and observations["depth"].shape == (3, 16, 16)
    assert env.observation_space.contains(observations)
    assert env.action_space.shape == (3, pickers, 4) and env.single_action_space.shape == (pickers, 4)
    env.action_space.seed(0)
    observations, rewards, terminated, truncated, infos = env.step(env.action_space.sample())
    assert env.observation_space.contains(observations)
    assert rewards.shape == (3,) and terminated.dtype == bool and truncated.shape == (3,)
    assert infos["normalized_performance"].shape == (3,) and infos["_success"].all()
    if name not in ("ClothDrop", "Hang"):  # a hanging towel may be edge-on to the top-down camera
        assert (observations["depth"] > 0).any()
        assert np.array_equal(observations["silhouette"], (observations["depth"] > 0).astype(np.uint8))


def run_episode(env, seed, steps=3):
    env.action_space.seed(seed)
    observations, _ = env.reset(seed=seed)
    trace = [observations.copy()]
    for _ in range(steps):
        observations, rewards, _, _, _ = env.step(env.action_space.sample())
        trace += [observations.copy(), rewards.copy()]
    return trace


@pytest.mark.parametrize("name", ["ClothFlatten", "ClothFold"])
def test_same_seed_same_episode_bitwise_on_the_cpu(name):
    first = run_episode(tiny(name, size_range=(0.9, 1.1), stiffness_range=(0.5, 2.0)), 5)
    again = run_episode(tiny(name, size_range=(0.9, 1.1), stiffness_range=(0.5, 2.0)), 5)
    other = run_episode(tiny(name, size_range=(0.9, 1.1), stiffness_range=(0.5, 2.0)), 6)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not np.array_equal(first[0], other[0])
    # Per world, per seed: the two worlds of one reset draw different towels.
    env = tiny(name, size_range=(0.9, 1.1))
    env.reset(seed=5)
    assert env.cloths[0].lattice.spacing_i != env.cloths[1].lattice.spacing_i


def test_a_seeded_reset_repeats_the_episode_on_the_same_env():
    # The Simulator is kept between resets when the towels are the same: history must not leak in.
    env = tiny("ClothFold", action="pick_place")
    first = run_episode(env, 5, steps=2)
    run_episode(env, 9, steps=2)
    again = run_episode(env, 5, steps=2)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))


def test_autoreset_is_next_step():
    env = tiny("ClothFold", 2, action="pick_place", rotation=0.0, max_episode_steps=2)
    flat_corners = np.array([[-0.06, -0.06], [-0.06, 0.06], [0.06, -0.06], [0.06, 0.06]])
    observations, _ = env.reset(seed=0)
    np.testing.assert_allclose(observations[0, :, :2], flat_corners, atol=1e-6)
    fold = np.array([[-0.06, -0.06, 0.06, -0.06], [-0.06, 0.06, 0.06, 0.06]])
    nothing = np.array([[0.3, 0.3, 0.3, 0.3]] * 2)  # a pick point off the towel: the pickers stay idle
    actions = np.stack([fold, fold])
    _, _, terminated, truncated, _ = env.step(actions)
    assert not truncated.any() and not terminated.any()
    observations, rewards, _, truncated, infos = env.step(np.stack([nothing, nothing]))
    assert truncated.all() and infos["elapsed_steps"].tolist() == [2, 2]
    assert (observations[:, :2, 0] > -0.01).all()  # folded: the left corners (x = -0.06) went right
    # The next step resets both worlds, ignores the actions and returns the first observation.
    observations, rewards, terminated, truncated, infos = env.step(actions)
    assert rewards.tolist() == [0.0, 0.0] and not truncated.any() and not terminated.any()
    assert infos["elapsed_steps"].tolist() == [0, 0]
    np.testing.assert_allclose(observations[:, :, :2], np.stack([flat_corners] * 2), atol=1e-6)
    observations, rewards, _, truncated, infos = env.step(actions)  # and the new episode runs
    assert infos["elapsed_steps"].tolist() == [1, 1] and (observations[:, :2, 0] > -0.01).all()


def test_the_picker_picks_carries_and_releases_a_corner(device):
    env = tiny("ClothFold", 1, device, rotation=0.0, observation=["keypoints", "pickers"])
    observations, _ = env.reset(seed=0)
    corner = observations["keypoints"][0, 0].astype(np.float64)  # bottom_left
    idle = [0.0, 0.0, 0.05, 0.0]
    # Go to the corner without picking, then pick there and lift it by 0.04 m.
    observations, *_ = env.step(np.array([[[*corner, 0.0], idle]]))
    assert observations["pickers"][0, 0, 3] == 0.0
    observations, *_ = env.step(np.array([[[*(corner + [0.0, 0.0, 0.04]), 1.0], idle]]))
    assert observations["pickers"][0, 0, 3] == 1.0 and observations["pickers"][0, 1, 3] == 0.0
    # Carried by the picker's displacement (SoftGym's Picker.step): exactly 0.04 m up, to float32.
    np.testing.assert_allclose(observations["keypoints"][0, 0], corner + [0.0, 0.0, 0.04], atol=1e-5)
    observations, *_ = env.step(np.array([[[*(corner + [0.03, 0.0, 0.04]), 1.0], idle]]))
    np.testing.assert_allclose(observations["keypoints"][0, 0], corner + [0.03, 0.0, 0.04], atol=1e-5)
    for _ in range(3):  # let go: it falls back to the floor
        observations, *_ = env.step(np.array([[[*(corner + [0.03, 0.0, 0.04]), 0.0], idle]]))
    assert observations["pickers"][0, 0, 3] == 0.0
    assert observations["keypoints"][0, 0, 2] < 0.01


def test_acting_in_one_world_does_not_move_another():
    def run(pull):
        env = tiny("ClothFold", 3, rotation=0.3, observation="positions")
        observations, _ = env.reset(seed=2)
        corner = observations[1, 0].astype(np.float64)
        actions = np.zeros((3, 2, 4))
        actions[..., 2] = 0.05  # idle pickers above the cloth, not picking
        steps = [[*corner, 1.0], [*(corner + [0.0, 0.0, 0.05]), 1.0], [*(corner + [-0.05, 0.0, 0.05]), 1.0]]
        for step in steps:
            if pull:
                actions[1, 0] = step
            observations, rewards, *_ = env.step(actions)
        return observations, rewards

    pulled, pulled_rewards = run(True)
    still, still_rewards = run(False)
    assert np.abs(pulled[1] - still[1]).max() > 0.03  # world 1 moved
    for world in (0, 2):  # the others, bitwise the same as when world 1 did nothing
        assert np.array_equal(pulled[world], still[world]) and pulled_rewards[world] == still_rewards[world]


def test_rewards_in_the_loop_are_softgyms():
    env = tiny("ClothFold", 2, action="pick_place", observation="positions")
    start, _ = env.reset(seed=3)
    start = start.astype(np.float64)
    positions, rewards, *_ = env.step(env.action_space.sample())
    grid = np.arange(16).reshape(4, 4)
    a, b = grid[:, :2].reshape(-1), grid[:, ::-1][:, :2].reshape(-1)
    for w in range(2):
        x = positions[w].astype(np.float64)
        fixation = np.linalg.norm(x[b] - start[w][b], axis=1).mean()
        expected = -(np.linalg.norm(x[a] - x[b], axis=1).mean() + 1.2 * fixation)
        assert rewards[w] == pytest.approx(expected, rel=1e-6)
    env = tiny("ClothDrop", 1, observation="positions")
    positions, _ = env.reset(seed=0)
    target = env.episodes[0]["target"]
    _, rewards, *_ = env.step(np.concatenate([env.episodes[0]["pickers"], np.ones((2, 1))], axis=1)[None])
    x = env.sim.positions(0).astype(np.float64)
    assert rewards[0] == pytest.approx(-np.linalg.norm(x - target, axis=1).mean(), rel=1e-9)
    # ClothDrop's target: the flat towel from x = 0 along +x, centred across, on the floor.
    assert target[:, 0].min() == 0.0 and target[:, 0].max() == pytest.approx(0.12)
    assert target[:, 1].mean() == pytest.approx(0.0, abs=1e-12)


def test_check_env_passes_on_one_environment():
    env = wc.envs.make_env("ClothFold", device="cpu", render_mode="rgb_array", render_size=16, **TINY)
    check_env(env, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (16, 16, 3) and frame.dtype == np.uint8 and frame.max() > 0


def test_scripted_lay_down_succeeds_on_clothdrop():
    from warp_cloth.envs.scripted import evaluate

    result = evaluate("ClothDrop", 2, num_envs=2, device="cpu", **TINY)
    assert result["success_rate"] == 1.0 and result["normalized_performance"] > 0.8


def test_scripted_lift_hangs_the_towel_clear_of_the_floor():
    from warp_cloth.envs.scripted import evaluate

    assert evaluate("Hang", 2, num_envs=2, device="cpu", **TINY)["success_rate"] == 1.0
    env = tiny("Hang", 1, observation="positions")
    positions, infos = env.reset(seed=0)
    clearance = wc.materials.COTTON.thickness + 1e-3
    assert infos["performance"][0] == pytest.approx(positions[0, :, 2].min() - clearance)  # lying: below clearing
    held = np.concatenate([env.episodes[0]["pickers"] + [0.0, 0.0, 0.05], [[1.0]]], axis=1)
    positions, rewards, *_ = env.step(held[None])
    # Lifted 0.05 m by one corner: the corner is up, the far side still on the floor, the reward as defined.
    assert positions[0, :, 2].max() == pytest.approx(0.05 + 0.00015, abs=1e-5)
    assert rewards[0] == pytest.approx(min(positions[0, :, 2].min() - clearance, 0.0))


def test_bad_inputs_name_the_argument():
    with pytest.raises(wc.ConfigurationError, match="name must be one of"):
        wc.envs.make("ClothFlaten", 2)
    with pytest.raises(wc.ConfigurationError, match="action"):
        tiny("ClothFold", action="teleport")
    with pytest.raises(wc.ConfigurationError, match=r'not take action="pick_place".*"picker".*or "gripper"'):
        tiny("ClothDrop", action="pick_place")
    with pytest.raises(wc.ConfigurationError, match=r"ClothFold: .*unexpected keyword"):
        tiny("ClothFold", colour="red")
    env = tiny("ClothFold")
    env.reset(seed=0)
    with pytest.raises(wc.ConfigurationError, match="actions must be finite with shape"):
        env.step(np.zeros((2, 4)))


def test_the_envs_command_lists_the_tasks(capsys):
    from warp_cloth.cli import main

    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ("ClothFlatten", "ClothFold", "ClothDrop", "pick_place"))


@pytest.mark.parametrize("build", [lambda: wc.envs.make("ClothFold", 1, device="cpu"),
                                   lambda: wc.envs.make_env("ClothFold", device="cpu")], ids=["make", "make_env"])
def test_without_gymnasium_the_error_names_the_extra(build, monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium", None)  # import gymnasium now fails, as where it is not installed
    with pytest.raises(wc.ConfigurationError, match=r"pip install 'warp-cloth\[envs\]'"):
        build()
