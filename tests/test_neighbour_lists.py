"""Self-contact through neighbour lists: between builds the listed candidates find every contact an
O(n^2) search finds (randomized moves below and past the trigger, lists that overflow, a sheet carried
fast as a whole while a fold closes), and the rebuild fires exactly when the particles' displacements
spread past twice the trigger, on the host-gated CPU path and on the device-gated path that CUDA graphs take."""

import dataclasses

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import collision
from warp_cloth.meshes import triangles


def _record(kernel, dim, inputs, outputs, device):
    def launch():
        wp.launch(kernel, dim, inputs, outputs, device=device)

    launch.launch_name = kernel.key
    return launch


def folded_sheet(thickness=0.002, spacing=0.02, shift=0.3, worlds=1, host_gated=True, monkeypatch=None):
    """A 10 x 8 sheet folded onto itself (the top layer 0.6 thickness up, ``shift`` spacings along x),
    one particle pinned; returns (sim, rest, folded positions of one world)."""
    cloth = wc.Cloth.grid(nx=10, ny=8, spacing=spacing, plane="xy",
                          material=dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=thickness))
    if monkeypatch is not None:
        monkeypatch.setattr(collision, "HOST_GATED_REBUILD", host_gated)
    sim = wc.Simulator([wc.Scene(cloth).pin([75]) for _ in range(worlds)], device="cpu", self_collision=True,
                       self_collision_triangles=True, self_collision_triangle_search="grid")
    rest = cloth.positions
    folded = rest.copy()
    top = rest[:, 1] > 0.5 * rest[:, 1].max()
    folded[top, 1] = rest[:, 1].max() - rest[top, 1]
    folded[top, 0] += shift * spacing
    folded[top, 2] = 0.6 * thickness
    return sim, rest, folded


def contact_counts(sim, positions):
    """Run one self-contact pass (up to the apply) on ``positions`` (all worlds); each particle's contact count."""
    contacts = sim.contacts
    state = wc.State(positions, "cpu")
    for call in contacts.record(state, state, sim.control, 1e-3, _record):
        if call.launch_name == "apply_self_contact":
            break
        call()
    counts = contacts.count.numpy().copy()
    for array in (contacts.dx, contacts.dv, contacts.count):
        array.zero_()
    return counts


def _closest_points(p, a, b, c):
    """Closest points of triangles (a, b, c) (m, 3) to points p (m, 3), by minimising over the face and edges."""
    best = np.full(len(p), np.inf)
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    projected = p - np.sum((p - a) * normal, axis=1, keepdims=True) * normal
    e1, e2 = b - a, c - a
    d = projected - a
    g11, g12, g22 = np.sum(e1 * e1, 1), np.sum(e1 * e2, 1), np.sum(e2 * e2, 1)
    r1, r2 = np.sum(d * e1, 1), np.sum(d * e2, 1)
    det = g11 * g22 - g12 * g12
    u, v = (g22 * r1 - g12 * r2) / det, (g11 * r2 - g12 * r1) / det
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)
    best[inside] = np.linalg.norm(p - projected, axis=1)[inside]
    for s, t in ((a, b), (b, c), (c, a)):
        w = np.clip(np.sum((p - s) * (t - s), 1) / np.sum((t - s) ** 2, 1), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (s + w[:, None] * (t - s)), axis=1))
    return best


def brute_force_counts(points, rest, tris, inv_mass, thickness, exclusion):
    """Each particle's contact count by testing every pair and every particle-triangle: (counts, borderline)."""
    n = len(points)
    counts = np.zeros(n)
    borderline = np.zeros(n, dtype=bool)
    distance = np.linalg.norm(points[:, None] - points[None], axis=2)
    far = np.linalg.norm(rest[:, None] - rest[None], axis=2) >= exclusion
    np.fill_diagonal(far, False)
    free = inv_mass != 0
    counts += np.sum(far & (distance < thickness) & free[:, None], axis=1)
    borderline |= np.any(far & (np.abs(distance - thickness) < 1e-5), axis=1)
    p = np.repeat(np.arange(n), len(tris))
    t = np.tile(np.arange(len(tris)), n)
    corners = tris[t]
    keep = ~np.any(corners == p[:, None], axis=1)
    keep &= np.min(np.linalg.norm(rest[corners] - rest[p][:, None], axis=2), axis=1) >= exclusion
    p, corners = p[keep], corners[keep]
    d = _closest_points(points[p], *(points[corners[:, k]] for k in range(3)))
    touching = d < thickness
    for index in np.flatnonzero(touching):
        counts[[p[index], *corners[index]]] += 1
    near = np.abs(d - thickness) < 1e-5
    borderline[p[near]] = True
    borderline[corners[near].reshape(-1)] = True
    return counts, borderline


