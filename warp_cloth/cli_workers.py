"""``warp-cloth search|dataset --workers N``: run the batches in N worker processes of this machine.

Listed in ``warp_cloth.cli.EXTENSIONS``: ``add_flags`` adds the flag to ``search`` and ``dataset``;
``before_command`` turns it into the shared ``ProcessPool`` of N workers (warp_cloth.process_pool),
handed to the command's handler where ``--ray`` would hand a Ray executor.
"""

from __future__ import annotations

import argparse

__all__ = ["WORKERS_HELP", "add_flags", "before_command", "worker_count"]

WORKERS_HELP = ("run the batches in N worker processes of this machine, one CPU core each ('auto': every usable "
                "core); with fewer batches than workers, the batches are split so every worker has work")


def worker_count(text: str) -> int | None:
    """``--workers``' value: an integer >= 1, or "auto" (None: the usable cores)."""
    if str(text).strip().lower() == "auto":
        return None
    if not str(text).strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"give a number of worker processes >= 1, or auto; got {text!r}")
    return int(text)


def add_flags(parsers: dict) -> None:
    """The command-line hook: ``--workers`` on ``search`` and ``dataset``."""
    from .cli_parser import add

    for name in ("search", "dataset"):
        add(parsers[name], "--workers", type=worker_count, default=False, metavar="N", shown="in this process",
            help=WORKERS_HELP)


def before_command(args) -> None:
    """The command-line hook before a command: ``--workers`` becomes the executor ``--ray`` would have named."""
    if getattr(args, "workers", False) is False:
        return
    from .cli_errors import UsageError
    from .process_pool import shared_pool

    if getattr(args, "ray", None) is not None:
        raise UsageError("warp-cloth: error: give --workers (this machine's cores) or --ray (a Ray cluster), not both")
    args.ray = shared_pool(args.workers)
