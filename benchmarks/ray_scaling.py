"""Grasp search and dataset generation in process, and as Ray tasks on 1, 2, ... workers (CPUs or GPUs).

The search hangs the paper's 10 x 5 cloth by each of its 50 particles (``--repeat`` times over),
in batches of ``--batch-size`` worlds; the dataset job hangs a 7 x 5 towel by each particle with
two materials. The same batches run in process and on Ray, and the script checks that the
results are equal. With ``--gpus 1 2 4 8`` each Ray task takes one GPU (``ray.init(num_gpus=N)``);
otherwise ``--workers`` CPUs. Prints batches per second, particle-steps per second and the
ratio to N x the one-worker rate.

    python benchmarks/ray_scaling.py --workers 1 2 --batch-size 10
    python benchmarks/ray_scaling.py --gpus 1 2 4 8 --batch-size 1024 --repeat 100   # a multi-GPU machine
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from common import describe_machine, emit, write_results

import warp_cloth as wc
from warp_cloth import dataset, executors
from warp_cloth.experiments import SEED_NX, SEED_NY, SEED_SPACING


def search_job(candidates, batch_size, duration, executor, device):
    cloth = wc.Cloth.grid(nx=SEED_NX, ny=SEED_NY, spacing=SEED_SPACING, material=wc.materials.SEED_TABLE_I,
                          plane="xy", name="towel")
    task = functools.partial(wc.tasks.Hang, cloth, height=0.5)
    start = time.perf_counter()
    result = wc.search(task, candidates, metric="hang_height", batch_size=batch_size, dt=1e-3, duration=duration,
                       executor=executor, device=device)
    wall = time.perf_counter() - start
    steps = round(duration / 1e-3)
    return wall, [(r["index"], r["score"]) for r in result.table], len(candidates) * cloth.particle_count * steps


def dataset_job(batch_size, duration, executor, device):
    towel = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    materials = {"seed": wc.materials.SEED_TABLE_I,
                 "stiffer": dataclasses.replace(wc.materials.SEED_TABLE_I, k_structural=0.6)}
    out = Path(tempfile.mkdtemp())
    start = time.perf_counter()
    entries = dataset.generate(towel, out, grasps=list(range(towel.particle_count)), materials=materials,
                               height=0.3, dt=1e-3, duration=duration, batch_size=batch_size, executor=executor,
                               device=device)
    wall = time.perf_counter() - start
    arrays = {}
    for entry in entries:
        with np.load(out / entry["file"]) as data:
            arrays[entry["file"]] = data["points"].copy()
    shutil.rmtree(out)
    steps = round(duration / 1e-3)
    return wall, arrays, len(entries) * towel.particle_count * steps


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2], help="Ray CPU workers to try")
    parser.add_argument("--gpus", type=int, nargs="*", default=[], help="Ray GPU counts to try (one task a GPU)")
    parser.add_argument("--batch-size", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=1, help="search candidates: the 50 grasps this many times")
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--device", default="cpu", help="device of the in-process reference run")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    candidates = [{"grasp": p} for p in range(SEED_NX * SEED_NY)] * args.repeat
    search_batches = -(-len(candidates) // args.batch_size)
    search_job(candidates[:args.batch_size], args.batch_size, args.duration, None, args.device)  # warm up, as Ray's
    wall, reference, work = search_job(candidates, args.batch_size, args.duration, None, args.device)
    d_wall, d_reference, d_work = dataset_job(args.batch_size, args.duration, None, args.device)
    rows = [{"executor": f"in_process_{args.device}", "workers": 1, "search_wall_s": wall,
             "search_batches_per_s": search_batches / wall, "search_particle_steps_per_s": work / wall,
             "dataset_wall_s": d_wall, "dataset_particle_steps_per_s": d_work / d_wall,
             "same_results": True}]
    trials = [("ray_gpu", g, {"num_gpus": g, "num_cpus": g + 1}) for g in args.gpus] \
        + [("ray_cpu", w, {"num_cpus": w, "num_gpus": 0}) for w in args.workers]
    for name, count, init in trials:
        import ray  # only where a Ray run is asked for: --workers with no counts times the in-process run alone

        ray.init(include_dashboard=False, logging_level="ERROR", **init)
        runner = executors.RayExecutor()
        search_job(candidates[:args.batch_size * count], args.batch_size, args.duration, runner, None)  # warm up
        wall, ranked, work = search_job(candidates, args.batch_size, args.duration, runner, None)
        d_wall, arrays, d_work = dataset_job(args.batch_size, args.duration, runner, None)
        ray.shutdown()
        same = ranked == reference and arrays.keys() == d_reference.keys() and all(
            np.array_equal(arrays[k], d_reference[k]) for k in arrays)
        rows.append({"executor": name, "workers": count, "search_wall_s": wall,
                     "search_batches_per_s": search_batches / wall, "search_particle_steps_per_s": work / wall,
                     "dataset_wall_s": d_wall, "dataset_particle_steps_per_s": d_work / d_wall, "same_results": same})
    for row in rows:
        single = next((r for r in rows if r["executor"] == row["executor"] and r["workers"] == 1), rows[0])
        row["search_scaling"] = row["search_particle_steps_per_s"] / (row["workers"]
                                                                     * single["search_particle_steps_per_s"])
        row["dataset_scaling"] = row["dataset_particle_steps_per_s"] / (row["workers"]
                                                                       * single["dataset_particle_steps_per_s"])
        emit(f"ray_scaling.{row['executor']}.{row['workers']}", "search_particle_steps_per_s",
             f"{row['search_particle_steps_per_s']:.4g}")
    write_results(args.out, f"ray_scaling_{args.device.replace(':', '')}", rows, describe_machine(args.device))
    print(f"\n{'executor':>16} {'N':>3} {'search s':>9} {'batches/s':>10} {'M p-steps/s':>12} {'vs N x 1':>9} "
          f"{'dataset s':>10} {'vs N x 1':>9} same")
    for row in rows:
        print(f"{row['executor']:>16} {row['workers']:>3} {row['search_wall_s']:>9.2f} "
              f"{row['search_batches_per_s']:>10.2f} {row['search_particle_steps_per_s'] / 1e6:>12.2f} "
              f"{row['search_scaling']:>9.2f} {row['dataset_wall_s']:>10.2f} {row['dataset_scaling']:>9.2f} "
              f"{row['same_results']}")


if __name__ == "__main__":
    main()
