"""Cloth lattices: indexing, spring counts, masses from density, spring colouring and the strain measure."""

import numpy as np
import pytest

import warp_cloth as wc
from warp_cloth._coloring import color_springs


def test_grid_indexing_and_spring_counts():
    nx, ny, h = 5, 4, 0.1
    cloth = wc.Cloth.grid(nx=nx, ny=ny, spacing=h, plane="xy", origin=(1.0, 2.0, 3.0))
    x = cloth.positions
    # particle (i, j) has index j * nx + i
    i, j = 3, 2
    np.testing.assert_allclose(x[j * nx + i], [1.0 + i * h, 2.0 + j * h, 3.0], atol=1e-6)
    assert len(cloth.springs["structural"]) == (nx - 1) * ny + nx * (ny - 1)
    assert len(cloth.springs["shear"]) == 2 * (nx - 1) * (ny - 1)
    assert len(cloth.springs["bending"]) == (nx - 2) * ny + nx * (ny - 2)
    np.testing.assert_allclose(cloth.rest_lengths("structural"), h, rtol=1e-6)
    np.testing.assert_allclose(cloth.rest_lengths("shear"), h * np.sqrt(2.0), rtol=1e-6)
    np.testing.assert_allclose(cloth.rest_lengths("bending"), 2 * h, rtol=1e-6)
    assert cloth.faces.shape == ((nx - 1) * (ny - 1), 4)


def test_hanging_plane_goes_down_from_origin():
    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.1, plane="xz", origin=(0, 0, 1.0))
    assert cloth.positions[:, 2].max() == pytest.approx(1.0)
    assert cloth.positions[-1, 2] == pytest.approx(0.8)
    np.testing.assert_allclose(cloth.positions[:, 1], 0.0)


def test_mass_follows_density_and_lattice_area():
    material = wc.materials.SEED_TABLE_I
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, material=material)
    area = (9 * 0.08) * (4 * 0.08)
    assert cloth.total_mass == pytest.approx(material.density * area, rel=1e-5)
    corner, edge, inner = cloth.masses[0], cloth.masses[1], cloth.masses[11]
    assert edge == pytest.approx(2 * corner) and inner == pytest.approx(4 * corner)
    uniform = wc.Cloth.grid(nx=3, ny=3, spacing=0.1, particle_mass=0.25)
    np.testing.assert_allclose(uniform.masses, 0.25)


def test_spring_colouring_is_a_proper_edge_colouring():
    cloth = wc.Cloth.grid(nx=13, ny=9, spacing=0.1)
    pairs = np.concatenate([cloth.springs["structural"], cloth.springs["shear"]])
    colors = color_springs(pairs, cloth.particle_count)
    assert colors.min() == 0
    for color in range(colors.max() + 1):
        ends = pairs[colors == color].reshape(-1)
        assert len(np.unique(ends)) == len(ends), f"colour {color} has two springs on one particle"
    degree = np.bincount(pairs.reshape(-1)).max()
    assert colors.max() + 1 <= 2 * degree - 1


def luby_rounds_in_numpy(pairs, particle_count, seed=0):
    """The colouring rounds written set by set in numpy (the reference): per colour, repeat: a candidate
    spring whose priority is the largest at both ends joins; candidates touching a joined end wait."""
    colors = np.full(len(pairs), -1)
    priority = np.random.default_rng(seed).permutation(len(pairs))
    remaining, color = np.arange(len(pairs)), 0
    while remaining.size:
        free = np.ones(particle_count, dtype=bool)
        candidates = remaining
        while candidates.size:
            a, b, p = pairs[candidates, 0], pairs[candidates, 1], priority[candidates]
            best = np.full(particle_count, -1)
            np.maximum.at(best, a, p)
            np.maximum.at(best, b, p)
            chosen = (best[a] == p) & (best[b] == p)
            colors[candidates[chosen]] = color
            free[a[chosen]] = free[b[chosen]] = False
            rest = candidates[~chosen]
            candidates = rest[free[pairs[rest, 0]] & free[pairs[rest, 1]]]
        remaining = remaining[colors[remaining] < 0]
        color += 1
    return colors


@pytest.mark.parametrize("case", ["lattice", "shirt", "random", "dense"])
def test_the_compiled_colouring_runs_the_reference_rounds(case):
    if case == "lattice":
        cloth = wc.Cloth.grid(nx=17, ny=11, spacing=0.1)
        pairs, n = np.concatenate([cloth.springs["structural"], cloth.springs["shear"]]), cloth.particle_count
    elif case == "shirt":
        cloth = wc.garments.shirt(spacing=0.08)
        pairs, n = np.concatenate([cloth.springs[t] for t in cloth.springs]), cloth.particle_count
    else:  # irregular graphs with repeated pairs; "dense" needs more than one 31-colour word per particle
        n = 60 if case == "random" else 40
        pairs = np.random.default_rng(3).integers(0, n, size=(400 if case == "random" else 1500, 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        assert case == "random" or len(np.unique(color_springs(pairs, n))) > 62
    for seed in (0, 5):
        np.testing.assert_array_equal(color_springs(pairs, n, seed=seed), luby_rounds_in_numpy(pairs, n, seed))


def test_strain_measure():
    cloth = wc.Cloth.grid(nx=3, ny=2, spacing=0.1)
    stretched = cloth.positions * np.array([1.5, 1.0, 1.0], dtype=np.float32)
    strain = cloth.strain(stretched, spring_types=("structural",))
    np.testing.assert_allclose(np.sort(strain), [0, 0, 0, 0.5, 0.5, 0.5, 0.5], atol=1e-6)


def test_a_new_material_brings_its_density_to_the_masses():
    import dataclasses

    base = wc.materials.SEED_TABLE_I
    heavy = dataclasses.replace(base, density=3.0 * base.density)
    cloth = wc.Cloth.grid(nx=4, ny=3, spacing=0.1, material=base)
    cloth.material = heavy
    fresh = wc.Cloth.grid(nx=4, ny=3, spacing=0.1, material=heavy)
    assert np.array_equal(cloth.masses, fresh.masses)  # as if built with it
    assert cloth.total_mass == pytest.approx(3.0 * wc.Cloth.grid(nx=4, ny=3, spacing=0.1, material=base).total_mass)
    given = wc.Cloth([[0, 0, 0], [0.1, 0, 0]], springs={"structural": [[0, 1]]}, masses=[0.2, 0.4], material=base)
    given.material = heavy
    assert given.masses == pytest.approx([0.6, 1.2])  # explicit masses scale with the density
    with pytest.raises(wc.ConfigurationError, match=r"material must be a warp_cloth\.Material"):
        cloth.material = "cotton"
