"""Pictures of a run: a shaded animation (GIF, or MP4 with the ``video`` extra) or a PNG contact sheet.

    result = task.run(keep_frames=True)      # or sim.run(..., keep_frames=True)
    result.preview("hang.gif")               # every frame, 640 x 480, at the run's fps
    result.preview("sheet.png", frames=[0, 30, 60])

The frames are drawn by ``shading.ShadedRenderer`` (the ray caster of ``kernels/camera.py``) through
``default_camera`` (the bounding box of everything drawn, over every frame, seen from the front and
above) unless a ``Camera`` is given. A GIF needs only Pillow; an MP4 needs ``imageio`` and
``imageio-ffmpeg`` (``pip install warp-cloth[video]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._validate import check_int, check_number
from ..errors import ConfigurationError
from .camera import Camera
from .shading import DEFAULT_LIGHT, SceneFrames, ShadedRenderer

__all__ = ["PREVIEW_SUFFIXES", "default_camera", "render_image", "write_preview"]

PREVIEW_SUFFIXES = (".gif", ".mp4", ".png")


def _frames_of(source) -> SceneFrames:
    """The SceneFrames of a RunResult (kept with keep_frames=True), a Simulator's current state, or itself."""
    from ..recording import RunResult
    from ..simulator import Simulator

    if isinstance(source, SceneFrames):
        return source
    if isinstance(source, Simulator):
        return SceneFrames.from_simulator(source)
    if isinstance(source, RunResult):
        if source.scene_frames is None:
            raise ConfigurationError("this run kept no frames to draw: run it with keep_frames=True "
                                     "(Task.run or Simulator.run), then call preview")
        return source.scene_frames
    raise ConfigurationError(f"a preview draws a RunResult, a Simulator or SceneFrames, got {type(source).__name__}")


