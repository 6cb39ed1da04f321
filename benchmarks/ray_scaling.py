"""A grasp search in process against the same search as Ray tasks on a local cluster (1, 2, ... workers).

The search hangs the paper's 10 x 5 cloth by every one of its particles (50 candidates, in
batches of ``--batch-size`` worlds); the same batches run in process and on Ray, and the script
checks that the rankings are equal. On a GPU machine each Ray task takes one GPU.

    python benchmarks/ray_scaling.py --workers 1 2 --batch-size 10
"""

from __future__ import annotations

import argparse
import functools
import time

from common import describe_machine, emit, write_results

import warp_cloth as wc
from warp_cloth import executors
from warp_cloth.experiments import SEED_NX, SEED_NY, SEED_SPACING


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--batch-size", type=int, default=10)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    import ray

    cloth = wc.Cloth.grid(nx=SEED_NX, ny=SEED_NY, spacing=SEED_SPACING, material=wc.materials.SEED_TABLE_I,
                          plane="xy", name="towel")
    task = functools.partial(wc.tasks.Hang, cloth, height=0.5)
    candidates = [{"grasp": p} for p in range(cloth.particle_count)]
    options = {"metric": "hang_height", "batch_size": args.batch_size, "dt": 1e-3, "duration": args.duration}
    start = time.perf_counter()
    reference = wc.search(task, candidates, device=args.device, **options)
    rows = [{"executor": "in_process", "workers": 1, "wall_s": time.perf_counter() - start}]
    for workers in args.workers:
        ray.init(num_cpus=workers, include_dashboard=False, logging_level="ERROR")
        runner = executors.RayExecutor()
        wc.search(task, candidates[:args.batch_size * workers], executor=runner, **options)  # warm the workers
        start = time.perf_counter()
        result = wc.search(task, candidates, executor=runner, **options)
        wall = time.perf_counter() - start
        ray.shutdown()
        same = [(r["index"], r["score"]) for r in result.table] == [(r["index"], r["score"]) for r in reference.table]
        rows.append({"executor": "ray_local", "workers": workers, "wall_s": wall, "same_ranking": same})
    base = rows[0]["wall_s"]
    for row in rows:
        row["candidates_per_s"] = len(candidates) / row["wall_s"]
        row["speedup"] = base / row["wall_s"]
        emit(f"ray_scaling.{row['executor']}.{row['workers']}", "candidates_per_s", f"{row['candidates_per_s']:.3f}")
    write_results(args.out, f"ray_scaling_{args.device}", rows, describe_machine(args.device))
    print(f"\n{'executor':>11} {'workers':>8} {'wall s':>8} {'cand/s':>8} {'speedup':>8} same")
    for row in rows:
        print(f"{row['executor']:>11} {row['workers']:>8} {row['wall_s']:>8.2f} {row['candidates_per_s']:>8.2f} "
              f"{row['speedup']:>8.2f} {row.get('same_ranking', '')}")


if __name__ == "__main__":
    main()
