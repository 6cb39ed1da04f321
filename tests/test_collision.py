"""Self-collision and colliders: hashed pairs against brute force, no layer or obstacle crossed, friction angles."""

import dataclasses

import numpy as np
import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import colliders, collision
from warp_cloth.meshes import triangles
from warp_cloth.model import rotation_vector

FREE_AIR = dataclasses.replace(wc.materials.SEED_TABLE_I, air_damping=0.0)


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


def test_cloth_drapes_over_a_sphere_without_entering_it():
    sphere = colliders.Sphere(center=(0.0, 0.0, 0.3), radius=0.1, friction=0.5)
    cloth = wc.Cloth.grid(nx=15, ny=15, spacing=0.025, origin=(-0.175, -0.175, 0.45), plane="xy")
    scene = wc.Scene(cloth, ground=True, colliders=[sphere])
    sim = wc.Simulator(scene, dt=1.0e-3, device="cpu")
    result = sim.run(1.2, fps=30, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for frame in result.positions:
        assert sphere.signed_distance(frame).min() >= radius - 1e-4
    x = result.positions[-1]
    centre = 7 * 15 + 7
    assert abs(x[centre, 2] - (0.4 + radius)) < 2e-3  # the middle rests on the top of the sphere
    assert x[:, 2].min() < 0.3  # and the rest hangs down around it


def test_cloth_hangs_over_the_table_edge_and_stays_out_of_the_box():
    table = colliders.Box(center=(0.0, 0.0, 0.35), half_extents=(0.3, 0.3, 0.35), friction=0.6)
    assert table.top == pytest.approx(0.7)
    cloth = wc.Cloth.grid(nx=12, ny=6, spacing=0.03, origin=(0.15, -0.075, 0.72), plane="xy")
    scene = wc.Scene(cloth, table=table)
    assert scene.colliders == [table]
    sim = wc.Simulator(scene, dt=1.0e-3, device="cpu")
    result = sim.run(1.5, fps=30, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for frame in result.positions:
        assert table.signed_distance(frame).min() >= radius - 1e-4
    x = result.positions[-1]
    on_table = x[:, 0] < 0.28
    assert np.abs(x[on_table, 2] - (0.7 + radius)).max() < 2e-3
    assert x[:, 2].min() < 0.6  # the part past the edge hangs down


@pytest.mark.parametrize(("slope_degrees", "slides"), [(20.0, False), (35.0, True)])
def test_cloth_on_a_tilted_box_slides_only_past_the_friction_angle(slope_degrees, slides):
    mu = 0.5  # friction angle atan(0.5) = 26.6 degrees
    theta = np.deg2rad(slope_degrees)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(theta), -np.sin(theta)], [0.0, np.sin(theta), np.cos(theta)]])
    box = colliders.Box(center=(0.0, 0.0, 0.0), half_extents=(0.3, 0.6, 0.05), rotation=rotation, friction=mu)
    cloth = wc.Cloth.grid(nx=5, ny=5, spacing=0.02, origin=(-0.04, -0.04, 0.0), plane="xy", material=FREE_AIR)
    radius = 0.5 * FREE_AIR.thickness
    on_slope = (cloth.positions + [0.0, 0.0, 0.05 + radius]) @ rotation.T
    downhill = rotation @ np.array([0.0, -1.0, 0.0])
    scene = wc.Scene(cloth, colliders=[box])
    sim = wc.Simulator(scene, dt=1.0e-3, device="cpu")
    sim.set_positions(on_slope)
    duration = 0.5
    sim.run(duration, fps=30)
    travelled = float((sim.positions() - on_slope).mean(axis=0) @ downhill)
    if slides:
        expected = 0.5 * 9.81 * (np.sin(theta) - mu * np.cos(theta)) * duration**2
        assert travelled == pytest.approx(expected, rel=0.1)
    else:
        assert abs(travelled) < 1e-3
    assert box.signed_distance(sim.positions()).min() >= radius - 1e-4