def assert_counts_match(sim, rest, points, worlds=1):
    counts = contact_counts(sim, np.tile(points, (worlds, 1)))
    contacts = sim.contacts
    n = len(points)
    inv_mass = sim.control.inv_mass.numpy()[:n]
    expected, borderline = brute_force_counts(points.astype(np.float32).astype(np.float64), rest,
                                              triangles(sim.scenes[0].cloth.faces), inv_mass, contacts.thickness,
                                              contacts.exclusion)
    for world in range(worlds):
        np.testing.assert_array_equal(counts[world * n:(world + 1) * n][~borderline], expected[~borderline])
    return expected


@pytest.mark.parametrize(("thickness", "spacing", "worlds"), [(0.002, 0.02, 1), (0.01, 0.02, 2), (0.002, 0.08, 1)])
def test_listed_contacts_equal_brute_force_through_random_moves(thickness, spacing, worlds):
    # Build once, then move every particle by a random amount below the trigger (no rebuild: the lists
    # and their skip tests must still find everything), and now and then past it (a rebuild).
    sim, rest, folded = folded_sheet(thickness, spacing, worlds=worlds)
    rng = np.random.default_rng(11)
    start = folded + rng.normal(scale=0.1 * thickness, size=folded.shape)
    expected = assert_counts_match(sim, rest, start, worlds)
    assert expected.sum() > 50
    trigger = sim.contacts.lists.trigger
    builds = sim.contacts.neighbour_counts()["builds"]
    for trial in range(8):
        direction = rng.normal(size=folded.shape)
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        far = trial % 4 == 3
        size = rng.uniform(0.0, 1.5 if far else 0.98, size=(len(folded), 1)) * trigger
        if far:
            size[0] = 1.2 * trigger  # at least one past it
        moved = start + direction * size
        assert_counts_match(sim, rest, moved, worlds)
        now = sim.contacts.neighbour_counts()["builds"]
        assert now == builds + (1 if far else 0), trial
        builds = now
        if far:
            start = moved  # the lists now start here
    assert not sim.contacts.neighbour_counts()["overflowed"].any()


def test_an_overflowing_particle_searches_again_and_misses_nothing(monkeypatch):
    monkeypatch.setattr(collision, "list_capacities", lambda within, area: (1, 1))
    sim, rest, folded = folded_sheet(0.01, 0.02)
    rng = np.random.default_rng(12)
    start = folded + rng.normal(scale=0.001, size=folded.shape)
    assert_counts_match(sim, rest, start)
    assert sim.contacts.neighbour_counts()["overflowed"].sum() > 20
    trigger = sim.contacts.lists.trigger
    moved = start + rng.uniform(-0.5, 0.5, size=start.shape) * trigger  # under it: no rebuild
    assert_counts_match(sim, rest, moved)
    assert sim.contacts.neighbour_counts()["builds"] == 1


@pytest.mark.parametrize("host_gated", [True, False])
def test_the_rebuild_fires_when_the_displacements_spread_past_twice_the_trigger(host_gated, monkeypatch):
    # The lists stay complete while no two displacements since the build differ by more than the margin;
    # the check bounds that by min(2 x the farthest, the diagonal of the displacements' box) and rebuilds
    # past 2 x trigger. A lone particle moved by s: both bounds are >= s, the box's is s. The sheet moved
    # as a whole: the box is a point, however far it went (a farthest-particle trigger would rebuild).
    sim, _, folded = folded_sheet(monkeypatch=monkeypatch, host_gated=host_gated)
    lists = sim.contacts.lists
    assert 0.0 < lists.trigger <= 0.5 * lists.margin  # completeness needs trigger <= margin / 2
    contact_counts(sim, folded)
    assert sim.contacts.neighbour_counts()["builds"] == 1
    np.testing.assert_array_equal(lists.x_build.numpy(), folded.astype(np.float32))
    whole = np.array([3.0, -4.0, 2.0]) / np.sqrt(29.0)  # a unit direction
    builds = 1
    for step, (everyone, alone, rebuilds) in enumerate([(0.0, 1.98, False), (0.0, 1.0, False), (0.0, 2.02, True),
                                                       (5.0, 0.0, False), (5.0, 1.9, False), (5.0, 2.1, True),
                                                       (-20.0, 0.0, False)]):
        moved = lists.x_build.numpy().astype(np.float64) + everyone * lists.trigger * whole
        particle = 13 + 7 * step
        moved[particle, 2] += alone * lists.trigger
        built = lists.x_build.numpy().copy()
        contact_counts(sim, moved)
        builds += rebuilds
        assert sim.contacts.neighbour_counts()["builds"] == builds, step
        assert lists.rebuild.numpy()[0] == 0  # cleared by the pass
        if rebuilds:
            np.testing.assert_array_equal(lists.x_build.numpy(), moved.astype(np.float32))
            np.testing.assert_array_equal(lists.moved.numpy(), 0.0)  # the farthest and the spread
            np.testing.assert_array_equal(lists.box.numpy()[:2], 0.0)
        else:
            np.testing.assert_array_equal(lists.x_build.numpy(), built)
            displacement = moved.astype(np.float32) - built
            assert lists.moved.numpy()[1] == pytest.approx(alone * lists.trigger, rel=1e-3, abs=1e-6), step
            np.testing.assert_allclose(lists.box.numpy()[:2], [displacement.min(axis=0), displacement.max(axis=0)],
                                       atol=1e-7)


