"""Our cloth against the peers users pick for cloth with contact, in one run: MuJoCo's flex on the CPU
(``--peer mujoco``), MuJoCo Warp's flex (``--peer mujoco_warp``) and Newton's VBD cloth
(``--peer newton_vbd``), on the same device, at the same dt, with self-collision off and on.

Scenes (``--scenes``): an N x N cloth at 2 cm spacing (30 x 30: 0.58 m square, 2 mm thick, the
seed paper's material, 0.067 kg), "hang": vertical, held by its two top corners; "drop": flat, 5 cm
above a 0.4 x 0.4 m box. Every repeat times ``--steps`` steps of ours and then of each peer, so each
ratio comes from one stretch of the machine's load; printed: steps/s (world-steps/s for W worlds),
the median ratio ours/peer and its spread, and how far the hung shapes are apart after ``--settle`` s.

How the flex is matched to our spring lattice (they are different models; this is the closest fit):
size, spacing, total mass and thickness are the same (flex radius = thickness / 2, so layers are
kept a thickness apart); membrane and bending: a shell of Young's modulus (k_structural + k_shear)
/ thickness (a square lattice's 2-D tensile stiffness) and Poisson ratio k_shear / (k_structural +
k_shear); damping: the shell's Rayleigh coefficient d_structural / k_structural [s]; ours also has
air drag, the flex none. Stretch (``--flex-stretch``): "elastic" (default, the faster flex) leaves it
to that shell, which the seed material's soft springs let sag far more than our strain limit (10 %)
allows; "equality" holds every edge at its rest length by constraints (``<edge equality="true">``,
MuJoCo's inextensible cloth, closest to a strain limit) and keeps only the shell's bending. Time
stepping: MuJoCo's "Euler" is semi-implicit (velocity, then position from the new velocity), which is
our "symplectic_euler"; dt 1 ms for both. Needs ``pip install mujoco`` (and mujoco-warp, newton).

    python benchmarks/peers.py --peer mujoco --device cpu --repeats 5
    python benchmarks/peers.py --peer mujoco_warp newton_vbd --device cuda --worlds 1 32 512 4096
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import statistics
import sys
import time

import numpy as np
from common import describe_machine, write_results

import warp_cloth as wc
from warp_cloth import colliders

SPACING = 0.02
BOX_HALF = (0.2, 0.2, 0.25)  # the drop scene's box [m], centred under the cloth, top at z = 0.5
HANG_TOP = 1.0  # the hung cloth's top edge [m]
DROP_HEIGHT = 0.55  # the dropped cloth's height [m]


@dataclasses.dataclass(frozen=True)
class ClothSpec:
    """One benchmark cloth: N x N particles at SPACING, the seed material, hanging or dropped."""

    dim: int
    scene: str  # "hang" or "drop"
    self_collision: bool
    material: wc.materials.Material = wc.materials.SEED_TABLE_I

    @property
    def width(self) -> float:
        return (self.dim - 1) * SPACING

    def cloth(self) -> wc.Cloth:
        w = self.width
        if self.scene == "hang":
            return wc.Cloth.grid(nx=self.dim, ny=self.dim, spacing=SPACING, material=self.material,
                                 origin=(-0.5 * w, 0.0, HANG_TOP), plane="xz")  # rows go down from the top
        return wc.Cloth.grid(nx=self.dim, ny=self.dim, spacing=SPACING, material=self.material,
                             origin=(-0.5 * w, -0.5 * w, DROP_HEIGHT), plane="xy")


class Ours:
    """warp-cloth: symplectic Euler, dt 1 ms, strain limiting (the default), self-collision as asked."""

    name = "warp_cloth"

    def __init__(self, spec: ClothSpec, worlds: int, device: str):
        cloth = spec.cloth()
        if spec.scene == "hang":
            scene = wc.Scene(cloth).pin([cloth.points["top_left"], cloth.points["top_right"]])
        else:
            box = colliders.Box(center=(0.0, 0.0, BOX_HALF[2]), half_extents=BOX_HALF)
            scene = wc.Scene(cloth, colliders=[box])
        self.rest = cloth.positions
        self.sim = wc.Simulator([scene] * worlds, dt=1e-3, integrator="symplectic_euler", device=device,
                                self_collision=spec.self_collision)

    def step(self, steps: int) -> None:
        self.sim.step(steps)

    def synchronize(self) -> None:
        import warp as wp

        wp.synchronize_device(self.sim.device)

    def positions(self) -> np.ndarray:
        return self.sim.positions(0)


FLEX_STRETCH = "elastic"  # or "equality" (--flex-stretch)


def flex_xml(spec: ClothSpec, total_mass: float) -> str:
    """The MuJoCo model of ``spec``: a flexcomp grid matched to our lattice (see the module docstring)."""
    m = spec.material
    equality = FLEX_STRETCH == "equality"
    young = (m.k_structural + m.k_shear) / m.thickness
    poisson = m.k_shear / (m.k_structural + m.k_shear)
    n = spec.dim
    if spec.scene == "hang":  # the grid's y axis turned to z; vertex ix * n + iy, the top row iy = n - 1
        placement = f'pos="0 0 {HANG_TOP - 0.5 * spec.width}" euler="90 0 0"'
        pins = f'<pin id="{n - 1} {n * n - 1}"/>'
        box = ""
    else:
        placement = f'pos="0 0 {DROP_HEIGHT}"'
        pins = ""
        box = (f'<geom type="box" size="{BOX_HALF[0]} {BOX_HALF[1]} {BOX_HALF[2]}" pos="0 0 {BOX_HALF[2]}" '
               'friction="0.3"/>')
    return f"""
