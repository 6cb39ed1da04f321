"""What a picture of a run costs: ``result.preview`` against the run's own simulation, in the same process.

    python benchmarks/preview_cost.py --device cpu --repeats 5
    python benchmarks/preview_cost.py --device cpu --size 320x240 --shadows off

The run is the paper's hanging task (a UR5 lifts the 10 x 5 Table I cloth by a corner, 1 ms steps) for
29 / 30 s at 30 fps: 30 frames (0..29). Each repeat runs it with ``keep_frames=True`` (its wall time is
the peer: ``metrics["wall_time_s"]``, the simulation loop), then writes the GIF and a 3-frame PNG contact
sheet; the first repeat (Warp's kernel compile and load) is left out. Prints the median and spread
(min..max) of each, per frame, and the preview's cost over the run's: wall time, and the process's CPU
time (``time.process_time``: on a shared machine, near what a quiet core takes, Warp's CPU kernels being
single-threaded).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # run from a checkout too
from warp_cloth.scenefile import load_scene_file

__all__ = ["main", "measure"]


def measure(device: str, repeats: int, width: int, height: int, shadows: bool) -> dict:
    """Seconds of each repeat: "run" (the simulation loop), "gif" (30 frames) and "sheet" (3 frames), and
    "run_cpu", "gif_cpu": the process's CPU seconds of the run and the GIF."""
    scene_file = load_scene_file("hang")
    times = {"run": [], "gif": [], "sheet": [], "run_cpu": [], "gif_cpu": []}
    folder = tempfile.mkdtemp(prefix="preview_cost_")
    for repeat in range(repeats + 1):
        cpu = time.process_time()
        result = scene_file.task.run(duration=29.0 / 30.0, fps=30.0, keep_frames=True, device=device,
                                     **scene_file.solver)
        run_cpu = time.process_time() - cpu
        assert result.frames + 1 == 30
        start, cpu = time.perf_counter(), time.process_time()
        result.preview(os.path.join(folder, "hang.gif"), width=width, height=height, shadows=shadows, device=device)
        gif, gif_cpu = time.perf_counter() - start, time.process_time() - cpu
        start = time.perf_counter()
        result.preview(os.path.join(folder, "hang.png"), frames=[0, 15, 29], width=width, height=height,
                       shadows=shadows, device=device)
        sheet = time.perf_counter() - start
        if repeat:  # the first compiles and loads the kernels
            times["run"].append(result.metrics["wall_time_s"])
            times["gif"].append(gif)
            times["sheet"].append(sheet)
            times["run_cpu"].append(run_cpu)  # the whole Task.run: building the simulator, IK, the loop
            times["gif_cpu"].append(gif_cpu)
    return times


def _spread(values: list) -> str:
    return f"{statistics.median(values):.3f} s ({min(values):.3f}..{max(values):.3f})"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--size", default="640x480", help="frame size WxH in pixels")
    parser.add_argument("--shadows", choices=("on", "off"), default="on")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    import warp as wp

    wp.config.quiet = True
    times = measure(args.device, args.repeats, width, height, args.shadows == "on")
    print(f"warp {wp.config.version}, device {args.device}, {os.cpu_count()} CPU cores, "
          f"{width}x{height}, shadows {args.shadows}, {args.repeats} repeats (median (min..max))")
    print(f"simulation (30 frames, 967 steps): {_spread(times['run'])}")
    print(f"GIF of 30 frames:                  {_spread(times['gif'])}, "
          f"{statistics.median(times['gif']) / 30 * 1e3:.0f} ms a frame")
    print(f"PNG sheet of 3 frames:             {_spread(times['sheet'])}")
    ratios = [g / r for g, r in zip(times["gif"], times["run"], strict=True)]
    print(f"GIF / simulation: {statistics.median(ratios):.1f}x ({min(ratios):.1f}..{max(ratios):.1f})")
    print(f"CPU time: Task.run {_spread(times['run_cpu'])}, GIF {_spread(times['gif_cpu'])}")


if __name__ == "__main__":
    main()
