"""Batched worlds and one large cloth: throughput against peers measured in the same run.

Part 1, many worlds: the paper's 10 x 5 Table I cloth hung from one corner, W worlds in one
Simulator, against (a) W separate Simulators on the same device and (b) Warp's own
``benchmark_cloth_warp.WpIntegrator`` run once per world. Separate runs are timed for up to
``--separate-max`` worlds and scaled linearly beyond (they are independent launches).

Part 2, one large cloth (Warp's benchmark lattice, as ``step_throughput.py``): particle-substeps
per second against the 48-byte floor at the copy bandwidth measured in the same run, and against
Newton's ``SolverSemiImplicit`` on the same particles and springs (when ``newton`` imports).

    python benchmarks/batch_throughput.py --device cpu --worlds 1 64 1024 --sizes 64 128
    python benchmarks/batch_throughput.py --device cuda --worlds 1 64 1024 8192 65536 --sizes 256 512 1024 2048
"""

from __future__ import annotations

import argparse

import numpy as np
import warp as wp
from common import copy_bandwidth, describe_machine, emit, median_time, replayed_time, write_results
from step_throughput import (
    BYTES_PER_PARTICLE_SUBSTEP,
    FPS,
    KD,
    SUBSTEPS,
    K,
    benchmark_scene,
    import_peer,
    peer_cloth,
)

import warp_cloth as wc
from warp_cloth.solver import make_solver

PAPER_DT = 1.0e-3


PAPER_CLOTH = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=wc.materials.SEED_TABLE_I, origin=(0, 0, 1.0),
                            plane="xz")


def grid_side(point_count: int) -> int:
    """Cells per axis of a Warp HashGrid for this many points: a few cells per point, 8 to 128."""
    return int(np.clip(np.ceil((4.0 * point_count) ** (1.0 / 3.0)), 8, 128))


def paper_scene() -> wc.Scene:
    return wc.Scene(PAPER_CLOTH, ground=True).pin([0])


def measure_worlds(worlds: int, device, substeps: int, separate_max: int, peer_module, strain_limit) -> dict:
    n = 50
    row = {}
    batch = wc.Simulator([paper_scene() for _ in range(worlds)], dt=PAPER_DT, strain_limit=strain_limit,
                         device=device)
    batch.step(substeps)
    t_batch = median_time(lambda: batch.step(substeps), 7, device)
    row.update({"worlds": worlds, "strain_limit": strain_limit, "particles": n * worlds,
           "batch_world_steps_per_s": worlds * substeps / t_batch,
           "batch_particle_steps_per_s": n * worlds * substeps / t_batch,
           "device_bytes": batch.device_memory()["total_bytes"]})
    if device.is_cuda and wp.is_mempool_enabled(device):
        row["peak_mempool_bytes"] = int(wp.get_mempool_used_mem_high(device))
    count = min(worlds, separate_max)
    separate = [wc.Simulator(paper_scene(), dt=PAPER_DT, strain_limit=strain_limit, device=device)
                for _ in range(count)]
    for sim in separate:
        sim.step(substeps)

    def run_separate():
        for sim in separate:
            sim.step(substeps)

    t_separate = median_time(run_separate, 7, device) * worlds / count
    row["separate_world_steps_per_s"] = worlds * substeps / t_separate
    row["batch_over_separate"] = t_separate / t_batch
    scene = paper_scene()
    peers = [peer_module.WpIntegrator(_paper_peer_cloth(scene), device) for _ in range(count)]

    def run_peers():
        for peer in peers:
            peer.simulate(PAPER_DT * substeps, substeps)

    run_peers()
    t_peer = median_time(run_peers, 7, device) * worlds / count
    row["peer_world_steps_per_s"] = worlds * substeps / t_peer
    row["batch_over_peer"] = t_peer / t_batch
    if strain_limit is None:  # Newton's semi-implicit solver has no strain limiting: compare without it
        peer_springs = _paper_peer_cloth(scene)
        newton_batch = newton_peer(scene, device, masses=scene.cloth.masses, stiffness=peer_springs.spring_stiffness,
                                   damping=peer_springs.spring_damping, worlds=worlds, dt=PAPER_DT)
        if isinstance(newton_batch, str):
            row["newton"] = newton_batch
        else:
            step = newton_batch[0]
            t_newton = replayed_time(lambda: step(substeps), 5, device)  # a CUDA graph, as ours
            row["newton_world_steps_per_s"] = worlds * substeps / t_newton
            row["batch_over_newton"] = t_newton / t_batch
    row["separate_scaled_from"] = count
    return row


