"""Pictures of a run: shaded frames (Lambert against a known light), labels where projections put things,
the GIF/MP4 animation and the PNG contact sheet, the default camera, bad input, and ``run --preview``."""

import numpy as np
import pytest
from PIL import Image

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.scenefile import load_scene_file
from warp_cloth.vision import Camera, SceneFrames, default_camera, render_image
from warp_cloth.vision.shading import COLORS

SMALL = {"width": 160, "height": 120}


@pytest.fixture(scope="module")
def pinned_run():
    """The paper's cloth pinned by a corner, 0.2 s at 30 fps: 7 frames, falling."""
    scene_file = load_scene_file("pinned")
    return wc.Simulator(scene_file.scene, **scene_file.solver, device="cpu").run(0.2, fps=30, keep_frames=True)


@pytest.fixture(scope="module")
def hang_run():
    """The paper's hanging task (a UR5 on the table), its first 0.1 s."""
    return load_scene_file("hang").task.run(duration=0.1, keep_frames=True, device="cpu")


def flat_square(tilt_deg: float, flip: bool = False) -> SceneFrames:
    """A 0.4 m square cloth (one quad) at the origin, turned by ``tilt_deg`` about the x axis."""
    corners = np.array([[-0.2, -0.2, 0.0], [0.2, -0.2, 0.0], [0.2, 0.2, 0.0], [-0.2, 0.2, 0.0]])
    a = np.deg2rad(tilt_deg)
    turn = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    faces = np.array([[0, 3, 2, 1]] if flip else [[0, 1, 2, 3]])
    return SceneFrames(faces=faces, positions=[corners @ turn.T])


def test_a_tilted_flat_cloth_has_the_lambert_value_of_its_normal_against_the_light():
    camera = Camera.looking_at(eye=(0.0, 0.0, 2.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), **SMALL)
    light, ambient = np.array([0.0, 0.3, 1.0]), 0.25
    albedo = np.asarray(COLORS["cloth"])
    for tilt in (0.0, 35.0, 70.0, -50.0):
        for flip in (False, True):  # two-sided: the winding does not matter, only the side the camera sees
            image = render_image(flat_square(tilt, flip), camera, light=light, ambient=ambient, shadows=False)
            a = np.deg2rad(tilt)
            normal = np.array([0.0, -np.sin(a), np.cos(a)])  # the +z normal turned, facing the camera above
            lambert = max(normal @ light / np.linalg.norm(light), 0.0)
            expected = 255.0 * albedo * (ambient + (1.0 - ambient) * lambert)
            np.testing.assert_allclose(image[60, 80], expected, atol=1.0, err_msg=f"tilt {tilt}, flip {flip}")
    # lit from behind, the side the camera sees gets only the ambient share
    image = render_image(flat_square(0.0), camera, light=(0.0, 0.0, -1.0), ambient=ambient, shadows=False)
    np.testing.assert_allclose(image[60, 80], 255.0 * albedo * ambient, atol=1.0)


def test_a_cloth_over_another_casts_a_shadow_only_with_shadows_on():
    # a 0.2 m sheet 0.3 m above a 0.4 m one, lit from straight above: its shadow is |x|, |y| <= 0.1 below
    upper, lower = flat_square(0.0).positions[0] * 0.5 + [0.0, 0.0, 0.3], flat_square(0.0).positions[0]
    both = SceneFrames(faces=np.array([[0, 1, 2, 3], [4, 5, 6, 7]]), positions=[np.concatenate([upper, lower])])
    camera = Camera.looking_at(eye=(1.5, 0.0, 1.0), target=(0.0, 0.0, 0.0), **SMALL)  # sees under the upper one
    in_shadow, lit = (camera.project([p])[0].astype(int) for p in ([-0.08, -0.08, 0.0], [0.15, 0.15, 0.0]))
    albedo = 255.0 * np.asarray(COLORS["cloth"])
    shaded = render_image(both, camera, light=(0, 0, 1), ambient=0.2)
    np.testing.assert_allclose(shaded[in_shadow[1], in_shadow[0]], albedo * 0.2, atol=1.0)
    np.testing.assert_allclose(shaded[lit[1], lit[0]], albedo, atol=1.0)  # 0.2 + 0.8 * cos 0
    plain = render_image(both, camera, light=(0, 0, 1), ambient=0.2, shadows=False)
    np.testing.assert_allclose(plain[in_shadow[1], in_shadow[0]], albedo, atol=1.0)


