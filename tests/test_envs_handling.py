"""wc.envs: Unfold and Spread, shirts and pants, and camera pose noise.

Tiny garments (a 0.2 m towel at 0.02 m, a coarse shirt and pants) so each test runs in seconds on the CPU.
"""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth.envs.scripted import POLICIES, STEPS
from warp_cloth.vision.camera import Camera

TOWEL = {"width": 0.2, "height": 0.2, "spacing": 0.02}
COARSE = {"shirt": {"garment": "shirt", "spacing": 0.06}, "pants": {"garment": "pants", "spacing": 0.06}}


def test_the_scripted_lowest_point_regrasp_unfolds_a_towel_from_a_seeded_crumple():
    env = wc.envs.make("Unfold", 1, device="cpu", observation="positions", **TOWEL)
    start, infos = env.reset(seed=1)
    flat = env.cloths[0].positions.astype(np.float64)
    corners = env.cloths[0].indices(["bottom_left", "top_left", "bottom_right", "top_right"])
    # Crumpled: the corners are not where a flat towel (turned any way) would put them.
    x = start[0].astype(np.float64)
    assert abs(np.linalg.norm(x[corners[0]] - x[corners[3]]) - np.linalg.norm(flat[corners[0]] - flat[corners[3]])) \
        > 0.03 and not infos["success"][0]
    policy = POLICIES["Unfold"](env)
    for _ in range(STEPS["Unfold"]):
        observations, _, _, _, infos = env.step(policy())
    assert infos["success"][0]
    # Checked here from the particles and the grasps alone: held by two distinct corners (within 1.5
    # spacings on the flat towel), clear of the floor, and the horizontal extent along the line between
    # the grasps at least 0.8 of those corners' flat distance.
    x = observations[0].astype(np.float64)
    held = env.pickers.held[0]
    assert (held >= 0).all()
    nearest = [corners[np.argmin(np.linalg.norm(flat[corners] - flat[p], axis=1))] for p in held]
    assert nearest[0] != nearest[1]
    assert all(np.linalg.norm(flat[p] - flat[c]) <= 1.5 * 0.02 + 1e-9 for p, c in zip(held, nearest, strict=True))
    assert x[:, 2].min() > 0.001
    line = (x[held[1], :2] - x[held[0], :2]) / np.linalg.norm(x[held[1], :2] - x[held[0], :2])
    hung_width = np.ptp(x[:, :2] @ line)
    assert hung_width / np.linalg.norm(flat[nearest[1]] - flat[nearest[0]]) >= 0.8


def hung_towel(nx=6, spacing=0.04, top=0.5):
    """A towel hanging straight down in the x-z plane from its top row, and the same from one corner."""
    i, j = np.tile(np.arange(nx), nx), np.repeat(np.arange(nx), nx)
    by_edge = np.stack([i * spacing - 0.1, np.zeros(nx * nx), top - (nx - 1 - j) * spacing], axis=1)
    diagonal = (i + (nx - 1 - j)) * spacing / np.sqrt(2)  # a diamond: the top_left corner held
    across = (i - (nx - 1 - j)) * spacing / np.sqrt(2)
    by_corner = np.stack([across, np.zeros(nx * nx), top - diagonal], axis=1)
    return by_edge, by_corner


def test_unfold_measures_hand_made_hanging_towels():
    env = wc.envs.make("Unfold", 1, device="cpu", width=0.2, height=0.2, spacing=0.04)  # 6 x 6, as hung_towel
    env.reset(seed=0)
    episode, task = env.episodes[0], env.task
    by_edge, by_corner = hung_towel()
    m = task.measure(by_edge, episode)  # by the top corners, spread: width 0.2 of a flat 0.2
    assert m["cleared"] and m["at_top"] and m["width_ratio"] == pytest.approx(1.0, abs=1e-6)
    assert task.success(m, 0.0) and m["performance"] == pytest.approx(1.0)
    squeezed = by_edge.copy()
    squeezed[:, 0] *= 0.5  # the grasps drawn in to half the width
    m = task.measure(squeezed, episode)
    assert m["width_ratio"] == pytest.approx(0.5, abs=1e-6) and not task.success(m, 0.0)
    m = task.measure(by_corner, episode)  # one corner up: no second target at the top
    assert not m["at_top"] and m["performance"] == 0.0 and not task.success(m, 0.0)
    on_floor = by_edge.copy()
    on_floor[:, 2] -= on_floor[:, 2].min()  # the bottom row on the floor
    assert not task.success(task.measure(on_floor, episode), 0.0)


