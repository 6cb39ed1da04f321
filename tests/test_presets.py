"""The material presets against their sources: Table I of the seed paper, and the hang it produces.

A preset's numbers are only data, so no physics test notices a changed one. Here the seed preset
is compared with the paper's Table I field by field, and the paper's hanging cloth (10 x 5
particles, 80 mm, hung by a corner) is run with it and compared with a float64 implementation
whose every coefficient, mass and rest length is written out in this file from the paper and the
lattice geometry (tests/reference64.py, given ``physics=``), and with that reference's recorded
positions. Over 0.5 s, k_shear x 10 moves the hang by 13 cm, k_structural x 2 by 7.6 cm and a
density 5 % higher by 2 cm (measured, largest particle); float32 rounding moves it by 0.3 mm.
"""

import numpy as np
import pytest
from reference64 import DoublePrecisionReference

import warp_cloth as wc

# The seed paper's Table I ("Parameter sets used in cloth model"), in its units: k [kg s^-2], d [kg s^-1].
PAPER_TABLE_I = {"k_structural": 0.3, "k_shear": 0.03, "k_bending": 0.003,
                 "d_structural": 0.01, "d_shear": 0.001, "d_bending": 0.0001}
PAPER_GRAVITY = 9.81  # [m s^-2], Table I
# What the paper leaves open and materials.py chooses (documented there): 200 g m^-2, drag, thickness.
DENSITY, AIR_DAMPING, THICKNESS = 0.2, 0.3, 0.002
NX, NY, SPACING, TOP = 10, 5, 0.08, 1.0  # the paper's 50-particle cloth, hung from z = 1 m
DT, STEPS, TAU = 1.0e-3, 500, 0.1
# Where the float64 reference (below, from the constants above) puts three corners after 0.5 s
# (particle 9 ends the pinned row, 40 starts the last row, 49 is the far corner); recorded once.
RECORDED = {
    9: [0.1197364077, 0.0, 0.2212480536],
    40: [-0.1457210265, 0.0, 0.6807719702],
    49: [-0.0825753022, 0.0, 0.1223521655],
}


def test_the_seed_preset_is_the_papers_table_i():
    preset = wc.materials.SEED_TABLE_I
    assert {name: getattr(preset, name) for name in PAPER_TABLE_I} == PAPER_TABLE_I
    assert (preset.density, preset.air_damping, preset.thickness) == (DENSITY, AIR_DAMPING, THICKNESS)
    assert wc.materials.PRESETS["seed_table_i"] is preset


@pytest.mark.parametrize(("name", "density", "thickness"), [
    ("cotton", 0.15, 0.0003), ("denim", 0.42, 0.0008), ("silk", 0.07, 0.0001)])
def test_the_fabric_presets_have_their_documented_weight_and_thickness(name, density, thickness):
    preset = wc.materials.PRESETS[name]
    assert (preset.density, preset.thickness) == (density, thickness)
    # woven fabric: stretching is far stiffer than shearing, shearing than bending
    assert preset.k_structural > 10 * preset.k_shear > 10 * preset.k_bending


def _paper_physics(model):
    """Every coefficient of the paper's cloth from this file's constants and the lattice geometry alone."""
    jj, ii = np.mgrid[0:NY, 0:NX]
    rest = np.stack([ii.reshape(-1) * SPACING, np.zeros(NX * NY), TOP - jj.reshape(-1) * SPACING], axis=1)
    pairs = model.spring_pairs_host.astype(np.int64)
    steps = np.abs(np.stack([pairs[:, 1] % NX - pairs[:, 0] % NX, pairs[:, 1] // NX - pairs[:, 0] // NX], axis=1))
    kind = np.select([steps.sum(axis=1) == 1, (steps == 1).all(axis=1), steps.max(axis=1) == 2],
                     ["structural", "shear", "bending"], "unknown")
    assert (kind != "unknown").all()
    # a corner stands for a quarter cell, an edge particle for half, an inner one for a whole cell
    area = (np.where((ii == 0) | (ii == NX - 1), 0.5, 1.0) * np.where((jj == 0) | (jj == NY - 1), 0.5, 1.0)
            ).reshape(-1) * SPACING * SPACING
    inv_mass = 1.0 / (DENSITY * area)
    inv_mass[0] = 0.0  # hung by corner 0
    return rest, {"rest_positions": rest, "inv_mass": inv_mass, "drag": AIR_DAMPING * area,
                  "stiffness": [PAPER_TABLE_I[f"k_{t}"] for t in kind],
                  "damping": [PAPER_TABLE_I[f"d_{t}"] for t in kind]}


def test_the_table_i_hang_matches_a_float64_reference_from_the_paper(device):
    cloth = wc.Cloth.grid(nx=NX, ny=NY, spacing=SPACING, material=wc.materials.SEED_TABLE_I,
                          origin=(0, 0, TOP), plane="xz")
    scene = wc.Scene(cloth, gravity=(0, 0, -PAPER_GRAVITY), ground=True).pin([0])
    sim = wc.Simulator(scene, dt=DT, strain_limit=TAU, device=device)
    rest, physics = _paper_physics(sim.model)
    reference = DoublePrecisionReference(sim.model, rest, dt=DT, strain_limit=TAU,
                                         iterations=sim.solver.strain_limit_iterations, physics=physics)
    for _ in range(STEPS):
        reference.step()
    sim.step(STEPS)
    for particle, position in RECORDED.items():
        np.testing.assert_allclose(reference.x[particle], position, atol=1e-8)  # the recorded hang
    # float32 rounding: 0.3 mm after 0.5 s on the CPU (measured); a changed preset value: 2 cm or more
    np.testing.assert_allclose(sim.positions(), reference.x, atol=2e-3)
    assert np.array_equal(sim.positions()[0], cloth.positions[0])