def test_the_ground_the_cloth_and_the_arm_appear_where_their_projections_say(hang_run):
    camera = default_camera(hang_run, **SMALL)
    rgb, labels, names = render_image(hang_run, camera, frame=0, labels=True)
    frames = hang_run.scene_frames
    cloth = frames.positions[0]
    assert names[:2] == ["ground", "towel"] and "UR5" in names
    # a particle far from the arm (the grasp is the bottom-right corner; the arm stands at -y)
    far_corner = cloth[np.argmax(cloth[:, 1] - cloth[:, 0])] + [0.04, -0.04, 0.0]
    # the middle of the upper arm's axis, from the arm's own kinematics at t = 0
    gripper = load_scene_file("hang").task.scene.grippers[0]
    joints = [f[:3, 3] for f in gripper.arm.frames(gripper.trajectory.q(0.0))]
    upper_arm = 0.5 * (joints[2] + joints[3])
    ground = [cloth[:, 0].min() - 0.2, cloth[:, 1].max() + 0.2, frames.ground]
    for point, name in ((far_corner, "towel"), (upper_arm, "UR5"), (ground, "ground")):
        column, row = camera.project([point])[0]
        assert 0 <= column < 160 and 0 <= row < 120, name
        assert names[labels[int(row), int(column)]] == name, name
    # the ground is a checker of two colours, lit or in shadow, never the cloth's or the arm's
    ground_pixels = rgb[labels == 0].astype(float)
    assert ground_pixels.size and np.all(np.abs(ground_pixels[:, 0] - ground_pixels[:, 2]) < 8)


def test_the_default_camera_sees_every_particle_of_every_frame(hang_run, pinned_run):
    for run in (hang_run, pinned_run):
        camera = default_camera(run, **SMALL)
        for positions in run.scene_frames.positions:
            pixels = camera.project(positions)
            assert np.all((pixels >= 0) & (pixels < [160, 120]))
        # and it is not needlessly far: the cloth's largest extent spans a fair share of the image
        pixels = camera.project(np.concatenate(run.scene_frames.positions))
        assert max(np.ptp(pixels[:, 0]) / 160, np.ptp(pixels[:, 1]) / 120) > 0.3


def test_the_gif_has_every_frame_at_its_size_and_the_frames_change_as_the_cloth_falls(tmp_path, pinned_run):
    path = pinned_run.preview(tmp_path / "pinned.gif", **SMALL)
    assert path == tmp_path / "pinned.gif"
    with Image.open(path) as gif:
        assert gif.n_frames == pinned_run.frames + 1 == 7
        assert gif.size == (160, 120)
        pictures = []
        for k in range(gif.n_frames):
            gif.seek(k)
            pictures.append(np.asarray(gif.convert("RGB"), dtype=float))
    changes = [np.abs(pictures[k + 1] - pictures[k]).max(axis=2) > 30 for k in range(6)]
    assert all(change.sum() > 20 for change in changes)  # pixels the cloth left or entered, every frame
    assert [p.name for p in tmp_path.iterdir()] == ["pinned.gif"]


def test_the_contact_sheet_holds_the_chosen_frames_as_rendered(tmp_path, pinned_run):
    path = pinned_run.preview(tmp_path / "sheet.png", frames=[0, 3, -1], **SMALL)
    sheet = np.asarray(Image.open(path).convert("RGB"))
    assert sheet.shape == (120 + 20, 3 * 160, 3)
    camera = default_camera(pinned_run, **SMALL)
    tiles = [sheet[:120, n * 160:(n + 1) * 160] for n in range(3)]
    for tile, k in zip(tiles, (0, 3, 6), strict=True):
        np.testing.assert_array_equal(tile, render_image(pinned_run, camera, frame=k))
    assert np.abs(tiles[0].astype(int) - tiles[2]).max() > 30
    two_rows = np.asarray(Image.open(pinned_run.preview(tmp_path / "s2.png", frames=[0, 1, 2, 3], columns=2,
                                                        **SMALL)))
    assert two_rows.shape[:2] == (2 * 140, 2 * 160)


def test_an_mp4_has_every_frame(tmp_path, pinned_run):
    import imageio.v2 as imageio

    path = pinned_run.preview(tmp_path / "pinned.mp4", **SMALL)
    reader = imageio.get_reader(path)
    try:
        frames = [frame for frame in reader]
    finally:
        reader.close()
    assert len(frames) == 7 and frames[0].shape == (120, 160, 3)