def test_a_moving_capsule_pushes_a_hanging_cloth_without_entering_it():
    # A bar sweeping through a cloth pinned along its top edge, at 0.3 m/s along +y.
    def sweep(t):
        pose = np.eye(4)
        pose[1, 3] = -0.1 + 0.3 * t
        return pose

    bar = colliders.Capsule((-0.3, 0.0, 0.85), (0.3, 0.0, 0.85), radius=0.02, trajectory=sweep, friction=0.2)
    cloth = wc.Cloth.grid(nx=9, ny=7, spacing=0.03, origin=(-0.12, 0.0, 1.0), plane="xz")
    scene = wc.Scene(cloth, colliders=[bar])
    scene.pin(range(9))
    sim = wc.Simulator(scene, dt=1.0e-3, device="cpu")
    fps = 30
    result = sim.run(0.6, fps=fps, keep_frames=True)
    radius = 0.5 * cloth.material.thickness
    for k, frame in enumerate(result.positions):
        assert bar.signed_distance(frame, k / fps).min() >= radius - 2e-4
    assert result.positions[-1][:, 1].max() > 0.05  # it was pushed along


def test_cloth_drapes_over_a_triangle_mesh():
    import trimesh

    ball = colliders.Mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.1), pose=np.eye(4), friction=0.5)
    cloth = wc.Cloth.grid(nx=10, ny=10, spacing=0.03, origin=(-0.135, -0.135, 0.15), plane="xy")
    sim = wc.Simulator(wc.Scene(cloth, colliders=[ball], ground=True, ground_height=-0.1), dt=1.0e-3, device="cpu")
    sim.run(0.8, fps=30)
    x = sim.positions()
    # The faceted sphere's flat faces lie inside the true sphere: test against the mesh itself.
    assert ball.signed_distance(x).min() >= 0.0
    assert x[:, 2].max() < 0.11  # it came down onto the ball...
    assert x[:, 2].max() > 0.09  # ...and rests on it


def test_robot_link_capsules_follow_the_arm():
    cloth = wc.garments.towel(0.4, 0.3, 0.05)
    task = wc.tasks.Hang(cloth, height=0.3)
    gripper = task.scene.grippers[0]
    links = colliders.robot_links(gripper, radius=0.04)
    assert len(links) >= 3
    for t in (0.0, 0.4):
        frames = gripper.arm.frames(gripper.trajectory.q(t))
        origins = [f[:3, 3] for f in frames]
        for link in links:
            pose = link.pose_at(t)
            ends = pose[:3, 3] + np.outer([-1.0, 1.0], pose[:3, 2] * link.half_length)
            assert min(np.linalg.norm(origins - ends[0], axis=1)) < 1e-9
            assert min(np.linalg.norm(origins - ends[1], axis=1)) < 1e-9


def test_rotation_vector_of_a_known_turn():
    angle = 0.3
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotation_vector(rotation), [0.0, 0.0, angle], atol=1e-12)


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
    assert particles_only == [*bare, "hash_grid_build", "self_contact_particles", "apply_self_contact"]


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
def test_self_contacts_equal_brute_force_on_a_folded_sheet(search):
    # A 10 x 8 sheet folded over itself, the top layer 0.6 thickness above the bottom one, jittered;
    # one pinned particle still pushes the triangles it meets.
    thickness = 0.01
    cloth = wc.Cloth.grid(nx=10, ny=8, spacing=0.03, plane="xy",
                          material=dataclasses.replace(wc.materials.SEED_TABLE_I, thickness=thickness))
    sim = wc.Simulator(wc.Scene(cloth).pin([75]), device="cpu", self_collision=True,
                       self_collision_triangles=True, self_collision_triangle_search=search)
    contacts = sim.contacts
    assert contacts.triangle_search == search
    rest = cloth.positions
    rng = np.random.default_rng(4)
    folded = rest.copy()
    top = rest[:, 1] > 0.5 * rest[:, 1].max()
    folded[top, 1] = rest[:, 1].max() - rest[top, 1]  # mirrored onto the bottom half
    folded[top, 2] = 0.6 * thickness
    folded += rng.normal(scale=0.1 * thickness, size=folded.shape)
    state = wc.State(folded, "cpu")

    def record(kernel, dim, inputs, outputs, device):
        def launch():
            wp.launch(kernel, dim, inputs, outputs, device=device)

        launch.launch_name = kernel.key
        return launch

    for call in contacts.record(state, state, sim.control, 1e-3, record):
        if call.launch_name == "apply_self_contact":
            break
        call()
    counts = contacts.contact.count.numpy()
    expected = np.zeros(len(folded))
    borderline = np.zeros(len(folded), dtype=bool)
    points = state.x.numpy().astype(np.float64)
    inv_mass = sim.control.inv_mass.numpy()
    tris = contacts.contact.triangles.numpy()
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
    np.testing.assert_array_equal(counts[~borderline], expected[~borderline])


