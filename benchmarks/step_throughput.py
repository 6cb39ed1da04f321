"""Step throughput: warp-cloth's Simulator against Warp's own cloth benchmark, same lattice, same process.

The peer is ``warp/examples/benchmarks/benchmark_cloth_warp.WpIntegrator`` from the warp-lang
wheel; the lattice is the one ``benchmark_cloth.py`` builds: dim x dim particles 0.1 m apart,
structural, shear and bending springs with k = 1000 N/m and kd = 10 N s/m, mass 0.1 kg, two
corners pinned, gravity along -y, 16 substeps per 1/60 s frame. Prints particle-substeps per
second for both and the ratio; on CUDA also the 48-byte floor from the measured copy bandwidth.

The two are timed in alternation, repeat by repeat, and each repeat's ratio is kept: the ratio is
the median of those, with their range beside it. On the CPU a repeat is timed by the calling
thread's CPU time (Warp runs CPU kernels in that thread), which leaves out time the thread spent
waiting for a core on a loaded machine; on CUDA by wall time after a device synchronisation.

    python benchmarks/step_throughput.py --device cpu --sizes 32 64 128
    python benchmarks/step_throughput.py --device cuda --sizes 128 256 512 1024
"""

from __future__ import annotations

import argparse
import statistics
import time
import types

import numpy as np
import warp as wp
from common import copy_bandwidth, describe_machine, emit, write_results

import warp_cloth as wc

FPS, SUBSTEPS = 60.0, 16
K, KD, MASS, SPACING = 1000.0, 10.0, 0.1, 0.1
BYTES_PER_PARTICLE_SUBSTEP = 48  # read and write x and v, float32 vec3


def import_peer():
    # The peer module calls wp.clear_kernel_cache() on import; keep our compiled kernels instead of
    # recompiling them on every benchmark run (it changes nothing the peer measures).
    clear = wp.clear_kernel_cache
    wp.clear_kernel_cache = lambda: None
    try:
        from warp.examples.benchmarks import benchmark_cloth_warp
    finally:
        wp.clear_kernel_cache = clear
    return benchmark_cloth_warp


def benchmark_scene(dim: int) -> wc.Scene:
    material = wc.Material(density=1.0, k_structural=K, k_shear=K, k_bending=K, d_structural=KD,
                           d_shear=KD, d_bending=KD, air_damping=0.0, thickness=0.01)
    cloth = wc.Cloth.grid(nx=dim, ny=dim, spacing=SPACING, material=material, plane="xz",
                          particle_mass=MASS)
    scene = wc.Scene(cloth, gravity=(0.0, -9.81, 0.0))
    scene.pin([0, dim - 1])
    return scene


def peer_cloth(scene: wc.Scene):
    """The same particles and springs in the attribute layout WpIntegrator reads."""
    cloth = scene.cloth
    pairs = np.concatenate([cloth.springs[t] for t in ("structural", "shear", "bending")])
    rest = np.concatenate([cloth.rest_lengths(t) for t in ("structural", "shear", "bending")])
    inv_masses = np.full(cloth.particle_count, 1.0 / MASS, dtype=np.float32)
    inv_masses[scene.pinned] = 0.0
    return types.SimpleNamespace(
        positions=cloth.positions.copy(), inv_masses=inv_masses,
        spring_indices=pairs.reshape(-1).astype(np.int32), spring_lengths=rest.astype(np.float32),
        spring_stiffness=np.full(len(pairs), K, dtype=np.float32),
        spring_damping=np.full(len(pairs), KD, dtype=np.float32),
        num_particles=cloth.particle_count, num_springs=len(pairs),
    )