def _paper_peer_cloth(scene: wc.Scene):
    """The paper cloth's springs in WpIntegrator's layout (its own k and kd per spring)."""
    cloth = scene.cloth
    material = cloth.material
    types_ = ("structural", "shear", "bending")
    pairs = np.concatenate([cloth.springs[t] for t in types_])
    peer = peer_cloth(scene)
    peer.spring_stiffness = np.concatenate(
        [np.full(len(cloth.springs[t]), material.stiffness(t), dtype=np.float32) for t in types_])
    peer.spring_damping = np.concatenate(
        [np.full(len(cloth.springs[t]), material.damping(t), dtype=np.float32) for t in types_])
    inv_masses = (1.0 / cloth.masses).astype(np.float32)
    inv_masses[scene.pinned] = 0.0
    peer.inv_masses = inv_masses
    assert len(pairs) == peer.num_springs
    return peer


def newton_peer(scene: wc.Scene, device, *, masses=None, stiffness=None, damping=None, worlds: int = 1,
                dt: float = 1.0 / FPS / SUBSTEPS):
    """Newton's SolverSemiImplicit on the scene's particles and springs, in ``worlds`` copies.

    masses [kg] (per particle), stiffness [N/m] and damping [N s/m] (per spring, structural then
    shear then bending) default to Warp's benchmark lattice (0.1 kg, K, KD). Returns (step,
    positions) with ``step(substeps)``, or a string saying why Newton is missing. Springs, gravity
    and integration only: no air drag, no ground, a tiny radius and no particle grid, as Warp's
    own integrator.
    """
    try:
        import newton
    except Exception as error:  # newton is optional: say why it is missing
        return f"newton not importable: {type(error).__name__}: {error}"
    cloth = scene.cloth
    gravity = tuple(float(g) for g in scene.gravity)
    axis = int(np.argmax(np.abs(gravity)))
    up_axis = (newton.Axis.X, newton.Axis.Y, newton.Axis.Z)[axis]
    world = newton.ModelBuilder(up_axis=up_axis, gravity=gravity)
    n = cloth.particle_count
    masses = np.full(n, 0.1) if masses is None else np.asarray(masses, dtype=float).copy()
    masses[scene.pinned] = 0.0
    world.add_particles(cloth.positions.tolist(), [(0.0, 0.0, 0.0)] * n, masses.tolist(), radius=[1e-4] * n)
    # Springs in bulk: what ModelBuilder.add_spring appends per spring (rest length from the positions),
    # without its Python call per spring, which takes minutes at 2048^2.
    pairs = np.concatenate([cloth.springs[t] for t in ("structural", "shear", "bending")])
    rest = np.linalg.norm(cloth.positions[pairs[:, 0]] - cloth.positions[pairs[:, 1]], axis=1).astype(np.float32)
    world.spring_indices.extend(pairs.reshape(-1).tolist())
    world.spring_rest_length.extend(rest.tolist())
    world.spring_stiffness.extend(np.full(len(pairs), K).tolist() if stiffness is None else list(stiffness))
    world.spring_damping.extend(np.full(len(pairs), KD).tolist() if damping is None else list(damping))
    world.spring_control.extend([0.0] * len(pairs))
    if worlds == 1:
        builder = world
    else:
        builder = newton.ModelBuilder(up_axis=up_axis, gravity=gravity)
        builder.replicate(world, worlds)
    model = builder.finalize(device=device)
    model.particle_grid = None
    solver = newton.solvers.SolverSemiImplicit(model)
    states = [model.state(), model.state()]
    control = model.control()

    def step(substeps: int):
        for _ in range(substeps):
            states[0].clear_forces()
            solver.step(states[0], states[1], control, None, dt)
            states.reverse()

    return step, lambda: states[0].particle_q.numpy()


def parse_variant(text: str) -> dict:
    """A spring-pass variant "plain", "fast", "lean" or "fast:lean" as EulerSolver options (see --variants)."""
    flags = set(text.split(":")) - {"plain"}
    if flags - {"fast", "lean"}:
        raise SystemExit(f"variant {text!r}: expected plain, fast, lean or fast:lean")
    return {"fast_math": "fast" in flags, "grid_stride": "lean" not in flags}


def time_variant(model, scene, options: dict, frames: int, device) -> float:
    """Seconds for ``frames`` frames of SUBSTEPS symplectic-Euler substeps with these solver options.

    One Model serves every variant (building a 2048^2 model takes seconds); on CUDA the frames are
    one captured graph, as the Simulator replays them.
    """
    solver = make_solver(model, strain_limit=None, **options)  # serial on the CPU, as the Simulator
    states = [model.state() for _ in range(2)]
    control = model.control(scene.wind)
    dt = 1.0 / FPS / SUBSTEPS

    def run():
        for _ in range(frames * SUBSTEPS):  # an even count: the states end where they began
            solver.step(states[0], states[1], control, dt)
            states.reverse()

    return replayed_time(run, 5, device)