def default_camera(frames, *, width: int = 640, height: int = 480, fov_deg: float = 50.0) -> Camera:
    """A camera that sees everything ``frames`` draws at every frame (a RunResult, Simulator or SceneFrames).

    It looks at the centre of the bounding box of the cloth, arms and colliders over the whole
    run, from 30 degrees above, as near as it can with every corner of that box inside the middle
    90 % of the image. Of eight directions around the scene it takes the first (front-right, from
    -y, then around) that sees at least 85 % of the most cloth any of them sees in three frames
    (first, middle, last), so an arm does not hide the cloth it holds.
    """
    frames = _frames_of(frames)
    width, height = check_int("width", width, low=1), check_int("height", height, low=1)
    fov_deg = check_number("fov_deg", fov_deg, 0.0, 180.0, low_open=True, high_open=True, unit="deg")
    cameras = [_framing(frames, _view(azimuth), width, height, fov_deg) for azimuth in _AZIMUTHS]
    if len(cameras) == 1 or (not frames.arms and not frames.colliders):
        return cameras[0]
    samples = sorted({0, frames.count // 2, frames.count - 1})
    seen = []
    for camera in cameras:  # a small image of each is enough to count the cloth's pixels
        scale = min(1.0, 64.0 / camera.width)
        small = Camera(camera.fx * scale, camera.fy * scale, camera.cx * scale, camera.cy * scale, camera.pose,
                       max(1, round(camera.width * scale)), max(1, round(camera.height * scale)))
        renderer = ShadedRenderer(frames, small, shadows=False)
        seen.append(sum(int((renderer.image(k)[1] == 1).sum()) for k in samples))
    best = max(seen)
    return next(c for c, n in zip(cameras, seen, strict=True) if n >= 0.85 * best)


_AZIMUTHS = (-65.0, -115.0, -25.0, -155.0, 25.0, 155.0, 65.0, 115.0)  # [deg] about z; -90 looks along +y


def _view(azimuth_deg: float) -> np.ndarray:
    """The unit direction from the scene's centre to the camera: at ``azimuth_deg`` about z, 30 deg up."""
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(30.0)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _framing(frames: SceneFrames, view: np.ndarray, width: int, height: int, fov_deg: float) -> Camera:
    """The camera looking along -``view`` at the bounding box's centre, as near as keeps its corners in frame."""
    low, high = frames.bounds()
    center = 0.5 * (low + high)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    probe = Camera.looking_at(eye=center + view, target=center, width=width, height=height, fov_deg=fov_deg)
    right, down, forward = probe.pose[:3, 0], probe.pose[:3, 1], probe.pose[:3, 2]
    offset = corners - center
    # corner i at distance d: camera z = offset . forward + d, and |x| f / z <= 0.45 width (likewise y)
    needed = np.maximum(np.abs(offset @ right) * probe.fx / (0.45 * width),
                        np.abs(offset @ down) * probe.fy / (0.45 * height)) - offset @ forward
    distance = max(float(needed.max()), float((-(offset @ forward)).max()) + 1e-3, 1e-3)
    return Camera.looking_at(eye=center + distance * view, target=center, width=width, height=height, fov_deg=fov_deg)


def _renderer(frames: SceneFrames, camera, width, height, light, ambient, shadows, device) -> ShadedRenderer:
    if camera is None:
        camera = default_camera(frames, width=width, height=height)
    elif not isinstance(camera, Camera):
        raise ConfigurationError(f"camera must be a warp_cloth.vision.Camera, got {type(camera).__name__}")
    return ShadedRenderer(frames, camera, light=light, ambient=ambient, shadows=shadows, device=device)


def render_image(source, camera: Camera | None = None, *, frame: int = -1, width: int = 640, height: int = 480,
                 light=DEFAULT_LIGHT, ambient: float = 0.3, shadows: bool = True, labels: bool = False,
                 device=None):
    """A shaded picture of one frame: (height, width, 3) uint8 linear RGB.

    ``source``: a Simulator (its current state, world 0), a RunResult kept with ``keep_frames=True``
    (``frame`` picks the video frame, default the last) or a SceneFrames. ``camera``: default
    ``default_camera``. ``light``: the direction towards the light; ``ambient``: 0..1. With
    ``labels=True`` returns ``(rgb, labels, names)``: ``labels`` (height, width) int32 indexes
    ``names`` ("ground", the cloth's name, each arm's and collider's), -1 where nothing is hit.
    """
    frames = _frames_of(source)
    index = _frame_indices("frame", [frame], frames.count)[0]
    renderer = _renderer(frames, camera, width, height, light, ambient, shadows, device)
    rgb, label = renderer.image(index)
    return (rgb, label, list(renderer.names)) if labels else rgb


def _frame_indices(name: str, frames, count: int) -> list:
    """Frame indices in 0..count-1 (negative ones count from the end), each checked."""
    if isinstance(frames, (str, bytes)) or not hasattr(frames, "__iter__"):
        raise ConfigurationError(f"{name} must be a list of frame indices, got {frames!r}")
    indices = []
    for k in frames:
        k = check_int(name, k)
        if not -count <= k < count:
            raise ConfigurationError(f"{name}: frame {k} is out of range; this run has frames 0..{count - 1} "
                                     f"(or -{count}..-1 from the end)")
        indices.append(k % count)
    if not indices:
        raise ConfigurationError(f"{name} is empty: give at least one frame index")
    return indices


def write_preview(source, path, *, frames=None, camera: Camera | None = None, width: int = 640, height: int = 480,
                  fps: float | None = None, columns: int | None = None, light=DEFAULT_LIGHT, ambient: float = 0.3,
                  shadows: bool = True, device=None) -> Path:
    """Draw a run and write it to ``path``, whole or not at all; returns the path.

    ``.gif`` (Pillow) or ``.mp4`` (imageio + imageio-ffmpeg): an animation of ``frames`` (default every
    frame) at ``fps`` (default the run's; Pillow merges a GIF frame identical to the one before into it, so the
    GIF plays for the same time with fewer frames). ``.png``: a contact sheet of ``frames`` (default 6 spread over
    the run) in ``columns`` columns (default up to 3), each labelled with its frame and time.
    ``source``: a RunResult kept with ``keep_frames=True``, a Simulator or a SceneFrames. ``device``:
    where the rays are cast (default Warp's default device: CUDA when present, else the CPU).
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in PREVIEW_SUFFIXES:
        raise ConfigurationError(f"preview path {path}: the file type {target.suffix or '(none)'} is not one a "
                                 "preview writes; use .gif or .mp4 (an animation) or .png (a contact sheet)")
    if not target.parent.is_dir():
        raise ConfigurationError(f"preview path {path}: folder {target.parent} does not exist")
    scene_frames = _frames_of(source)
    count = scene_frames.count
    if frames is None:
        frames = list(range(count)) if suffix != ".png" else sorted(set(np.linspace(0, count - 1, min(count, 6))
                                                                        .round().astype(int).tolist()))
    indices = _frame_indices("frames", frames, count)
    fps = scene_frames.fps if fps is None else check_number("fps", fps, 0.0, low_open=True)
    if columns is not None:
        columns = check_int("columns", columns, low=1)
    if suffix == ".mp4":
        _video_writer()  # before the rendering: a missing extra fails at once
    renderer = _renderer(scene_frames, camera, width, height, light, ambient, shadows, device)
    images = [renderer.image(k)[0] for k in indices]
    if suffix == ".png":
        _write_sheet(target, images, indices, scene_frames.fps, columns)
    elif suffix == ".gif":
        _write_gif(target, images, fps)
    else:
        _write_mp4(target, images, fps)
    return target


def _write_gif(path: Path, images: list, fps: float) -> None:
    """One 256-colour palette for every frame (median cut over up to 4 of them), so colours do not flicker."""
    from PIL import Image

    samples = [images[k] for k in sorted(set(np.linspace(0, len(images) - 1, min(len(images), 4)).astype(int)))]
    palette = Image.fromarray(np.concatenate(samples)).quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    pictures = [Image.fromarray(image).quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    with atomic_path(path) as temporary:
        pictures[0].save(temporary, format="GIF", save_all=True, append_images=pictures[1:],
                         duration=max(round(1000.0 / fps), 20), loop=0, disposal=1)


def _video_writer():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio writes MP4 with)
    except ImportError:
        raise ConfigurationError("an .mp4 preview needs imageio and imageio-ffmpeg: pip install "
                                 "'warp-cloth[video]' (or write a .gif, which needs only Pillow)") from None
    return imageio


def _write_mp4(path: Path, images: list, fps: float) -> None:
    imageio = _video_writer()
    with atomic_path(path) as temporary:
        writer = imageio.get_writer(temporary, format="FFMPEG", fps=fps, codec="libx264", quality=8,
                                    macro_block_size=2, ffmpeg_log_level="error")
        try:
            for image in images:
                writer.append_data(_even(image))
        finally:
            writer.close()


def _even(image: np.ndarray) -> np.ndarray:
    """The image padded to even width and height (H.264 in yuv420p needs them) with its edge pixels."""
    rows, columns = image.shape[0] % 2, image.shape[1] % 2
    return np.pad(image, ((0, rows), (0, columns), (0, 0)), mode="edge") if rows or columns else image


def _write_sheet(path: Path, images: list, indices: list, fps: float, columns: int | None) -> None:
    """A grid of the frames, each with a caption strip ("frame k, t = s") under it."""
    from PIL import Image, ImageDraw

    columns = columns or min(len(images), 3)
    rows = -(-len(images) // columns)
    height, width = images[0].shape[:2]
    caption = 20
    sheet = Image.new("RGB", (columns * width, rows * (height + caption)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for n, (image, k) in enumerate(zip(images, indices, strict=True)):
        x, y = (n % columns) * width, (n // columns) * (height + caption)
        sheet.paste(Image.fromarray(image), (x, y))
        draw.text((x + 6, y + height + 4), f"frame {k}, t = {k / fps:.2f} s", fill=(0, 0, 0))
    with atomic_path(path) as temporary:
        sheet.save(temporary, format="PNG")

