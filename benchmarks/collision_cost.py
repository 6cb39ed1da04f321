"""What each contact pass costs: a substep with colliders, self-collision (particle pairs, plus triangles) on and off.

``--sweep``: real cloth is thin on a coarse lattice. An N x N cloth (30 by default) hanging by two
corners, and folded flat onto itself on the ground (the top layer a third of a cell off), at
thickness/spacing 1/2, 1/10 and 1/40 (2 cm lattice) and the paper's 2 mm on 80 mm; for each, the
bare step, particle pairs only, and triangles through the spatial hash (neighbour lists) and through
the BVH, and pairs and triangles with the full hash search every substep (``*_full``: the search
before the neighbour lists, so their gain is measured in the same run). Every
repeat times each configuration once, in turn, so each ratio to the bare step comes from one
stretch of the machine's load; the median ratio and its spread (min..max) over the repeats are
printed and written to collision_sweep_<device>.csv/json.

    python benchmarks/collision_cost.py --device cpu --sweep --repeats 7 --clock thread
    python benchmarks/collision_cost.py --device cuda --sweep --sizes 256 --repeats 7

A square cloth of N x N particles, 1 m across, is dropped 3 mm above a ball on a box table, and
timed once it touches them (so contacts exist). Each configuration is timed in the same run as
the bare step (springs, gravity, drag, strain limiting; no contact pass), and printed as the
ratio to it. On CUDA each frame of substeps is one captured graph.

    python benchmarks/collision_cost.py --device cpu --sizes 16 32 64
    python benchmarks/collision_cost.py --device cuda --sizes 64 128 256 512
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

from common import describe_machine, emit, median_time, replayed_time, write_results

import warp_cloth as wc
from warp_cloth import colliders, collision

CONFIGURATIONS = {
    "bare": ({}, False),
    "colliders": ({}, True),
    "self_particles": ({"self_collision": True, "self_collision_triangles": False}, False),
    "self_triangles": ({"self_collision": True}, False),
    "everything": ({"self_collision": True}, True),
}


def scene(dim: int, with_colliders: bool) -> wc.Scene:
    spacing = 1.0 / (dim - 1)
    # Thickness at most the spacing, so the lattice is not thicker than it is wide.
    material = dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=min(0.002, 0.5 * spacing))
    ball = colliders.Sphere(center=(0.0, 0.0, 0.95), radius=0.25)
    cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=spacing, material=material, origin=(-0.5, -0.5, 1.203), plane="xy")
    table = colliders.Box(center=(0.0, 0.0, 0.35), half_extents=(0.4, 0.4, 0.35)) if with_colliders else None
    return wc.Scene(cloth, table=table, colliders=[ball] if with_colliders else [])


def profile_launches(sim: wc.Simulator, substeps: int) -> None:
    """Print each kernel's and copy's total GPU time over one frame run without a graph (CUDA only)."""
    import warp as wp

    graph_setting = sim._use_graph
    sim._use_graph = False  # launch one by one so each is timed under its name
    sim.step(substeps)  # warm: first plain launches load modules
    wp.timing_begin(synchronize=True)
    start = time.perf_counter()
    sim.step(substeps)
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - start
    results = wp.timing_end()
    sim._use_graph = graph_setting
    totals = {}
    for result in results:
        totals[result.name] = totals.get(result.name, 0.0) + result.elapsed
    print(f"    profile, one frame of {substeps} substeps without a graph: wall {wall * 1e3:.2f} ms, "
          f"timed GPU activity {sum(totals.values()):.2f} ms", file=sys.stderr, flush=True)
    for name, ms in sorted(totals.items(), key=lambda item: -item[1])[:8]:
        print(f"      {ms / substeps * 1e3:10.1f} us/substep  {name}", file=sys.stderr, flush=True)


def tree_variants(sim: wc.Simulator, dim: int, variants: list, repeats: int) -> list:
    """The triangle pass alone (boxes, refit, queries) on sim's current positions, per BVH variant.

    Each variant "CONSTRUCTOR:LEAF" (constructor "default", "sah", "median", "lbvh" or "cubql")
    gets its own wp.Bvh built over the rest shape, as the Simulator builds its tree, then refitted.
    On CUDA 20 passes are one captured graph. Returns rows of microseconds per pass.
    """
    import warp as wp

    from warp_cloth.kernels import triangle_contact

    contacts = sim.contacts
    device = sim.device
    model = sim.model
    tris = contacts.contact.triangles.numpy()
    x, v = sim._states[0].x, sim._states[0].v
    sums = [contacts.dx, contacts.dv, contacts.count]
    rows = []
    for variant in variants:
        constructor, leaf = variant.split(":")
        try:
            bvh, lowers, uppers = collision.triangle_bvh(model, tris, None if constructor == "default" else constructor,
                                                         int(leaf))
        except Exception as error:  # e.g. a builder without group support: say so, time the others
            print(f"    tree {variant:>10}: not built ({type(error).__name__}: {error})", file=sys.stderr, flush=True)
            continue

        def one_pass(bvh=bvh, lowers=lowers, uppers=uppers):
            wp.launch(triangle_contact.triangle_bounds, len(tris), [contacts.contact.triangles, x], [lowers, uppers],
                      device=device)
            bvh.refit()
            wp.launch(triangle_contact.self_contact_triangles, model.particle_count,
                      [contacts.contact, x, v, sim.control.inv_mass, bvh.id, sim.dt], sums, device=device)

        def passes(one_pass=one_pass):
            for _ in range(20):
                one_pass()

        seconds = replayed_time(passes, repeats, device) / 20
        for array in sums:  # the passes summed corrections that no apply consumed
            array.zero_()
        rows.append({"dim": dim, "tree": variant,
                     "us_per_triangle_pass": round(seconds * 1e6, 2)})
        print(f"    tree {variant:>10}: {seconds * 1e6:8.1f} us per triangle pass", file=sys.stderr, flush=True)
    return rows


def configurations(triangle_searches: list):
    """(name, Simulator options, with colliders, triangle search) to time; the triangle ones once per search."""
    for name, (options, with_colliders) in CONFIGURATIONS.items():
        uses_triangles = options.get("self_collision") and options.get("self_collision_triangles", True)
        for search in (triangle_searches if uses_triangles else [None]):
            label = name if search is None or len(triangle_searches) == 1 else f"{name}_{search}"
            yield label, options, with_colliders, search


def measure(dim: int, device, substeps: int, repeats: int, profile: bool = False, trees=(),
            triangle_searches=("auto",)) -> tuple:
    rows = []
    tree_rows = []
    bare_seconds = None
    for name, options, with_colliders, search in configurations(list(triangle_searches)):
        if search is not None:
            options = {**options, "self_collision_triangle_search": search}
        sim = wc.Simulator(scene(dim, with_colliders), dt="auto", device=device, **options)
        start = time.perf_counter()
        settle = min(300, max(1, round(0.03 / sim.dt / substeps)))  # fall the 3 mm onto the ball first
        for _ in range(settle):
            sim.step(substeps)
        sim.check()
        print(f"  {dim}² {name}: dt {sim.dt:.3g} s, settled in {settle * substeps} substeps "
              f"({time.perf_counter() - start:.1f} s)", file=sys.stderr, flush=True)
        seconds = median_time(lambda sim=sim: sim.step(substeps), repeats, device) / substeps
        if name == "bare":
            bare_seconds = seconds
        if profile and sim.device.is_cuda:
            profile_launches(sim, substeps)
        if trees and name.startswith("self_triangles") and not tree_rows:
            tree_rows = tree_variants(sim, dim, trees, repeats)
        x = sim.positions()
        inside = min((c.signed_distance(x).min() for c in sim.scene.colliders), default=1.0)
        row = {"particles": dim * dim, "dim": dim, "configuration": name,
               "triangle_search": sim.contacts.triangle_search if sim.contacts.use_triangles else "",
               "dt": sim.dt,
               "us_per_substep": round(seconds * 1e6, 2), "ratio_to_bare": round(seconds / bare_seconds, 3),
               # a check that the timed contacts worked: the deepest particle's distance to a collider
               "min_collider_distance_m": float(inside)}
        rows.append(row)
        emit(f"collision_cost.{dim}.{name}", "us_per_substep", row["us_per_substep"])
        emit(f"collision_cost.{dim}.{name}", "ratio_to_bare", row["ratio_to_bare"])
    return rows, tree_rows


SWEEP_RATIOS = (  # (label, spacing [m], thickness [m])
    ("1/2", 0.02, 0.01),
    ("1/10", 0.02, 0.002),
    ("1/40", 0.02, 0.0005),
    ("2mm/80mm", 0.08, 0.002),
)
SWEEP_CONFIGURATIONS = {  # name: (Simulator options, neighbour lists)
    "bare": ({}, True),
    "pairs": ({"self_collision": True, "self_collision_triangles": False}, True),
    "triangles_grid": ({"self_collision": True, "self_collision_triangles": True,
                        "self_collision_triangle_search": "grid"}, True),
    # The hash search in full every substep (the "grid" search before the neighbour lists): the same
    # contacts, timed in the same run, so the lists' gain is measured against it under the same load.
    "pairs_full": ({"self_collision": True, "self_collision_triangles": False}, False),
    "triangles_full": ({"self_collision": True, "self_collision_triangles": True,
                        "self_collision_triangle_search": "grid"}, False),
    "triangles_bvh": ({"self_collision": True, "self_collision_triangles": True,
                       "self_collision_triangle_search": "bvh"}, True),
}


def sweep_scene(dim: int, spacing: float, thickness: float, shape: str) -> tuple:
    """(scene, start positions) of an N x N cloth: "hanging" by its two top corners, or "folded" in
    half onto itself, lying on the ground with the top layer one thickness above the bottom one and
    shifted a third of a cell (its particles over the bottom triangles, not on their corners)."""
    import numpy as np

    material = dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=thickness)
    width = (dim - 1) * spacing
    if shape == "hanging":
        cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=spacing, material=material,
                              origin=(-0.5 * width, 0.0, width + 0.1), plane="xz")
        return wc.Scene(cloth).pin([cloth.points["top_left"], cloth.points["top_right"]]), cloth.positions
    cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=spacing, material=material, origin=(-0.5 * width, 0.0, 0.0),
                          plane="xy")
    x = cloth.positions.copy()
    x[:, 2] = 0.5 * thickness
    top = x[:, 1] > 0.5 * width
    x[top, 1] = width - x[top, 1]  # mirrored over the fold line, a third of a cell off in x and y (no
    x[top, :2] += spacing / 3.0  # real fold lays particles exactly on particles), one thickness above
    x[top, 2] = 1.5 * thickness
    return wc.Scene(cloth, ground=True), np.asarray(x)


def fused_counts(sim) -> tuple | None:
    """(launches, stops) of sim's fused CPU steps so far, or None where its steps are not fused."""
    fused = getattr(sim.solver, "fused", None)
    return None if fused is None else (fused.launches, fused.stops)