def test_an_mp4_without_the_video_extra_says_how_to_get_it_before_drawing(tmp_path, pinned_run, monkeypatch):
    import sys

    from warp_cloth.vision import shading

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if not installed: its import fails
    monkeypatch.setattr(shading.ShadedRenderer, "image", lambda *a: pytest.fail("drew before refusing"))
    with pytest.raises(wc.ConfigurationError, match=r"warp-cloth\[video\]"):
        pinned_run.preview(tmp_path / "pinned.mp4")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("options", "message"), [
    ({"path": "run.bmp"}, r"\.bmp is not one a preview writes; use \.gif or \.mp4"),
    ({"path": "run"}, r"\(none\)"),
    ({"frames": [7]}, r"frames: frame 7 is out of range; this run has frames 0\.\.6"),
    ({"frames": [-8]}, "out of range"),
    ({"frames": [1.5]}, "frames"),
    ({"frames": []}, "frames is empty"),
    ({"frames": "0,1"}, "list of frame indices"),
    ({"camera": "front"}, "camera must be a warp_cloth.vision.Camera"),
    ({"fps": 0}, "fps"),
    ({"width": 0}, "width"),
    ({"ambient": 2.0}, "ambient"),
    ({"light": (0, 0, 0)}, "light"),
])
def test_bad_preview_input_is_refused_naming_it_and_writes_nothing(tmp_path, pinned_run, options, message):
    options = {"path": "run.gif", **options}
    path = tmp_path / options.pop("path")
    with pytest.raises(wc.ConfigurationError, match=message):
        pinned_run.preview(path, **options)
    assert not list(tmp_path.iterdir())


def test_a_run_that_kept_no_frames_says_how_to_keep_them(tmp_path):
    scene_file = load_scene_file("pinned")
    result = wc.Simulator(scene_file.scene, **scene_file.solver, device="cpu").run(0.05, fps=30)
    assert result.scene_frames is None
    with pytest.raises(wc.ConfigurationError, match="keep_frames=True"):
        result.preview(tmp_path / "x.gif")
    with pytest.raises(wc.ConfigurationError, match=r"folder .* does not exist"):
        wc.Simulator(scene_file.scene, **scene_file.solver, device="cpu").run(0.05, keep_frames=True).preview(
            tmp_path / "nowhere" / "x.gif")


def test_a_cloth_without_faces_is_refused_by_name():
    with pytest.raises(wc.ConfigurationError, match="cloth 'dots' has no faces"):
        render_image(SceneFrames(faces=None, positions=[np.zeros((3, 3))], cloth_name="dots"),
                     Camera.looking_at(eye=(0, -1, 0), target=(0, 0, 0), **SMALL))


def test_a_simulator_is_drawn_as_its_current_state():
    scene_file = load_scene_file("pinned")
    sim = wc.Simulator(scene_file.scene, **scene_file.solver, device="cpu")
    before = render_image(sim, **SMALL)
    camera = default_camera(sim, **SMALL)
    sim.run(0.3, fps=10)
    after, labels, names = render_image(sim, camera, labels=True)
    assert np.abs(before.astype(int) - render_image(sim, camera)).max() > 30
    assert (labels == names.index("towel")).sum() > 50 and after.shape == (120, 160, 3)


def test_run_preview_from_the_command_line(tmp_path, capsys):
    gif, usd = tmp_path / "p.gif", tmp_path / "p.usd"
    argv = ["run", "pinned", "--duration", "0.1", "--out", str(usd), "--no-progress", "--device", "cpu"]
    assert cli.main([*argv, "--preview", str(gif), "--preview-size", "80x60"]) == 0
    with Image.open(gif) as picture:
        assert picture.n_frames == 4 and picture.size == (80, 60)
    assert f"to {gif}" in capsys.readouterr().out
    usd.unlink()
    for flag, value, message in (("--preview", str(tmp_path / "p.bmp"), "--preview .* must end in .gif, .mp4, .png"),
                                 ("--preview-size", "big", "--preview-size big: give the width and height")):
        extra = [flag, value] if flag == "--preview" else ["--preview", str(gif), flag, value]
        assert cli.main([*argv, *extra]) == 1
        assert message.split(" .*")[0] in capsys.readouterr().err
        assert not usd.exists()  # refused before the run
