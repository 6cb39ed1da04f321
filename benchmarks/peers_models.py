"""The benchmark cloths of benchmarks/peers.py and the MuJoCo flex matched to our spring lattice.

Cloths (``CLOTHS``): "towel", 30 x 30 particles 2 cm apart (0.58 m square, 2 mm thick, the seed
material, 0.067 kg); "paper", the seed paper's 10 x 5 particles 80 mm apart (0.72 x 0.32 m, 0.046 kg).
Scenes: "hang" (vertical, held by its two top corners, top edge at z = 1 m) and "drop" (flat, 5 cm
above a 0.4 x 0.4 x 0.5 m box).

The matched flex (``matched_flex``; a flex shell and a strain-limited spring lattice are different models,
so each quantity is matched by what it does, and the one free constant is measured):

- geometry, mass, pins: the same grid; every flex vertex gets the mass of our particle at its rest
  position (the lattice areas: a corner a quarter cell), and the same two corners are pinned.
- stretch: our springs are soft (k = 0.3 N/m); what holds our hung cloth is the strain limit (tau = 10 %),
  reached wherever a spring carries more than k * tau * spacing, i.e. in all but the bottom row. A linear
  shell's strain grows with the weight below it, rho g y / (E t), so the same total stretch (the same sag)
  needs a mean strain of tau: E t = rho g H / (2 tau) (H the hung height). That estimate is the start of a
  bisection (``calibrate_young``, ``--calibrate``) on the lowest point after settling; the measured E is in
  ``CALIBRATED_YOUNG``. Poisson's ratio k_shear / (k_structural + k_shear), thickness = ours.
  The flex's own elasticity cannot reach a strain-limit's stiffness here: under MuJoCo's Euler at dt 1 ms
  the towel's shell is unstable above about 9 kPa (bisection ceiling ``YOUNG_CEILING``).
- damping: our structural dampers as flex edge damping (d_structural [N s/m] per edge, explicit like ours);
  our air drag as each vertex's joint damping, air_damping x its area [N s/m] (MuJoCo integrates it
  implicitly); no Rayleigh damping: MuJoCo adds it explicitly, and the d/k of our soft springs (0.033 s)
  makes the shell diverge about 0.2 s in (the "restarting cloth" of the earlier figures).
- contact: radius = thickness / 2, friction 0.3 (ours: 0.3 between layers; the box: 0.3), MuJoCo's
  default soft contact; self-collision "auto" (sweep and prune) or none.
- time stepping: MuJoCo's "Euler" is semi-implicit, as our "symplectic_euler"; dt 1 ms; Newton solver,
  tolerance 1e-6 (MuJoCo's cloth examples).

Instability (``unstable_reason``): MuJoCo's bad-acceleration warning (MuJoCo then resets the cloth), a
non-finite position, or kinetic energy above what gravity can have released (a passive cloth starting at
rest in its rest shape: KE <= sum m g (z0 - z)); such a run is reported, never timed.
"""

from __future__ import annotations

import dataclasses

import common  # noqa: F401  (puts this checkout on sys.path)
import numpy as np

import warp_cloth as wc
from warp_cloth import colliders

__all__ = ["CALIBRATED_YOUNG", "CLOTHS", "ClothSpec", "FlexMatch", "MuJoCo", "Ours", "calibrate_young",
           "cloth_spec", "flex_xml", "matched_flex", "matching", "mujoco_model", "unstable_reason"]

BOX_HALF = (0.2, 0.2, 0.25)  # the drop scene's box [m], centred under the cloth, top at z = 0.5
BOX_FRICTION = 0.3
HANG_TOP = 1.0  # the hung cloth's top edge [m]
DROP_HEIGHT = 0.55  # the dropped cloth's height [m]
GRAVITY = 9.81
CLOTHS = {"towel": (30, 30, 0.02), "paper": (10, 5, 0.08)}  # (nx, ny, spacing [m])
# Young's modulus [Pa] of the flex whose settled lowest point equals ours (calibrate_young, 2026-12-17).
CALIBRATED_YOUNG = {(30, 30, 0.02): 4760.0, (10, 5, 0.08): 4490.0}
MUJOCO_WARNINGS: list = []  # the text of every MuJoCo warning since the first model was built
YOUNG_CEILING = 9000.0  # the towel's shell diverges at this E under Euler, dt 1 ms (measured)