def sim_contacts_built(scene):
    contacts = wc.Simulator(scene, device="cpu").contacts
    return contacts.grid, contacts.bvh


@pytest.mark.parametrize(("make", "message"), [
    (lambda: colliders.Sphere((0, 0, 0), -1.0), "radius"),
    (lambda: colliders.Box((0, 0, 0), (0.1, 0.0, 0.1)), "half_extents"),
    (lambda: colliders.Box((0, 0, 0), (0.1, 0.1, 0.1), rotation=np.ones((3, 3))), "rotation"),
    (lambda: colliders.Capsule((0, 0, 0), (0, 0, 0), 0.1), "same point"),
    (lambda: colliders.Sphere((0, 0, 0), 0.1, friction=0.5, static_friction=0.2), "static_friction"),
    (lambda: colliders.Sphere((0, 0, 0), 0.1, trajectory=lambda t: np.eye(3)), "4x4"),
    (lambda: colliders.Mesh("/no/such/file.obj"), "does not exist"),
    (lambda: wc.Scene(wc.Cloth.grid(nx=2, ny=2, spacing=0.1)).add_collider("table"), "add_collider"),
    (lambda: wc.Simulator(wc.Scene(wc.Cloth.grid(nx=2, ny=2, spacing=0.1)), device="cpu", self_collision=True,
                          collision_thickness=-1.0), "collision_thickness"),
])
def test_bad_collision_input_is_refused_clearly(make, message):
    with pytest.raises(wc.ConfigurationError, match=message):
        make()


def test_a_scene_file_describes_colliders_and_self_collision(tmp_path):
    from warp_cloth.scenefile import load_scene_file

    drape = load_scene_file("drape")
    assert [c.name for c in drape.scene.colliders] == ["table", "ball"]
    assert drape.solver["self_collision"] is True
    assert load_scene_file("fold").solver["self_collision"] is True
    path = tmp_path / "bad.toml"
    path.write_text("[cloth]\nkind = 'towel'\n[[colliders]]\nkind = 'cone'\n")
    with pytest.raises(wc.ConfigurationError, match="kind must be one of"):
        load_scene_file(path)
    path.write_text("[cloth]\nkind = 'towel'\n[[colliders]]\nkind = 'sphere'\ncenter = [0, 0, 0]\nradius = 1\n"
                    "size = 2\n")
    with pytest.raises(wc.ConfigurationError, match=r"unknown key\(s\) \['size'\]"):
        load_scene_file(path)


def test_a_task_on_a_box_table_lifts_the_towel_off_it():
    towel = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)
    task = wc.tasks.Hang(towel, height=0.5, table="box")
    table = task.scene.table
    assert isinstance(table, colliders.Box) and not task.scene.ground
    assert table.top == pytest.approx(task.table_height)
    result = task.run(device="cpu", dt=1e-3)
    assert result.metrics["cleared_table"] is True
    with pytest.raises(wc.ConfigurationError, match="table must be"):
        wc.tasks.Hang(towel, table="desk")