@pytest.mark.parametrize("garment", ["shirt", "pants"])
@pytest.mark.parametrize("name", ["ClothFlatten", "ClothFold", "Hang", "Unfold", "Spread"])
def test_shirt_and_pants_spaces_and_shapes(name, garment):
    # Every task but ClothDrop (SoftGym's flat rectangular target) takes a shirt and pants.
    options = {**COARSE[garment], **({"variations": 1} if name == "ClothFlatten" else {})}
    env = wc.envs.make(name, 2, device="cpu", observation=["keypoints", "positions", "pickers"], **options)
    observations, infos = env.reset(seed=3)
    names = {"shirt": ["left_hem", "left_shoulder", "right_hem", "right_shoulder", "left_sleeve", "right_sleeve",
                       "collar"], "pants": ["left_leg", "waist_left", "right_leg", "waist_right"]}[garment]
    n = env.cloths[0].particle_count
    assert (env.cloths[0].layer == 1).sum() == (env.cloths[0].layer == 0).sum() == n // 2  # two layers sewn
    assert "stitch" in env.cloths[0].springs
    assert observations["keypoints"].shape == (2, len(names), 3) and observations["positions"].shape == (2, n, 3)
    assert env.observation_space.contains(observations)
    np.testing.assert_array_equal(observations["keypoints"][0],
                                  observations["positions"][0][env.cloths[0].indices(names)])
    left, right = env.cloths[0].positions[env.cloths[0].indices(names[:2])], \
        env.cloths[0].positions[env.cloths[0].indices(names[2:4])]
    np.testing.assert_allclose(left[:, 0], -right[:, 0], atol=0.031)  # 0, 1 on the left mirror 2, 3
    assert (left[:, 0] < 0).all()
    env.action_space.seed(0)
    observations, rewards, _, _, infos = env.step(env.action_space.sample())
    assert env.observation_space.contains(observations) and np.isfinite(rewards).all()
    assert not infos["diverged"].any()


def test_a_garment_a_task_cannot_take_is_refused():
    with pytest.raises(wc.ConfigurationError, match="garment"):
        wc.envs.make("ClothDrop", 1, device="cpu", garment="shirt")
    with pytest.raises(wc.ConfigurationError, match="garment"):
        wc.envs.make("Unfold", 1, device="cpu", garment="sock")
    with pytest.raises(wc.ConfigurationError, match="camera_noise"):
        wc.envs.make("ClothFold", 1, device="cpu", camera_noise=(-0.1, 0.0))


def noisy(seed, noise, worlds=2, **options):
    env = wc.envs.make("ClothFold", worlds, device="cpu", observation="depth", image_size=32, rotation=0.0,
                       camera_noise=noise, width=0.12, height=0.12, spacing=0.04, **options)
    observations, _ = env.reset(seed=seed)
    return env, observations


def test_camera_noise_is_seeded_per_world_and_bitwise():
    _, first = noisy(4, (0.01, 0.05))
    _, again = noisy(4, (0.01, 0.05))
    _, other = noisy(5, (0.01, 0.05))
    _, still = noisy(4, (0.0, 0.0))
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    assert np.array_equal(still[0], still[1])  # the same flat towel, the same camera
    assert not np.array_equal(first[0], first[1])  # each world its own camera
    env, _ = noisy(4, (0.0, 0.0))
    assert "camera_pose" not in env.episodes[0]  # no noise asked: the world's stream is not drawn on


def test_a_moved_camera_sees_the_towel_shifted_by_the_pinhole_projection():
    env, noise_free = noisy(7, (0.0, 0.0), worlds=1)
    env_moved, moved = noisy(7, (0.02, 0.0), worlds=1)
    pose = env_moved.episodes[0]["camera_pose"]
    dx, dy, dz = pose["eye"]
    height = env.task.camera_height() + dz
    focal = 16 / np.tan(np.radians(58.5) / 2)  # pixels: half the image over tan(half the field of view)

    def centre(depth):
        rows, columns = np.nonzero(depth[0] > 0)
        return columns.mean(), rows.mean()

    (c0, r0), (c1, r1) = centre(noise_free), centre(moved)
    # Image right is +x, image up is +y (rows grow downwards): the towel moves against the camera.
    assert c1 - c0 == pytest.approx(-dx * focal / height, abs=1.0)
    assert r1 - r0 == pytest.approx(dy * focal / height, abs=1.0)
    assert isinstance(env_moved.observer.camera(32, pose), Camera)


def test_unfold_worlds_stay_independent():
    def world0(second_seed):
        env = wc.envs.make("Unfold", 2, device="cpu", observation="positions", width=0.2, height=0.2, spacing=0.04)
        env.reset(seed=[11, second_seed])
        policy = POLICIES["Unfold"](env)
        trace = []
        for _ in range(14):
            observations, rewards, *_ = env.step(policy())
            trace.append((observations[0].copy(), rewards[0]))
        return trace, observations[1]

    a, other_a = world0(12)
    b, other_b = world0(13)
    assert not np.array_equal(other_a, other_b)
    assert all(np.array_equal(x, y) and r == s for (x, r), (y, s) in zip(a, b, strict=True))