@dataclasses.dataclass(frozen=True)
class ClothSpec:
    """One benchmark cloth: nx x ny particles ``spacing`` apart, the seed material, hanging or dropped."""

    nx: int
    ny: int
    spacing: float
    scene: str  # "hang" or "drop"
    self_collision: bool
    material: wc.materials.Material = wc.materials.SEED_TABLE_I

    @property
    def label(self) -> str:
        return f"{self.nx}x{self.ny}"

    @property
    def size(self) -> tuple:
        """(width, height) [m]."""
        return (self.nx - 1) * self.spacing, (self.ny - 1) * self.spacing

    def cloth(self) -> wc.Cloth:
        w, h = self.size
        if self.scene == "hang":
            return wc.Cloth.grid(nx=self.nx, ny=self.ny, spacing=self.spacing, material=self.material,
                                 origin=(-0.5 * w, 0.0, HANG_TOP), plane="xz")  # rows go down from the top
        return wc.Cloth.grid(nx=self.nx, ny=self.ny, spacing=self.spacing, material=self.material,
                             origin=(-0.5 * w, -0.5 * h, DROP_HEIGHT), plane="xy")

    def pinned(self) -> list:
        """Our pinned particle indices (the two top corners when hanging)."""
        cloth = self.cloth()
        return [cloth.points["top_left"], cloth.points["top_right"]] if self.scene == "hang" else []


def cloth_spec(name: str, scene: str, self_collision: bool) -> ClothSpec:
    """A ClothSpec from a name of CLOTHS or "NXxNY@SPACING" (e.g. "20x20@0.02")."""
    if name in CLOTHS:
        nx, ny, spacing = CLOTHS[name]
    else:
        grid, _, spacing = name.partition("@")
        nx, _, ny = grid.partition("x")
        nx, ny, spacing = int(nx), int(ny or nx), float(spacing or 0.02)
    return ClothSpec(nx, ny, spacing, scene, self_collision)


class Ours:
    """warp-cloth: symplectic Euler, dt 1 ms, strain limiting (the default), self-collision as asked; ``fused``:
    the Simulator's fused_steps (None: auto, the library's default)."""

    name = "warp_cloth"

    def __init__(self, spec: ClothSpec, worlds: int, device: str, fused: bool | None = None):
        cloth = spec.cloth()
        if spec.scene == "hang":
            scene = wc.Scene(cloth).pin(spec.pinned())
        else:
            box = colliders.Box(center=(0.0, 0.0, BOX_HALF[2]), half_extents=BOX_HALF, friction=BOX_FRICTION)
            scene = wc.Scene(cloth, colliders=[box])
        self.rest = cloth.positions
        self.masses = np.asarray(cloth.masses, dtype=np.float64)
        self.masses[spec.pinned()] = 0.0  # a pin does no work: leave it out of the energy bound
        self.sim = wc.Simulator([scene] * worlds, dt=1e-3, integrator="symplectic_euler", device=device,
                                self_collision=spec.self_collision, **({} if fused is None else {"fused_steps": fused}))

    def step(self, steps: int) -> None:
        self.sim.step(steps)

    def synchronize(self) -> None:
        import warp as wp

        wp.synchronize_device(self.sim.device)

    def positions(self) -> np.ndarray:
        return self.sim.positions(0)

    def unstable(self) -> str | None:
        return unstable_reason(self.sim.positions(0), self.sim.velocities(0), self.rest, self.masses)


def unstable_reason(x, v, rest, masses, resets: int = 0) -> str | None:
    """Why a run is not a stable cloth, or None: ``resets`` > 0 (MuJoCo reset it), a non-finite value, or
    kinetic energy above the potential energy gravity can have released (1 mJ + 20 % slack for soft contact).
    x, v, rest: [n, 3] m, m/s, m; masses: [n] kg (0 for pinned particles)."""
    if resets:
        last = f": {MUJOCO_WARNINGS[-1].strip()}" if MUJOCO_WARNINGS else ""
        return f"reset {resets} times (MuJoCo's bad-acceleration warning{last})"
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
        return "non-finite positions or velocities"
    kinetic = 0.5 * float(np.sum(masses * np.sum(np.asarray(v, float) ** 2, axis=1)))
    released = GRAVITY * float(np.sum(masses * (np.asarray(rest, float)[:, 2] - np.asarray(x, float)[:, 2])))
    if kinetic > 1.2 * max(released, 0.0) + 1e-3:
        return f"kinetic energy {kinetic:.3g} J above the {released:.3g} J gravity released"
    return None