def test_usd_holds_the_colliders_and_a_moving_ones_poses(tmp_path):
    from pxr import Usd, UsdGeom

    def rise(t):
        pose = np.eye(4)
        pose[2, 3] = 0.1 * t
        return pose

    cloth = wc.Cloth.grid(nx=3, ny=3, spacing=0.05, origin=(0, 0, 0.5), plane="xy")
    box = colliders.Box((0.0, 0.0, 0.2), (0.2, 0.1, 0.05), name="table")
    ball = colliders.Sphere((0.0, 0.0, 0.0), 0.05, trajectory=rise, name="ball")
    sim = wc.Simulator(wc.Scene(cloth, table=box, colliders=[ball]), device="cpu")
    path = tmp_path / "scene.usda"
    sim.run(0.2, fps=10, usd=path)
    stage = Usd.Stage.Open(str(path))
    cube = UsdGeom.Cube(stage.GetPrimAtPath("/World/colliders/table"))
    matrix = np.asarray(cube.ComputeLocalToWorldTransform(0)).T
    np.testing.assert_allclose(np.diag(matrix)[:3], [0.2, 0.1, 0.05])  # unit cube scaled to the half extents
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath("/World/colliders/ball"))
    assert sphere.GetRadiusAttr().Get() == pytest.approx(0.05)
    heights = [np.asarray(sphere.ComputeLocalToWorldTransform(k)).T[2, 3] for k in range(3)]
    np.testing.assert_allclose(heights, [0.0, 0.01, 0.02], atol=1e-9)


def _cuda_devices():
    import warp as wp

    return list(wp.get_cuda_devices()) if wp.is_cuda_available() else []


def _drape_scene():
    cloth = wc.Cloth.grid(nx=12, ny=12, spacing=0.02, origin=(-0.11, -0.11, 0.3), plane="xy")
    moving = colliders.Capsule((-0.3, 0.0, 0.0), (0.3, 0.0, 0.0), 0.02, name="bar",
                               trajectory=lambda t: np.array([[1, 0, 0, 0], [0, 1, 0, 0.05 * t], [0, 0, 1, 0.1],
                                                              [0, 0, 0, 1.0]]))
    return wc.Scene(cloth, ground=True, colliders=[colliders.Sphere((0.0, 0.0, 0.15), 0.06), moving])


@pytest.mark.cuda
def test_cuda_collisions_match_the_cpu_and_graphs_match_plain_launches():
    devices = _cuda_devices()
    assert devices, "no CUDA device: run the cuda tests on a GPU machine"
    scene = _drape_scene()
    final = {}
    for device, graph in (("cpu", False), (devices[0], True), (devices[0], False)):
        sim = wc.Simulator(scene, dt=1e-3, device=device, self_collision=True, cuda_graph=graph)
        result = sim.run(0.5, fps=30, keep_frames=True)
        for k, frame in enumerate(result.positions):
            for collider in scene.colliders:
                assert collider.signed_distance(frame, k / 30).min() >= 0.5 * scene.cloth.material.thickness - 2e-4
        final[(str(device), graph)] = sim.positions()
    cpu = final[("cpu", False)]
    for key, x in final.items():
        # Contact sums are atomic on the GPU (their order varies), so agreement is to a tolerance.
        np.testing.assert_allclose(x, cpu, atol=2e-3, err_msg=str(key))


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


@pytest.mark.parametrize("integrator", ["symplectic_euler", "explicit_euler", "rk4", "implicit_euler", "xpbd"])
def test_every_integrator_keeps_contacts(integrator):
    sphere = colliders.Sphere(center=(0.0, 0.0, 0.3), radius=0.06)
    cloth = wc.Cloth.grid(nx=8, ny=8, spacing=0.025, origin=(-0.0875, -0.0875, 0.38), plane="xy")
    scene = wc.Scene(cloth, ground=True, colliders=[sphere]).pin([0])
    dt = 2e-4 if integrator == "explicit_euler" else 1e-3
    sim = wc.Simulator(scene, integrator=integrator, dt=dt, device="cpu", self_collision=True,
                       force=integrator == "explicit_euler")
    result = sim.run(0.4, fps=30, keep_frames=True)
    for frame in result.positions:
        assert np.all(np.isfinite(frame))
        assert sphere.signed_distance(frame).min() >= 0.5 * cloth.material.thickness - 1e-4
    assert np.array_equal(sim.positions()[0], cloth.positions[0])
    assert sim.positions()[:, 2].min() < 0.3  # it fell past the ball's centre around it