<mujoco model="cloth">
  <option timestep="0.001" integrator="Euler"/>
  <size memory="200M"/>
  <worldbody>
    {box}
    <flexcomp name="cloth" type="grid" count="{n} {n} 1" spacing="{SPACING} {SPACING} {SPACING}" {placement}
              radius="{0.5 * m.thickness}" dim="2" mass="{total_mass}">
      <edge equality="{'true' if equality else 'false'}"/>
      <elasticity young="{young}" poisson="{poisson}" thickness="{m.thickness}"
                  elastic2d="{'bend' if equality else 'both'}" damping="{m.d_structural / m.k_structural}"/>
      <contact selfcollide="{'auto' if spec.self_collision else 'none'}" friction="0.3"/>
      {pins}
    </flexcomp>
  </worldbody>
</mujoco>"""


class MuJoCo:
    """MuJoCo's flex on the CPU (``mujoco``): one MjData per world, stepped in turn."""

    name = "mujoco"

    def __init__(self, spec: ClothSpec, worlds: int, device: str, total_mass: float):
        import mujoco

        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(flex_xml(spec, total_mass))
        self.data = [mujoco.MjData(self.model) for _ in range(worlds)]
        for data in self.data:
            mujoco.mj_forward(self.model, data)
        self.rest = self.data[0].flexvert_xpos.copy()

    def step(self, steps: int) -> None:
        for data in self.data:
            self.mujoco.mj_step(self.model, data, nstep=steps)

    def synchronize(self) -> None:
        pass

    def positions(self) -> np.ndarray:
        return self.data[0].flexvert_xpos.copy()