def matching(ours_rest: np.ndarray, peer_rest: np.ndarray, spacing: float) -> np.ndarray:
    """index[k]: the peer particle at our particle k's rest position (the grids coincide at rest)."""
    key = {tuple(np.round(p / (0.25 * spacing)).astype(int)): i for i, p in enumerate(peer_rest)}
    return np.array([key[tuple(np.round(p / (0.25 * spacing)).astype(int))] for p in ours_rest])


@dataclasses.dataclass(frozen=True)
class FlexMatch:
    """The flex parameters matched to our lattice (module docstring): SI units."""

    young: float  # [Pa]
    young_estimate: float  # rho g H / (2 tau) / thickness [Pa], the physics estimate
    poisson: float
    thickness: float  # [m]
    edge_damping: float  # [N s/m] per edge
    radius: float  # [m]
    friction: float


def matched_flex(spec: ClothSpec, young: float | None = None) -> FlexMatch:
    """The flex for ``spec``; ``young`` overrides the calibrated (or, uncalibrated, estimated) modulus."""
    m = spec.material
    tau = wc.options.StrainLimitOptions().tau  # the default strain limit
    estimate = m.density * GRAVITY * spec.size[1] / (2.0 * tau) / m.thickness  # H: the hung height
    if young is None:
        young = CALIBRATED_YOUNG.get((spec.nx, spec.ny, spec.spacing), estimate)
    return FlexMatch(young=float(young), young_estimate=float(estimate),
                     poisson=m.k_shear / (m.k_structural + m.k_shear), thickness=m.thickness,
                     edge_damping=m.d_structural, radius=0.5 * m.thickness, friction=0.3)


def flex_xml(spec: ClothSpec, match: FlexMatch, stretch: str = "matched") -> str:
    """The MuJoCo model of ``spec``: a flexcomp grid (vertex ix * ny + iy; iy = ny - 1 is the top row).
    ``stretch``: "matched" (the shell above) or "equality" (edges held at rest length by constraints)."""
    nx, ny, s = spec.nx, spec.ny, spec.spacing
    h = spec.size[1]
    if spec.scene == "hang":  # the grid's y axis turned to z
        placement, box = f'pos="0 0 {HANG_TOP - 0.5 * h}" euler="90 0 0"', ""
        pins = f'<pin grid="0 {ny - 1} {nx - 1} {ny - 1}"/>'
    else:
        placement, pins = f'pos="0 0 {DROP_HEIGHT}"', ""
        box = (f'<geom type="box" size="{BOX_HALF[0]} {BOX_HALF[1]} {BOX_HALF[2]}" pos="0 0 {BOX_HALF[2]}" '
               f'friction="{BOX_FRICTION}"/>')
    equality = stretch == "equality"
    return f"""
<mujoco model="cloth">
  <option timestep="0.001" integrator="Euler" solver="Newton" tolerance="1e-6"/>
  <size memory="200M"/>
  <worldbody>
    {box}
    <flexcomp name="cloth" type="grid" count="{nx} {ny} 1" spacing="{s} {s} {s}" {placement}
              radius="{match.radius}" dim="2" mass="{spec.cloth().masses.sum()}">
      <edge equality="{'true' if equality else 'false'}" damping="{match.edge_damping}"/>
      <elasticity young="{match.young}" poisson="{match.poisson}" thickness="{match.thickness}"
                  elastic2d="{'bend' if equality else 'both'}"/>
      <contact selfcollide="{'auto' if spec.self_collision else 'none'}" friction="{match.friction}"/>
      {pins}
    </flexcomp>
  </worldbody>
</mujoco>"""