def measure_large(dim: int, device, frames: int, floor, variants, newton_max_dim: int = 1 << 30) -> dict:
    scene = benchmark_scene(dim)
    n = scene.cloth.particle_count
    work = n * SUBSTEPS * frames
    row = {"dim": dim, "particles": n}
    model = wc.Model.from_scenes([scene], device)
    best = None
    for text in variants:  # the fastest variant is "ours"
        seconds = time_variant(model, scene, parse_variant(text), frames, device)
        row[f"variant_{text}_particle_substeps_per_s"] = work / seconds
        if best is None or seconds < best[0]:
            best = (seconds, text)
    t_ours, row["best_variant"] = best
    row["ours_particle_substeps_per_s"] = work / t_ours
    if floor:
        row["fraction_of_floor"] = row["ours_particle_substeps_per_s"] / floor
    if dim > newton_max_dim:
        row["newton"] = f"not run above {newton_max_dim}^2 (--newton-max-dim)"
        return row
    try:
        peer = newton_peer(scene, device)
    except Exception as error:  # Newton's API moves between releases: report, keep our numbers
        peer = f"newton failed: {type(error).__name__}: {error}"
    if isinstance(peer, str):
        row["newton"] = peer
        return row
    step, positions = peer
    try:
        step(SUBSTEPS)
    except Exception as error:
        row["newton"] = f"newton failed: {type(error).__name__}: {error}"
        return row
    fresh = wc.Simulator(scene, dt=1.0 / FPS / SUBSTEPS, strain_limit=None, device=device,
                         **{k: v for k, v in parse_variant(row["best_variant"]).items() if k != "grid_stride"})
    fresh.step(SUBSTEPS)
    row["newton_first_frame_max_deviation_m"] = float(np.abs(positions() - fresh.positions()).max())
    t_newton = replayed_time(lambda: step(frames * SUBSTEPS), 5, device)  # a CUDA graph, as ours
    row["newton_particle_substeps_per_s"] = work / t_newton
    row["ours_over_newton"] = t_newton / t_ours
    return row


@wp.kernel
def _count_grouped(grid: wp.uint64, x: wp.array(dtype=wp.vec3), radius: float, per_world: int,
                   count: wp.array(dtype=int)):
    i = wp.tid()
    query = wp.hash_grid_query(grid, x[i], radius, i / per_world)
    j = int(0)
    found = int(0)
    while wp.hash_grid_query_next(query, j):
        if wp.length(x[i] - x[j]) < radius:
            found += 1
    count[i] = found


@wp.kernel
def _count_filtered(grid: wp.uint64, x: wp.array(dtype=wp.vec3), radius: float, per_world: int,
                    count: wp.array(dtype=int)):
    i = wp.tid()
    query = wp.hash_grid_query(grid, x[i], radius)
    j = int(0)
    found = int(0)
    while wp.hash_grid_query_next(query, j):
        if j / per_world == i / per_world and wp.length(x[i] - x[j]) < radius:
            found += 1
    count[i] = found