class MuJoCoWarp:
    """MuJoCo Warp (``mujoco_warp``): the same flex model, W worlds in one Data, K steps one captured graph on CUDA."""

    name = "mujoco_warp"

    def __init__(self, spec: ClothSpec, worlds: int, device: str, total_mass: float):
        import mujoco
        import mujoco_warp as mjw
        import warp as wp

        self.wp, self.mjw = wp, mjw
        self.device = wp.get_device(device)
        mjm = mujoco.MjModel.from_xml_string(flex_xml(spec, total_mass))
        mjd = mujoco.MjData(mjm)
        mujoco.mj_forward(mjm, mjd)
        self.rest = mjd.flexvert_xpos.copy()
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(mjm)
            # Room for the self-contacts of a fold: a few per vertex.
            self.data = mjw.put_data(mjm, mjd, nworld=worlds, nconmax=max(1, 8 * mjm.nflexvert),
                                     njmax=max(1, 24 * mjm.nflexvert))
        self.graphs = {}

    def step(self, steps: int) -> None:
        wp = self.wp
        with wp.ScopedDevice(self.device):
            if not self.device.is_cuda:
                for _ in range(steps):
                    self.mjw.step(self.model, self.data)
                return
            graph = self.graphs.get(steps)
            if graph is None:
                self.mjw.step(self.model, self.data)  # load the kernels outside the capture
                with wp.ScopedCapture() as capture:
                    for _ in range(steps):
                        self.mjw.step(self.model, self.data)
                graph = self.graphs[steps] = capture.graph
            wp.capture_launch(graph)

    def synchronize(self) -> None:
        self.wp.synchronize_device(self.device)

    def positions(self) -> np.ndarray:
        return self.data.flexvert_xpos.numpy()[0].copy()


class NewtonVBD:
    """Newton's ``SolverVBD`` cloth (triangle membrane + bending, VBD iterations) with its self-contact."""

    name = "newton_vbd"
    ITERATIONS = 10

    def __init__(self, spec: ClothSpec, worlds: int, device: str, total_mass: float):
        import newton
        import warp as wp

        self.wp = wp
        self.device = wp.get_device(device)
        m = spec.material
        cloth = newton.ModelBuilder()
        n = spec.dim
        rotation = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), 0.5 * np.pi) if spec.scene == "hang" \
            else wp.quat_identity()
        origin = (-0.5 * spec.width, 0.0, HANG_TOP - spec.width) if spec.scene == "hang" \
            else (-0.5 * spec.width, -0.5 * spec.width, DROP_HEIGHT)
        cloth.add_cloth_grid(pos=wp.vec3(*origin), rot=rotation, vel=wp.vec3(0.0), dim_x=n - 1, dim_y=n - 1,
                             cell_x=SPACING, cell_y=SPACING, mass=total_mass / (n * n),
                             # membrane: the lattice's 2-D tensile stiffness [N/m]; bending: the springs'
                             tri_ke=m.k_structural + m.k_shear, tri_ka=m.k_structural + m.k_shear,
                             tri_kd=m.d_structural, edge_ke=m.k_bending, edge_kd=m.d_bending,
                             particle_radius=0.5 * m.thickness)
        positions = np.array(cloth.particle_q)
        self.rest = positions.copy()
        if spec.scene == "hang":  # the two top corners held (mass 0)
            top = np.flatnonzero(np.isclose(positions[:, 2], positions[:, 2].max()))
            for corner in (top[np.argmin(positions[top, 0])], top[np.argmax(positions[top, 0])]):
                cloth.particle_mass[corner] = 0.0
        else:
            cloth.add_shape_box(-1, xform=wp.transform(wp.vec3(0.0, 0.0, BOX_HALF[2]), wp.quat_identity()),
                                hx=BOX_HALF[0], hy=BOX_HALF[1], hz=BOX_HALF[2])
        builder = newton.ModelBuilder()
        builder.replicate(cloth, worlds)
        builder.color()
        self.model = builder.finalize(device=self.device)
        self.solver = newton.solvers.SolverVBD(self.model, iterations=self.ITERATIONS,
                                               particle_enable_self_contact=spec.self_collision,
                                               particle_self_contact_radius=0.5 * m.thickness,
                                               particle_self_contact_margin=m.thickness)
        self.states = [self.model.state(), self.model.state()]
        self.control = self.model.control()
        self.contacts = self.model.collide(self.states[0])
        self.particles = n * n
        self.graphs = {}

    def _steps(self, steps: int) -> None:
        for _ in range(steps):
            self.model.collide(self.states[0], self.contacts)
            self.solver.step(self.states[0], self.states[1], self.control, self.contacts, 1e-3)
            self.states.reverse()

    def step(self, steps: int) -> None:
        wp = self.wp
        with wp.ScopedDevice(self.device):
            if not self.device.is_cuda or steps % 2:  # a graph of an even count keeps the buffers' parity
                self._steps(steps)
                return
            graph = self.graphs.get(steps)
            if graph is None:
                self._steps(2)  # load the kernels outside the capture
                with wp.ScopedCapture() as capture:
                    self._steps(steps)
                graph = self.graphs[steps] = capture.graph
            wp.capture_launch(graph)

    def synchronize(self) -> None:
        self.wp.synchronize_device(self.device)

    def positions(self) -> np.ndarray:
        return self.states[0].particle_q.numpy()[:self.particles].copy()


