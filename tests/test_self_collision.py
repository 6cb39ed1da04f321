"""Self-collision: the spatial hash's pairs and contacts against brute force, folds that keep their layers
apart, the layers' friction against Coulomb's law, the triangles' reach, and which passes a scene launches."""

import dataclasses

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import colliders, collision
from warp_cloth.kernels import self_contact
from warp_cloth.meshes import triangles


def brute_force_pairs(points, radius):
    distance = np.linalg.norm(points[:, None] - points[None], axis=2)
    i, j = np.nonzero(np.triu(distance < radius, 1))
    return np.stack([i, j], axis=1)


@pytest.mark.parametrize("seed", [0, 1])
def test_hashed_pairs_equal_brute_force_on_random_clouds(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.6, 0.2, size=(300, 3))  # negative coordinates too
    pairs = collision.hashed_pairs(points, 0.08)
    assert len(pairs) > 50
    np.testing.assert_array_equal(pairs, brute_force_pairs(points, 0.08))


def test_hashed_pairs_equal_brute_force_on_a_crumpled_lattice():
    cloth = wc.Cloth.grid(nx=12, ny=12, spacing=0.02, origin=(-0.1, -0.3, -0.05), plane="xy")
    rng = np.random.default_rng(3)
    points = cloth.positions + rng.normal(scale=0.006, size=cloth.positions.shape)
    pairs = collision.hashed_pairs(points, 0.021)
    np.testing.assert_array_equal(pairs, brute_force_pairs(points.astype(np.float32), 0.021))


@pytest.mark.parametrize("plane", ["xy", "xz"])
def test_hashed_pairs_equal_brute_force_on_a_wide_flat_sheet(plane):
    # An axis-aligned sheet on a coarse lattice, searched at a radius a little over its spacing:
    # every candidate must be found from the cells the query box overlaps, and no pair twice.
    cloth = wc.Cloth.grid(nx=30, ny=30, spacing=0.08, origin=(-1.2, -1.2, 0.5), plane=plane)
    rng = np.random.default_rng(7)
    points = cloth.positions + rng.normal(scale=0.01, size=cloth.positions.shape) * [1, 1, 0.1]
    pairs = collision.hashed_pairs(points, 0.09)
    assert len(pairs) > 1000
    np.testing.assert_array_equal(pairs, brute_force_pairs(points.astype(np.float32), 0.09))


def test_the_parallel_hash_build_gives_the_serial_builds_table():
    # CUDA builds the table by keys, a radix sort and slot ranges; the CPU by a serial counting sort.
    # Both run here on the CPU and must give the same table, entry for entry (two worlds of 500).
    from warp_cloth.spatial_hash import SpatialHashTable

    rng = np.random.default_rng(8)
    x = wp.array(rng.uniform(-0.3, 0.3, size=(1000, 3)), dtype=wp.vec3, device="cpu")
    tables = []
    for parallel in (False, True):
        table = SpatialHashTable(1000, 500, 0.05, "cpu")
        table.build(x, parallel=parallel)
        tables.append([getattr(table.table, name).numpy() for name in ("slot_start", "slot_end", "ids", "cells",
                                                                         "points")])
    (start, end, *entries), (parallel_start, parallel_end, *parallel_entries) = tables
    np.testing.assert_array_equal(end - start, parallel_end - parallel_start)  # the same slots hold as many
    filled = end > start
    np.testing.assert_array_equal(start[filled], parallel_start[filled])  # an empty slot's start is free
    for serial, parallel in zip(entries, parallel_entries, strict=True):
        np.testing.assert_array_equal(serial, parallel)
    assert (end - start).sum() == 1000 and (end - start).max() > 1  # every particle once, some slots shared

def fold(self_collision):
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, plane="xy", material=wc.materials.SEED_TABLE_I, name="towel")
    task = wc.tasks.Fold(cloth, speed=0.4)
    sim = wc.Simulator(task.scene, dt=1.0e-3, device="cpu", self_collision=self_collision)
    sim.set_positions(task.start_positions)
    result = sim.run(task.duration, fps=30, keep_frames=True)
    return task, result


