"""``warp-cloth run --preview PATH``: a picture of the run (GIF, MP4 or a PNG contact sheet) beside its USD.

Listed in ``warp_cloth.cli.EXTENSIONS``: ``add_flags`` adds the flags to ``run``, ``before_command``
checks them before the run (a bad path fails before any simulation) and asks the run to keep its frames,
``after_run`` draws the preview.
"""

from __future__ import annotations

__all__ = ["add_arguments", "add_flags", "after_run", "before_command", "check", "handle"]


def add_arguments(parser) -> None:
    """Add ``--preview PATH`` and its size to the ``run`` parser."""
    from .cli_parser import add

    add(parser, "--preview", default=None, metavar="PATH",
        help="also draw the run: an animation (.gif; .mp4 with pip install 'warp-cloth[video]') "
             "or a contact sheet of 6 frames (.png), through a camera that frames the whole scene")
    add(parser, "--preview-size", default="640x480", metavar="WxH", help="the preview's frame size in pixels")


def add_flags(parsers: dict) -> None:
    """The command-line hook: ``--preview`` and ``--preview-size`` on ``run``."""
    add_arguments(parsers["run"])


def before_command(args) -> None:
    """The command-line hook before a command: a ``run`` with ``--preview`` keeps its frames."""
    if args.command == "run" and check(args):
        args.keep_frames = True


def after_run(args, result) -> None:
    """The command-line hook after a successful ``run``: draw the preview."""
    handle(args, result)


def _size(text: str) -> tuple:
    from .errors import WarpClothError

    width, _, height = str(text).lower().partition("x")
    if not (width.isdigit() and height.isdigit()) or int(width) < 1 or int(height) < 1:
        raise WarpClothError(f"--preview-size {text}: give the width and height in pixels, as 640x480")
    return int(width), int(height)


def check(args) -> bool:
    """Check ``--preview`` and ``--preview-size`` before the run; true when a preview is asked for."""
    _size(getattr(args, "preview_size", "640x480"))  # a bad size is refused even when no preview is asked for
    if getattr(args, "preview", None) is None:
        return False
    from .cli_errors import check_output
    from .vision.preview import PREVIEW_SUFFIXES

    check_output(args.preview, "--preview", suffixes=PREVIEW_SUFFIXES)
    if args.preview.lower().endswith(".mp4"):
        from .vision.preview import _video_writer

        _video_writer()  # a missing extra is said now, not after the run
    return True


def handle(args, result) -> None:
    """Write the preview of ``result`` (a run kept with keep_frames=True) if ``--preview`` was given."""
    if getattr(args, "preview", None) is None:
        return
    import time

    width, height = _size(args.preview_size)
    start = time.perf_counter()
    path = result.preview(args.preview, width=width, height=height)
    kind = "contact sheet" if path.suffix.lower() == ".png" else f"{result.frames + 1} frames"
    print(f"wrote the preview ({kind}, {width}x{height}) to {path} in {time.perf_counter() - start:.1f} s")