PEERS = {"mujoco": MuJoCo, "mujoco_warp": MuJoCoWarp, "newton_vbd": NewtonVBD}
CLOCKS = {"wall": time.perf_counter, "thread": time.thread_time}


def matching(ours_rest: np.ndarray, peer_rest: np.ndarray) -> np.ndarray:
    """index[k]: the peer particle at our particle k's rest position (the grids coincide at rest)."""
    key = {tuple(np.round(p / (0.25 * SPACING)).astype(int)): i for i, p in enumerate(peer_rest)}
    return np.array([key[tuple(np.round(p / (0.25 * SPACING)).astype(int))] for p in ours_rest])


def timed(runner, steps: int, clock) -> float:
    runner.synchronize()
    start = clock()
    runner.step(steps)
    runner.synchronize()
    return clock() - start


def compare(spec: ClothSpec, peer_names, worlds: int, device: str, steps: int, repeats: int, settle: float,
            clock=time.perf_counter) -> list:
    ours = Ours(spec, worlds, device)
    mass = float(spec.cloth().masses.sum())
    runners = [ours]
    rows = []
    for name in peer_names:
        try:
            runners.append(PEERS[name](spec, worlds, device, mass))
        except Exception as error:  # a peer not installed or not runnable here: say why, time the rest
            print(f"  {name}: not run ({type(error).__name__}: {error})", file=sys.stderr, flush=True)
            rows.append({"peer": name, "scene": spec.scene, "self_collision": spec.self_collision,
                         "worlds": worlds, "error": f"{type(error).__name__}: {error}"})
    for runner in runners:
        runner.step(max(1, steps // 10))  # warm: compile, load, capture
    times = {runner.name: [] for runner in runners}
    for _ in range(repeats):
        for runner in runners:
            times[runner.name].append(timed(runner, steps, clock))
    hung = {}
    if spec.scene == "hang" and settle > 0:
        for runner in runners:
            runner.step(round(settle / 1e-3))
            hung[runner.name] = runner.positions()
    ours_rate = [worlds * steps / t for t in times[ours.name]]
    for runner in runners:
        rate = [worlds * steps / t for t in times[runner.name]]
        ratios = [a / b for a, b in zip(ours_rate, rate, strict=True)]
        row = {"peer": runner.name, "scene": spec.scene, "self_collision": spec.self_collision, "dim": spec.dim,
               "worlds": worlds, "device": device, "steps": steps, "repeats": repeats,
               "world_steps_per_s": round(statistics.median(rate), 1),
               "ours_over_peer": round(statistics.median(ratios), 3),
               "ratio_min": round(min(ratios), 3), "ratio_max": round(max(ratios), 3)}
        if runner is not ours and runner.name in hung:
            index = matching(ours.rest, runner.rest)
            apart = np.linalg.norm(hung[ours.name] - hung[runner.name][index], axis=1)
            row.update({"hung_apart_max_mm": round(1e3 * float(apart.max()), 1),
                        "hung_apart_rms_mm": round(1e3 * float(np.sqrt(np.mean(apart ** 2))), 1),
                        "lowest_z_ours_m": round(float(hung[ours.name][:, 2].min()), 4),
                        "lowest_z_peer_m": round(float(hung[runner.name][:, 2].min()), 4)})
        rows.append(row)
        print(f"  {spec.dim}² {spec.scene} self_collision={spec.self_collision!s:5} W={worlds:<5} "
              f"{runner.name:>12}: {row['world_steps_per_s']:>10.1f} world-steps/s, ours/peer "
              f"{row['ours_over_peer']:.2f} ({row['ratio_min']:.2f}..{row['ratio_max']:.2f})"
              + (f", hung shapes apart max {row['hung_apart_max_mm']} mm rms {row['hung_apart_rms_mm']} mm"
                 if "hung_apart_max_mm" in row else ""), file=sys.stderr, flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--peer", nargs="+", default=["mujoco"], choices=list(PEERS))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1])
    parser.add_argument("--sizes", type=int, nargs="+", default=[30], help="cloth sizes N (N x N at 2 cm)")
    parser.add_argument("--scenes", nargs="+", default=["hang", "drop"], choices=["hang", "drop"])
    parser.add_argument("--self-collision", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument("--steps", type=int, default=500, help="steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--settle", type=float, default=2.0, help="seconds hung before comparing the shapes")
    parser.add_argument("--clock", choices=list(CLOCKS), default=None,
                        help="wall (default on CUDA) or thread: this thread's CPU time (default on the CPU, where "
                             "both ours and MuJoCo run in this thread: other jobs sharing the cores then cost "
                             "neither side)")
    parser.add_argument("--flex-stretch", choices=["elastic", "equality"], default=FLEX_STRETCH,
                        help="the MuJoCo flexes' stretch: the shell's elasticity, or edges held by equality "
                             "constraints")
    parser.add_argument("--out", default="bench_out")
    args = parser.parse_args()
    globals()["FLEX_STRETCH"] = args.flex_stretch
    clock_name = args.clock or ("wall" if "cuda" in args.device else "thread")
    machine = describe_machine(args.device)
    machine["load_average_at_start"] = [round(v, 2) for v in os.getloadavg()]
    machine["clock"] = clock_name
    machine["flex_stretch"] = args.flex_stretch
    print(f"machine: {machine}")
    rows = []
    device_tag = "cuda" if "cuda" in args.device else "cpu"
    for dim, scene, self_collision, worlds in itertools.product(args.sizes, args.scenes, args.self_collision,
                                                                args.worlds):
        rows += compare(ClothSpec(dim, scene, self_collision == "on"), args.peer, worlds, args.device, args.steps,
                        args.repeats, args.settle, CLOCKS[clock_name])
        write_results(args.out, f"peers_{device_tag}", rows, machine)
    print(f"{'N':>4} {'scene':>5} {'self':>5} {'W':>5} {'peer':>12} {'world-steps/s':>14} {'ours/peer':>10} "
          f"{'spread':>12} {'hung apart max/rms mm':>22}")
    for row in rows:
        if "error" in row:
            print(f"{'':>4} {row['scene']:>5} {row['self_collision']!s:>5} {row['worlds']:>5} {row['peer']:>12} "
                  f"not run: {row['error']}")
            continue
        apart = f"{row['hung_apart_max_mm']}/{row['hung_apart_rms_mm']}" if "hung_apart_max_mm" in row else ""
        print(f"{row['dim']:>3}² {row['scene']:>5} {row['self_collision']!s:>5} {row['worlds']:>5} {row['peer']:>12} "
              f"{row['world_steps_per_s']:>14.1f} {row['ours_over_peer']:>10.2f} "
              f"{row['ratio_min']:>5.2f}..{row['ratio_max']:<5.2f} {apart:>22}")
    return 1 if all("error" in row for row in rows) else 0  # no peer ran: not a comparison


if __name__ == "__main__":
    raise SystemExit(main())