def measure_grid_strategies(worlds: int, device) -> dict:
    """Self-collision neighbour search over W co-located copies of a 64 x 64 cloth, three ways."""
    cloth = wc.Cloth.grid(nx=64, ny=64, spacing=0.005, plane="xy")
    n = cloth.particle_count
    rng = np.random.default_rng(0)
    x_host = np.concatenate([cloth.positions + rng.normal(scale=0.001, size=cloth.positions.shape)
                             for _ in range(worlds)]).astype(np.float32)
    x = wp.array(x_host, dtype=wp.vec3, device=device)
    groups = wp.array((np.arange(len(x_host)) // n).astype(np.int32), dtype=wp.int32, device=device)
    count = wp.zeros(len(x_host), dtype=int, device=device)
    radius = 0.004
    side = grid_side(len(x_host))
    grid = wp.HashGrid(side, side, side, device=device)

    def grouped():
        grid.build(x, 2 * radius, groups)
        wp.launch(_count_grouped, dim=len(x_host), inputs=[grid.id, x, radius, n, count], device=device)

    def filtered():
        grid.build(x, 2 * radius)
        wp.launch(_count_filtered, dim=len(x_host), inputs=[grid.id, x, radius, n, count], device=device)

    one_side = grid_side(n)
    grids = [wp.HashGrid(one_side, one_side, one_side, device=device) for _ in range(worlds)]
    views = [x[w * n:(w + 1) * n] for w in range(worlds)]
    counts = [count[w * n:(w + 1) * n] for w in range(worlds)]

    def per_world():
        for w in range(worlds):
            grids[w].build(views[w], 2 * radius)
            wp.launch(_count_grouped, dim=n, inputs=[grids[w].id, views[w], radius, n, counts[w]], device=device)

    row = {"worlds": worlds, "particles": len(x_host)}
    for name, function in (("grouped", grouped), ("filtered", filtered), ("grid_per_world", per_world)):
        function()
        row[f"{name}_ms"] = median_time(function, 5, device) * 1e3
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--sizes", type=int, nargs="*", default=[64, 128])
    parser.add_argument("--substeps", type=int, default=33, help="1 ms substeps per timed batch frame")
    parser.add_argument("--frames", type=int, default=5, help="frames per timed large-cloth repeat")
    parser.add_argument("--separate-max", type=int, default=64)
    parser.add_argument("--grid-worlds", type=int, nargs="*", default=[1, 16, 128],
                        help="world counts for the self-collision grid strategies (grouped, filtered, one per world)")
    parser.add_argument("--variants", nargs="+", default=None,
                        help="spring-pass variants for the large cloth: plain, fast (CUDA fast math), lean (no "
                             "grid-stride loop) or fast:lean; default plain on the CPU, all four on CUDA")
    parser.add_argument("--newton-max-dim", type=int, default=1024,
                        help="largest lattice to build for Newton (its builder takes a minute at 2048^2)")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    meta = describe_machine(device)
    floor = None
    if device.is_cuda:
        bandwidth = copy_bandwidth(device)
        floor = bandwidth / BYTES_PER_PARTICLE_SUBSTEP
        meta["copy_bandwidth_bytes_per_s"] = bandwidth
    print(f"machine: {meta}", flush=True)
    peer_module = import_peer()
    world_rows = []
    for worlds in args.worlds:
        for strain_limit in (None, 0.1):
            row = measure_worlds(worlds, device, args.substeps, args.separate_max, peer_module, strain_limit)
            world_rows.append(row)
            emit(f"batch.{worlds}.sl{strain_limit}", "particle_steps_per_s", f"{row['batch_particle_steps_per_s']:.4g}")
    # Written now, so the table survives if a later part fails.
    write_results(args.out, f"batch_worlds_{device.alias.replace(':', '')}", world_rows, meta)
    grid_rows = [measure_grid_strategies(w, device) for w in args.grid_worlds]
    write_results(args.out, f"batch_grid_{device.alias.replace(':', '')}", grid_rows, meta)
    print(f"\n{'W':>6} {'particles':>10} {'grouped ms':>11} {'filtered ms':>12} {'grid per world ms':>18}")
    for row in grid_rows:
        print(f"{row['worlds']:>6} {row['particles']:>10} {row['grouped_ms']:>11.3f} {row['filtered_ms']:>12.3f} "
              f"{row['grid_per_world_ms']:>18.3f}", flush=True)
    variants = args.variants or (["plain", "lean", "fast", "fast:lean"] if device.is_cuda else ["plain"])
    large_rows = [measure_large(dim, device, args.frames, floor, variants, args.newton_max_dim) for dim in args.sizes]
    write_results(args.out, f"batch_large_{device.alias.replace(':', '')}", large_rows, meta)
    print(f"\n{'W':>6} {'strain':>6} {'G particle-steps/s':>19} {'M world-steps/s':>16} "
          f"{'x separate':>11} {'x Warp peer':>12} {'x Newton':>9} {'MiB':>8}")
    for row in world_rows:
        print(f"{row['worlds']:>6} {row['strain_limit']!s:>6} "
              f"{row['batch_particle_steps_per_s'] / 1e9:>19.3f} "
              f"{row['batch_world_steps_per_s'] / 1e6:>16.3f} {row['batch_over_separate']:>11.1f} "
              f"{row['batch_over_peer']:>12.1f} {row.get('batch_over_newton', float('nan')):>9.1f} "
              f"{row['device_bytes'] / 2**20:>8.1f}")
    print(f"\n{'dim':>6} {'variant':>12} {'ours G/s':>9} {'floor':>6} {'Newton G/s':>11} {'x Newton':>9}")
    for row in large_rows:
        newton_rate = row.get("newton_particle_substeps_per_s")
        print(f"{row['dim']:>6} {row['best_variant']:>12} {row['ours_particle_substeps_per_s'] / 1e9:>9.3f} "
              f"{row.get('fraction_of_floor', float('nan')):>6.3f} "
              + (f"{newton_rate / 1e9:>11.3f} {row['ours_over_newton']:>9.2f}" if newton_rate
                 else f"  {row['newton']}"))


if __name__ == "__main__":
    main()