def test_a_task_can_make_its_arms_colliders():
    task = wc.tasks.Hang(TOWEL_FOR_ARMS, height=0.3, arm_colliders=True)
    links = [c for c in task.scene.colliders if isinstance(c, colliders.Capsule)]
    assert len(links) >= 3 and all(link.moving for link in links)
    sim = wc.Simulator(task.scene, device="cpu", dt=1e-3)
    sim.set_positions(task.start_positions)
    result = sim.run(0.5, fps=30, keep_frames=True)
    assert result.metrics["max_strain"] < 0.2
    assert sim.positions()[:, 2].max() > task.table_height + 0.2  # the arm did lift it
    for k, frame in enumerate(result.positions):
        for link in links:
            assert link.signed_distance(frame, k / 30).min() >= 0.5 * TOWEL_FOR_ARMS.material.thickness - 2e-4


TOWEL_FOR_ARMS = wc.garments.towel(0.3, 0.2, 0.05, material=wc.materials.SEED_TABLE_I)


def test_auto_steps_keep_contact_discrete_steps_within_half_a_thickness():
    cloth = wc.Cloth.grid(nx=6, ny=6, spacing=0.05, origin=(-0.125, -0.125, 0.5), plane="xy")
    ball = colliders.Sphere((0.0, 0.0, 0.3), 0.1)
    bare = wc.Simulator(wc.Scene(cloth), integrator="xpbd", dt="auto", device="cpu")
    with_ball = wc.Simulator(wc.Scene(cloth, colliders=[ball]), integrator="xpbd", dt="auto", device="cpu")
    assert bare.dt > 0.5 * cloth.material.thickness  # XPBD alone takes 10x the symplectic estimate
    assert with_ball.dt == pytest.approx(0.5 * cloth.material.thickness / 1.0)
    result = with_ball.run(1.0, keep_frames=True)
    assert all(ball.signed_distance(frame).min() >= 0.5 * cloth.material.thickness - 1e-4
               for frame in result.positions)


def test_triangle_reach_is_the_longest_edge_over_root_3_with_few_threads():
    from warp_cloth.kernels import collision as kernels

    rng = np.random.default_rng(5)
    points = rng.normal(size=(40, 3))
    tris = rng.integers(0, 40, size=(57, 3)).astype(np.int32)
    x = wp.array(points, dtype=wp.vec3, device="cpu")
    reach = wp.zeros(1, dtype=float, device="cpu")
    wp.launch(kernels.triangle_reach, 7, [x, wp.array(tris, dtype=wp.vec3i, device="cpu"), 7], [reach], device="cpu")
    edges = points[tris] - points[np.roll(tris, 1, axis=1)]
    expected = np.linalg.norm(edges, axis=2).max() / np.sqrt(3.0)
    assert expected <= reach.numpy()[0] <= expected * 1.0002


def test_the_triangle_search_is_chosen_by_device_and_size_and_checked():
    cloth = wc.Cloth.grid(nx=5, ny=4, spacing=0.02, plane="xy")
    sim = wc.Simulator(wc.Scene(cloth), device="cpu", self_collision=True, self_collision_triangles=True)
    assert sim.contacts.triangle_search == "grid"  # "auto" on the CPU
    with pytest.raises(wc.ConfigurationError, match="self_collision_triangle_search"):
        wc.Simulator(wc.Scene(cloth), device="cpu", self_collision=True, self_collision_triangle_search="octree")