def mujoco_model(spec: ClothSpec, match: FlexMatch | None = None, stretch: str = "matched"):
    """(MjModel, index) for ``spec``: masses and drag set per vertex from our cloth; index[k] is the flex
    vertex at our particle k."""
    import mujoco

    # MuJoCo's warnings (the reset) go to MUJOCO_WARNINGS, not to a MUJOCO_LOG.TXT in the working directory.
    mujoco.set_mju_user_warning(MUJOCO_WARNINGS.append)
    match = match or matched_flex(spec)
    model = mujoco.MjModel.from_xml_string(flex_xml(spec, match, stretch))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cloth = spec.cloth()
    index = matching(cloth.positions, data.flexvert_xpos, spec.spacing)
    bodies = model.flex_vertbodyid[index]
    moving = bodies > 0  # pinned vertices belong to the world body
    model.body_mass[bodies[moving]] = cloth.masses[moving]
    drag = spec.material.air_damping * np.asarray(cloth.areas)
    for body, c in zip(bodies[moving], drag[moving], strict=True):  # each vertex: three slide joints
        start = model.body_dofadr[body]
        model.dof_damping[start:start + model.body_dofnum[body]] = c
    return model, index


def calibrate_young(spec: ClothSpec, ours_lowest: float, settle: float = 4.0, rounds: int = 7,
                    log=print) -> float:
    """Young's modulus [Pa] whose flex, hung ``settle`` s (mean of the last second), reaches ``ours_lowest``
    [m] (the closest tried): bisection in log E between the physics estimate / 4 and YOUNG_CEILING (or 16 estimates)."""
    import mujoco

    estimate = matched_flex(spec).young_estimate
    low, high = np.log(estimate / 4.0), np.log(max(YOUNG_CEILING, 16.0 * estimate))
    best = (np.inf, float(np.exp(0.5 * (low + high))))
    for _ in range(rounds):
        young = float(np.exp(0.5 * (low + high)))
        model, _ = mujoco_model(dataclasses.replace(spec, scene="hang", self_collision=False),
                                dataclasses.replace(matched_flex(spec), young=young))
        data = mujoco.MjData(model)
        lows = []
        for k in range(round(settle / 0.1)):
            mujoco.mj_step(model, data, nstep=100)
            if k >= round(settle / 0.1) - 10:
                lows.append(float(data.flexvert_xpos[:, 2].min()))
        lowest = float(np.mean(lows))
        stable = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
        log(f"  calibrate {spec.label}: E {young:.0f} Pa -> lowest {lowest:.4f} m (ours {ours_lowest:.4f})"
            + ("" if stable else " unstable"))
        if stable and abs(lowest - ours_lowest) < best[0]:
            best = (abs(lowest - ours_lowest), young)
        if not stable or lowest > ours_lowest:
            high = np.log(young)  # too stiff (or diverged): soften
        else:
            low = np.log(young)
    return best[1]


class MuJoCo:
    """MuJoCo's flex on the CPU (``mujoco``): one MjData per world, stepped in turn."""

    name = "mujoco"

    def __init__(self, spec: ClothSpec, worlds: int, device: str, stretch: str = "matched"):
        import mujoco

        self.mujoco = mujoco
        self.model, _ = mujoco_model(spec, stretch=stretch)
        self.data = [mujoco.MjData(self.model) for _ in range(worlds)]
        for data in self.data:
            mujoco.mj_forward(self.model, data)
        self.rest = self.data[0].flexvert_xpos.copy()
        bodies = self.model.flex_vertbodyid
        self.masses = np.where(bodies > 0, self.model.body_mass[bodies], 0.0)

    def step(self, steps: int) -> None:
        for data in self.data:
            self.mujoco.mj_step(self.model, data, nstep=steps)

    def synchronize(self) -> None:
        pass

    def positions(self) -> np.ndarray:
        return self.data[0].flexvert_xpos.copy()

    def velocities(self, data) -> np.ndarray:
        """[nflexvert, 3] m/s: each vertex body's three slide joints (0 for pinned vertices)."""
        v = np.zeros((self.model.nflexvert, 3))
        for i, body in enumerate(self.model.flex_vertbodyid):
            if body > 0:
                start = self.model.body_dofadr[body]
                v[i] = data.qvel[start:start + 3]
        return v

    def unstable(self) -> str | None:
        bad = self.mujoco.mjtWarning.mjWARN_BADQACC
        for data in self.data:
            reason = unstable_reason(data.flexvert_xpos, self.velocities(data), self.rest, self.masses,
                                     resets=data.warning[bad].number)
            if reason:
                return reason
        return None