def top_below_bottom(task, x, margin):
    """Top-half particles lying over the bottom half's surface but lower than it plus ``margin``."""
    nx, ny = task.cloth.lattice.nx, task.cloth.lattice.ny
    bottom_rows = np.arange((ny // 2) * nx, ny * nx)  # rows from the fold line to the far edge
    tris = triangles(task.cloth.faces)
    tris = tris[np.all(np.isin(tris, bottom_rows), axis=1)]
    low = []
    for p in range(0, (ny // 2) * nx):
        for a, b, c in tris:
            # Barycentric coordinates of p's xy in the triangle's xy.
            t = np.array([x[b, :2] - x[a, :2], x[c, :2] - x[a, :2]]).T
            if abs(np.linalg.det(t)) < 1e-12:
                continue
            u, v = np.linalg.solve(t, x[p, :2] - x[a, :2])
            if u >= 0 and v >= 0 and u + v <= 1:
                surface = (1 - u - v) * x[a, 2] + u * x[b, 2] + v * x[c, 2]
                if x[p, 2] < surface + margin:
                    low.append(p)
                break
    return low


def test_folded_towel_keeps_its_layers_apart():
    task, result = fold(self_collision=True)
    thickness = task.cloth.material.thickness
    rest = task.cloth.rest_positions
    rest_distance = np.linalg.norm(rest[:, None] - rest[None], axis=2)
    far_at_rest = rest_distance >= collision.REST_EXCLUSION_THICKNESSES * thickness
    for frame in result.positions:
        distance = np.linalg.norm(frame[:, None] - frame[None], axis=2)
        assert distance[far_at_rest].min() >= 0.5 * thickness
    assert top_below_bottom(task, result.positions[-1].astype(np.float64), 0.5 * thickness) == []


def test_without_self_collision_the_fold_passes_through():
    # The same check must catch a fold that sinks through itself, or it proves nothing.
    task, result = fold(self_collision=False)
    thickness = task.cloth.material.thickness
    assert len(top_below_bottom(task, result.positions[-1].astype(np.float64), 0.5 * thickness)) > 5


def test_only_the_passes_a_scene_needs_are_launched():
    cloth = wc.Cloth.grid(nx=4, ny=4, spacing=0.02, plane="xy")

    def names(scene, **options):
        sim = wc.Simulator(scene, device="cpu", **options)
        return sim.solver.launch_names(sim._states[0], sim._states[1], sim.control, sim.dt)

    bare = names(wc.Scene(cloth))
    assert not any("contact" in n or "collide" in n or "hash" in n or "mesh" in n for n in bare)
    assert names(wc.Scene(cloth), self_collision=False) == bare
    assert sim_contacts_built(wc.Scene(cloth)) == (None, None)
    with_ball = names(wc.Scene(cloth, colliders=[colliders.Sphere((0, 0, -1), 0.1)]))
    assert with_ball == [*bare, "collide_with_colliders"]
    particles_only = names(wc.Scene(cloth), self_collision=True, self_collision_triangles=False)
    listed = [*bare, "neighbour_check", "neighbour_spread", "neighbour_rebuild", "self_contact_listed",
              "apply_self_contact"]
    assert particles_only == listed
    assert names(wc.Scene(cloth), self_collision=True, self_collision_triangles=True) == listed


def test_the_triangle_tree_is_built_over_the_rest_shape():
    # The BVH is refitted, never rebuilt: built over coincident points its boxes all overlap, and on
    # an H100 a query walked most of the tree (the triangle pass cost 62x the bare step at 64^2).
    cloth = wc.Cloth.grid(nx=6, ny=5, spacing=0.02, plane="xy", origin=(-0.3, 0.2, 1.0))
    sim = wc.Simulator([wc.Scene(cloth), wc.Scene(cloth)], device="cpu", self_collision=True,
                       self_collision_triangles=True, self_collision_triangle_search="bvh")
    corners = sim.model.rest_positions[sim.contacts.contact.triangles.numpy()]
    np.testing.assert_array_equal(sim.contacts._triangle_lowers.numpy(), corners.min(axis=1))
    np.testing.assert_array_equal(sim.contacts._triangle_uppers.numpy(), corners.max(axis=1))
    assert np.ptp(corners.reshape(-1, 3), axis=0)[:2].min() > 0.05  # spread out, not coincident
    sim.step(3)  # the boxes follow the cloth: refitted to each substep's positions
    corners = sim.positions()[sim.contacts.contact.triangles.numpy() % sim.world_particles]
    np.testing.assert_allclose(sim.contacts._triangle_lowers.numpy()[:len(corners) // 2],
                               corners[:len(corners) // 2].min(axis=1), atol=1e-6)


def _point_triangle_distance(p, a, b, c):
    """Distance from p to triangle abc: inside its plane's projection, else to the nearest edge."""
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    projected = p - np.dot(p - a, normal) * normal
    weights = np.linalg.solve(np.array([b - a, c - a]) @ np.array([b - a, c - a]).T,
                              np.array([b - a, c - a]) @ (projected - a))
    if weights.min() >= 0.0 and weights.sum() <= 1.0:
        return abs(np.dot(p - a, normal))
    best = np.inf
    for u, v in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0.0, 1.0)
        best = min(best, np.linalg.norm(p - (u + t * (v - u))))
    return best


@pytest.mark.parametrize("search", ["grid", "bvh"])
@pytest.mark.parametrize(("thickness", "spacing", "shift", "worlds"), [
    (0.01, 0.03, 0.0, 1),  # thick: a third of the spacing, the layers' particles one above the other
    (0.002, 0.08, 0.45, 1),  # the paper's 2 mm on 80 mm, the top layer over the triangles' insides
    (0.002, 0.02, 0.3, 2),  # 1/10, two worlds in the same place: neither may see the other
])
def test_self_contacts_equal_brute_force_on_a_folded_sheet(search, thickness, spacing, shift, worlds):
    # A 10 x 8 sheet folded over itself, the top layer 0.6 thickness above the bottom one (shifted
    # along x by ``shift`` spacings), jittered; one pinned particle still pushes the triangles it meets.
    cloth = wc.Cloth.grid(nx=10, ny=8, spacing=spacing, plane="xy",
                          material=dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=thickness))
    scenes = [wc.Scene(cloth).pin([75]) for _ in range(worlds)]
    sim = wc.Simulator(scenes, device="cpu", self_collision=True,
                       self_collision_triangles=True, self_collision_triangle_search=search)
    contacts = sim.contacts
    assert contacts.triangle_search == search
    rest = cloth.positions
    rng = np.random.default_rng(4)
    folded = rest.copy()
    top = rest[:, 1] > 0.5 * rest[:, 1].max()
    folded[top, 1] = rest[:, 1].max() - rest[top, 1]  # mirrored onto the bottom half
    folded[top, 0] += shift * spacing
    folded[top, 2] = 0.6 * thickness
    folded += rng.normal(scale=0.1 * thickness, size=folded.shape)
    state = wc.State(np.tile(folded, (worlds, 1)), "cpu")

    def record(kernel, dim, inputs, outputs, device):
        def launch():
            wp.launch(kernel, dim, inputs, outputs, device=device)

        launch.launch_name = kernel.key
        return launch

    for call in contacts.record(state, state, sim.control, 1e-3, record):
        if call.launch_name == "apply_self_contact":
            break
        call()
    counts = contacts.count.numpy().reshape(worlds, -1)
    expected = np.zeros(len(folded))
    borderline = np.zeros(len(folded), dtype=bool)
    points = folded.astype(np.float32).astype(np.float64)
    inv_mass = sim.control.inv_mass.numpy()[:len(folded)]
    tris = triangles(cloth.faces)
    for p in range(len(points)):
        for q in range(len(points)):  # particle pairs: each free particle counts its own
            distance = np.linalg.norm(points[p] - points[q])
            if q == p or inv_mass[p] == 0 or np.linalg.norm(rest[p] - rest[q]) < contacts.exclusion:
                continue
            if abs(distance - thickness) < 1e-5:
                borderline[p] = True
            elif distance < thickness:
                expected[p] += 1
        for tri in tris:
            if p in tri or np.linalg.norm(rest[tri] - rest[p], axis=1).min() < contacts.exclusion:
                continue
            distance = _point_triangle_distance(points[p], *points[tri])
            if abs(distance - thickness) < 1e-5:
                borderline[[p, *tri]] = True
            elif distance < thickness:
                expected[[p, *tri]] += 1
    assert expected.sum() > 100 and expected[75] > 0  # the layers touch, the pinned particle too
    for world in range(worlds):
        np.testing.assert_array_equal(counts[world][~borderline], expected[~borderline])


def sim_contacts_built(scene):
    contacts = wc.Simulator(scene, device="cpu").contacts
    return contacts.grid, contacts.bvh


def _cuda_devices():
    import warp as wp

    return list(wp.get_cuda_devices()) if wp.is_cuda_available() else []


@pytest.mark.cuda
@pytest.mark.parametrize("search", ["grid", "bvh"])
def test_cuda_fold_keeps_its_layers_apart(search):
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    cloth = wc.Cloth.grid(nx=10, ny=5, spacing=0.08, plane="xy", material=wc.materials.SEED_TABLE_I, name="towel")
    task = wc.tasks.Fold(cloth, speed=0.4)
    sim = wc.Simulator(task.scene, dt=1.0e-3, device=devices[0], self_collision=True,
                       self_collision_triangle_search=search)
    sim.set_positions(task.start_positions)
    result = sim.run(task.duration, fps=30, keep_frames=True)
    thickness = cloth.material.thickness
    assert top_below_bottom(task, result.positions[-1].astype(np.float64), 0.5 * thickness) == []


def _sampled_reach(points, tris, steps=60):
    """Brute force: the largest distance from a sampled point of a triangle to its nearest corner."""
    u, v = np.meshgrid(np.linspace(0, 1, steps + 1), np.linspace(0, 1, steps + 1))
    keep = u + v <= 1.0
    weights = np.stack([1.0 - u[keep] - v[keep], u[keep], v[keep]], axis=1)  # (s, 3)
    corners = points[tris]  # (t, 3, 3)
    samples = np.einsum("sk,tkd->tsd", weights, corners)
    to_corners = np.linalg.norm(samples[:, :, None, :] - corners[:, None, :, :], axis=3)
    return to_corners.min(axis=2).max()


@pytest.mark.parametrize("acute", [False, True])
def test_triangle_reach_bounds_every_point_of_a_triangle_with_few_threads(acute):
    from warp_cloth.kernels import triangle_contact

    rng = np.random.default_rng(5)
    if acute:  # jittered equilateral triangles: the reach is their circumradius, nearly met by samples
        base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8660254, 0.0]])
        points = base[None] * rng.uniform(0.5, 2.0, size=(19, 1, 1)) + rng.normal(scale=0.05, size=(19, 3, 3))
        points = points.reshape(-1, 3)
        tris = np.arange(len(points), dtype=np.int32).reshape(-1, 3)
    else:
        points = rng.normal(size=(40, 3))
        tris = rng.integers(0, 40, size=(57, 3)).astype(np.int32)
    x = wp.array(points, dtype=wp.vec3, device="cpu")
    reach = wp.zeros(1, dtype=float, device="cpu")
    gate = wp.ones(1, dtype=int, device="cpu")
    wp.launch(triangle_contact.triangle_reach, 7, [wp.array(tris, dtype=wp.vec3i, device="cpu"), x, 7, gate], [reach],
              device="cpu")
    reached = reach.numpy()[0]
    sampled = _sampled_reach(points, tris)
    edges = points[tris] - points[np.roll(tris, 1, axis=1)]
    assert sampled <= reached <= np.linalg.norm(edges, axis=2).max() / np.sqrt(3.0) * 1.0002
    assert collision.corner_reach(points, tris) == pytest.approx(reached / 1.0001, rel=1e-5)
    if acute:
        assert reached == pytest.approx(sampled, rel=0.02)


def test_owner_reach_bounds_every_point_of_a_triangle_from_its_owner():
    # The lists' build finds a triangle through its owner, within the owner reach: every point of the
    # triangle must lie that close to its owner. On a lattice the owner is the right angle (reach: the spacing).
    from warp_cloth.kernels import neighbours

    rng = np.random.default_rng(6)
    points = rng.normal(size=(40, 3))
    tris = rng.integers(0, 40, size=(57, 3)).astype(np.int32)
    owner, owner_reach = collision.triangle_owners(points, tris)
    assert all(o in tri for o, tri in zip(owner, tris, strict=True))
    reach = wp.zeros(1, dtype=float, device="cpu")
    wp.launch(neighbours.owner_reach, 7, [wp.array(tris, dtype=wp.vec3i, device="cpu"),
                                          wp.array(owner, dtype=int, device="cpu"),
                                          wp.array(points, dtype=wp.vec3, device="cpu"), 7,
                                          wp.ones(1, dtype=int, device="cpu")], [reach], device="cpu")
    u, v = np.meshgrid(np.linspace(0, 1, 31), np.linspace(0, 1, 31))
    keep = u + v <= 1.0
    weights = np.stack([1.0 - u[keep] - v[keep], u[keep], v[keep]], axis=1)
    samples = np.einsum("sk,tkd->tsd", weights, points[tris])
    from_owner = np.linalg.norm(samples - points[owner][:, None, :], axis=2).max()
    assert from_owner <= reach.numpy()[0] <= from_owner * 1.0002  # met at a corner
    assert owner_reach == pytest.approx(from_owner, rel=1e-6)
    lattice = wc.Cloth.grid(nx=4, ny=3, spacing=0.02, plane="xy")
    assert collision.triangle_owners(lattice.positions, triangles(lattice.faces))[1] == pytest.approx(0.02, rel=1e-5)


def test_the_triangle_search_is_chosen_by_device_and_size_and_checked():
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.02, plane="xy")
    sim = wc.Simulator(wc.Scene(cloth), device="cpu", self_collision=True, self_collision_triangles=True)
    assert sim.contacts.triangle_search == "grid"  # "auto" on the CPU
    with pytest.raises(wc.ConfigurationError, match="self_collision_triangle_search"):
        wc.Simulator(wc.Scene(cloth), device="cpu", self_collision=True, self_collision_triangle_search="octree")


@wp.kernel
def _friction_changes(v: wp.array(dtype=wp.vec3), n: wp.array(dtype=wp.vec3), depth: wp.array(dtype=float),
                      dt: float, friction: float, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = self_contact.friction_change(v[i], n[i], depth[i], dt, friction)


def test_the_layers_friction_is_coulombs_whether_a_contact_sticks_or_slides():
    # Random relative velocities and depths: the approach removed, the tangential velocity cut by at most
    # friction x the normal speed (the larger of the approach and depth / dt), whole where that bound is larger.
    rng = np.random.default_rng(3)
    m, dt, friction = 400, 1e-3, 0.3
    v = rng.normal(scale=0.02, size=(m, 3))
    v[:40] = rng.normal(scale=1e-6, size=(40, 3))  # nearly at rest: sticks
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    depth = rng.uniform(0.0, 5e-5, size=m)
    out = wp.zeros(m, dtype=wp.vec3, device="cpu")
    wp.launch(_friction_changes, m, [wp.array(v, dtype=wp.vec3, device="cpu"), wp.array(n, dtype=wp.vec3, device="cpu"),
                                     wp.array(depth, dtype=float, device="cpu"), dt, friction], [out], device="cpu")
    normal_speed = np.sum(v * n, axis=1)
    tangential = v - normal_speed[:, None] * n
    speed = np.linalg.norm(tangential, axis=1)
    bound = friction * np.maximum(-normal_speed, depth / dt)
    expected = -np.minimum(normal_speed, 0.0)[:, None] * n - tangential * (np.minimum(bound, speed) / speed)[:, None]
    sticks = bound >= speed
    assert 40 <= sticks.sum() <= m - 100  # both cases met
    np.testing.assert_allclose(out.numpy(), expected, rtol=0, atol=1e-6 * np.abs(v).max())