def sweep(dim: int, device, substeps: int, repeats: int, shapes=("hanging", "folded"), names=None,
          clock=time.perf_counter) -> list:
    import statistics

    import warp as wp

    rows = []
    for shape in shapes:
        for label, spacing, thickness in SWEEP_RATIOS:
            sims = {}
            for name, (options, lists) in SWEEP_CONFIGURATIONS.items():
                if names and name not in names and name != "bare":
                    continue
                scene, start = sweep_scene(dim, spacing, thickness, shape)
                collision.USE_NEIGHBOUR_LISTS = lists
                sim = wc.Simulator(scene, dt=1e-3, device=device, **options)
                collision.USE_NEIGHBOUR_LISTS = True
                sim.set_positions(start)
                for _ in range(10):  # 0.1 s: hang, or settle the fold, so contacts exist
                    sim.step(substeps)
                sim.check()
                sims[name] = sim
            times = {name: [] for name in sims}
            builds = {name: sim.contacts.neighbour_counts() for name, sim in sims.items()}
            launches = {name: fused_counts(sim) for name, sim in sims.items()}
            for _ in range(repeats):  # each repeat times every configuration once, in turn
                for name, sim in sims.items():
                    wp.synchronize_device(sim.device)
                    start_time = clock()
                    sim.step(substeps)
                    wp.synchronize_device(sim.device)
                    times[name].append((clock() - start_time) / substeps)
            for name, sim in sims.items():
                ratios = [t / b for t, b in zip(times[name], times["bare"], strict=True)]
                before, after = builds[name], sim.contacts.neighbour_counts()
                timed = repeats * substeps
                rebuilds = "" if after is None else round((after["builds"] - before["builds"]) / timed, 3)
                fused_before, fused_after = launches[name], fused_counts(sim)
                quartiles = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
                row = {"shape": shape, "ratio": label, "spacing_m": spacing, "thickness_m": thickness, "dim": dim,
                       "configuration": name, "us_per_substep": round(statistics.median(times[name]) * 1e6, 2),
                       "ratio_to_bare": round(statistics.median(ratios), 3), "ratio_min": round(min(ratios), 3),
                       "ratio_max": round(max(ratios), 3), "ratio_q1": round(quartiles[0], 3),
                       "ratio_q3": round(quartiles[2], 3), "repeats": repeats, "substeps": substeps,
                       # the fused CPU step: launches and early stops (for a list rebuild) per substep
                       "fused": fused_after is not None,
                       "fused_launches_per_substep": "" if fused_after is None else
                       round((fused_after[0] - fused_before[0]) / timed, 3),
                       "fused_stops_per_substep": "" if fused_after is None else
                       round((fused_after[1] - fused_before[1]) / timed, 3),
                       "cell_m": round(sim.contacts.cell_size, 5) if sim.contacts.self_collision else "",
                       "list_builds_per_substep": rebuilds,
                       "overflowed_particles": "" if after is None else int(after["overflowed"].sum())}
                rows.append(row)
                key = f"collision_sweep.{dim}.{shape}.{label.replace('/', '_')}.{name}"
                emit(key, "ratio_to_bare", row["ratio_to_bare"])
                print(f"  {dim}² {shape:>7} {label:>8} {name:>14}: {row['us_per_substep']:9.1f} us/substep, "
                      f"{row['ratio_to_bare']:.2f}x bare ({row['ratio_min']:.2f}..{row['ratio_max']:.2f}, quartiles "
                      f"{row['ratio_q1']:.2f}..{row['ratio_q3']:.2f})"
                      + (f", list builds/substep {rebuilds}" if rebuilds != "" else "")
                      + (f", fused stops/substep {row['fused_stops_per_substep']}" if row["fused"] else ", not fused"),
                      file=sys.stderr, flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--sizes", type=int, nargs="+", default=None,
                        help="cloth sizes N (N x N); default 16 32 64, or 30 with --sweep")
    parser.add_argument("--cell-radii", type=float, default=None,
                        help="hash cell width in query radii (default collision.CELL_RADII, chosen on the CPU)")
    parser.add_argument("--sweep", action="store_true",
                        help="time hanging and folded cloth over the thickness/spacing ratios (see above)")
    parser.add_argument("--substeps", type=int, default=10, help="substeps per timed frame")
    parser.add_argument("--configurations", nargs="+", default=None, choices=list(SWEEP_CONFIGURATIONS),
                        help="--sweep: time only these (and the bare step); default all")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--clock", choices=["wall", "thread"], default="wall",
                        help="--sweep's clock: wall, or thread (this thread's CPU time: on the CPU, where Warp runs "
                             "kernels in the calling thread, other jobs sharing the cores then cost no configuration)")
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--profile", action="store_true",
                        help="on CUDA, also print each launch's GPU time per substep (one frame without a graph)")
    parser.add_argument("--triangle-search", nargs="+", default=["auto"], choices=list(collision.TRIANGLE_SEARCHES),
                        help="how particles find nearby triangles; several: time each (rows get a suffix)")
    parser.add_argument("--trees", nargs="*", default=[],
                        help="also time the triangle pass alone per BVH variant CONSTRUCTOR:LEAF, e.g. default:1 sah:1 "
                             "lbvh:4 cubql:1")
    args = parser.parse_args()
    if args.cell_radii is not None:
        collision.CELL_RADII = args.cell_radii
    machine = describe_machine(args.device)
    machine["load_average_at_start"] = [round(v, 2) for v in os.getloadavg()]  # other jobs sharing the cores
    machine["clock"] = args.clock
    print(f"machine: {machine}")
    rows, tree_rows = [], []
    device_tag = "cuda" if "cuda" in args.device else "cpu"
    if args.sweep:
        for dim in args.sizes or [30]:
            rows += sweep(dim, args.device, args.substeps, args.repeats, names=args.configurations,
                          clock=time.thread_time if args.clock == "thread" else time.perf_counter)
            write_results(args.out, f"collision_sweep_{device_tag}", rows, machine)
        print(f"{'N':>5} {'shape':>8} {'h/s':>9} {'configuration':>15} {'us/substep':>11} {'x bare':>7} {'spread':>12}")
        for row in rows:
            print(f"{row['dim']:>4}² {row['shape']:>8} {row['ratio']:>9} {row['configuration']:>15} "
                  f"{row['us_per_substep']:>11.1f} {row['ratio_to_bare']:>7.2f} "
                  f"{row['ratio_min']:>5.2f}..{row['ratio_max']:<5.2f}")
        return
    args.sizes = args.sizes or [16, 32, 64]
    for dim in args.sizes:
        size_rows, size_tree_rows = measure(dim, args.device, args.substeps, args.repeats, args.profile, args.trees,
                                            args.triangle_search)
        rows += size_rows
        tree_rows += size_tree_rows
        write_results(args.out, f"collision_cost_{device_tag}", rows, machine)  # each size kept if a later one is cut
        if tree_rows:
            write_results(args.out, f"collision_trees_{device_tag}", tree_rows, machine)
    print(f"{'N':>6} {'configuration':>20} {'us/substep':>11} {'x bare':>7}")
    for row in rows:
        print(f"{row['dim']:>5}² {row['configuration']:>20} {row['us_per_substep']:>11.1f} "
              f"{row['ratio_to_bare']:>7.2f}")


if __name__ == "__main__":
    main()