def measure(dim: int, device, frames: int, peer_module, kernel: str, repeats: int = 5, fused=None) -> dict:
    """One size and spring kernel; ``fused``: our fused_steps option (None: auto, the library's default)."""
    scene = benchmark_scene(dim)
    n = scene.cloth.particle_count
    frame_dt = 1.0 / FPS
    peer = peer_module.WpIntegrator(peer_cloth(scene), device)
    ours = wc.Simulator(scene, dt=frame_dt / SUBSTEPS, strain_limit=None, device=device, spring_kernel=kernel,
                        fused_steps=fused)

    def run_peer():
        for _ in range(frames):
            peer.simulate(frame_dt, SUBSTEPS)

    def run_ours():
        for _ in range(frames):
            ours.step(SUBSTEPS)

    # warm-up (compilation, graph capture), then both advance the same number of frames from rest
    peer.simulate(frame_dt, SUBSTEPS)
    ours.step(SUBSTEPS)
    deviation = float(np.abs(peer.positions.numpy() - ours.positions()).max())
    peer_times, our_times = paired_times(run_peer, run_ours, repeats, device)
    ratios = [p / o for p, o in zip(peer_times, our_times, strict=True)]
    work = n * SUBSTEPS * frames
    return {
        "dim": dim, "particles": n, "springs": ours.model.spring_count, "kernel": kernel,
        "fused": getattr(ours.solver, "fused", None) is not None,
        "peer_particle_substeps_per_s": work / statistics.median(peer_times),
        "ours_particle_substeps_per_s": work / statistics.median(our_times),
        "ratio": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios),
        "repeats": repeats, "clock": "thread CPU time" if wp.get_device(device).is_cpu else "wall",
        "first_frame_max_deviation_m": deviation,
    }


def paired_times(run_a, run_b, repeats: int, device) -> tuple[list, list]:
    """Seconds of ``run_a()`` and of ``run_b()``, timed in turn ``repeats`` times each.

    CPU: the calling thread's CPU time. CUDA: wall time, each run ended by a device synchronisation.
    """
    cpu = wp.get_device(device).is_cpu
    clock = time.thread_time if cpu else time.perf_counter
    times_a, times_b = [], []
    for _ in range(repeats):
        for function, times in ((run_a, times_a), (run_b, times_b)):
            wp.synchronize_device(device)
            start = clock()
            function()
            wp.synchronize_device(device)
            times.append(clock() - start)
    return times_a, times_b


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128])
    parser.add_argument("--frames", type=int, default=10, help="frames per timed repeat")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats of each, alternated")
    parser.add_argument("--kernels", nargs="+", default=["lattice", "csr"], choices=["lattice", "csr"])
    parser.add_argument("--fused", choices=["auto", "on", "off"], default="auto",
                        help="our fused_steps option (CPU: a frame's substeps in one launch; auto: small cloths)")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    peer_module = import_peer()
    device = wp.get_device(args.device)
    meta = describe_machine(device)
    for key, value in meta.items():
        emit("machine", key, value)
    floor = None
    if device.is_cuda:
        bandwidth = copy_bandwidth(device)
        floor = bandwidth / BYTES_PER_PARTICLE_SUBSTEP
        meta["copy_bandwidth_bytes_per_s"] = bandwidth
        emit("machine", "copy_bandwidth_GBps", f"{bandwidth / 1e9:.0f}")
        emit("machine", "floor_48B_G_particle_substeps_per_s", f"{floor / 1e9:.2f}")
    rows = []
    for dim in args.sizes:
        for kernel in args.kernels:
            row = measure(dim, device, args.frames, peer_module, kernel, args.repeats,
                          {"auto": None, "on": True, "off": False}[args.fused])
            if floor:
                row["fraction_of_floor"] = row["ours_particle_substeps_per_s"] / floor
            rows.append(row)
            name = f"step_throughput.{device.alias}.{dim}.{kernel}"
            emit(name, "peer_G_per_s", f"{row['peer_particle_substeps_per_s'] / 1e9:.4f}")
            emit(name, "ours_G_per_s", f"{row['ours_particle_substeps_per_s'] / 1e9:.4f}")
            emit(name, "ratio", f"{row['ratio']:.2f}")
            emit(name, "ratio_range", f"{row['ratio_min']:.2f}-{row['ratio_max']:.2f}")
            emit(name, "first_frame_max_deviation_m", f"{row['first_frame_max_deviation_m']:.2e}")
            if floor:
                emit(name, "fraction_of_floor", f"{row['fraction_of_floor']:.3f}")
    write_results(args.out, f"step_throughput_{device.alias.replace(':', '')}", rows, meta)
    print(f"\n{'dim':>6} {'kernel':>8} {'peer G/s':>10} {'ours G/s':>10} {'ratio':>7} {'range':>11}"
          + ("  floor" if floor else ""))
    for row in rows:
        line = (f"{row['dim']:>6} {row['kernel']:>8} {row['peer_particle_substeps_per_s'] / 1e9:>10.4f} "
                f"{row['ours_particle_substeps_per_s'] / 1e9:>10.4f} {row['ratio']:>7.2f} "
                f"{row['ratio_min']:>5.2f}-{row['ratio_max']:<5.2f}")
        if floor:
            line += f"  {row['fraction_of_floor']:.3f}"
        print(line)


if __name__ == "__main__":
    main()