def test_host_and_device_gated_rebuilds_list_the_same(monkeypatch):
    results = []
    for host_gated in (True, False):
        sim, _, folded = folded_sheet(0.01, 0.02, monkeypatch=monkeypatch, host_gated=host_gated)
        counts = contact_counts(sim, folded)
        lists = sim.contacts.lists
        results.append((counts, lists.pair_count.numpy(), lists.face_count.numpy(), lists.faces.numpy()))
    for first, second in zip(*results, strict=True):
        np.testing.assert_array_equal(first, second)


def test_a_sheet_carried_fast_as_a_whole_while_its_fold_closes_misses_no_contact():
    # The whole sheet is carried 0.8 trigger a pass (a farthest-particle trigger would rebuild every other
    # pass) while its top layer closes on the bottom one from above the lists' reach, 0.3 trigger a pass:
    # only the closing spreads the displacements, so the lists are rebuilt a few times, and every pass's
    # contacts are an O(n^2) search's (a trigger that let the fold close unseen would miss them).
    thickness = 0.002
    sim, rest, folded = folded_sheet(thickness, 0.02)
    lists = sim.contacts.lists
    trigger, margin = lists.trigger, lists.margin
    top = folded[:, 2] > 0.0
    start = folded.copy()
    start[top, 2] = thickness + margin + 2.0 * thickness  # no pair of layers listed at the first build
    carry = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])
    touching = 0.0
    for step in range(17):
        moved = start + step * 0.8 * trigger * carry
        closing = np.maximum(start[top, 2] - step * 0.3 * trigger, 0.6 * thickness) - start[top, 2]
        moved[top, 2] += closing
        touching = assert_counts_match(sim, rest, moved).sum()
    assert touching > 50  # the layers touch at the end
    builds = sim.contacts.neighbour_counts()["builds"]
    assert 2 <= builds <= 4, builds  # the first, and one or more as the fold closed: not one per two passes


@pytest.mark.parametrize("fused", [True, False])
def test_a_falling_carried_fold_runs_as_with_a_full_search_every_substep(fused, monkeypatch):
    # The same physics through a full hash search every substep (no lists): an independent reference, summed
    # in another order, so equal to float rounding. The sheet falls and flies sideways at 3 m/s (common
    # motion), its top layer closing on the bottom at 0.5 m/s; nothing pinned.
    runs = []
    for lists in (True, False, None):  # None: no self-collision
        monkeypatch.setattr(collision, "USE_NEIGHBOUR_LISTS", bool(lists))
        sim, _, folded = folded_sheet(0.002, 0.02)
        sim = wc.Simulator(wc.Scene(sim.scenes[0].cloth), dt=1e-3, device="cpu", self_collision=lists is not None,
                           self_collision_triangles=True, self_collision_triangle_search="grid",
                           fused_steps=fused if lists else False)
        top = folded[:, 2] > 0.0
        start = folded.copy()
        start[top, 2] = 0.012
        velocity = np.tile([3.0, 1.0, 0.0], (len(start), 1))
        velocity[top, 2] = -0.5
        sim.set_positions(start)
        sim.set_velocities(velocity)
        sim.step(30)
        runs.append((sim.positions(), sim.velocities(), sim.contacts.neighbour_counts()))
    (x_lists, v_lists, counts), (x_full, v_full, _), (x_free, _, _) = runs
    assert 2 <= counts["builds"] <= 6, counts["builds"]  # 9 cm carried: a 4 mm farthest-particle trigger: 20 builds
    assert np.abs(x_free - x_full).max() > 2e-3  # the layers met: self-contact shaped the run
    np.testing.assert_allclose(x_lists, x_full, rtol=0, atol=1e-6)
    np.testing.assert_allclose(v_lists, v_full, rtol=0, atol=1e-4)
