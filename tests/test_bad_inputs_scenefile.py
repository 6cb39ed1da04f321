"""Bad scene files, written by hand: each is refused with the library's own error naming the file's section and
key as written (never a raw Python error), and from the command line as one line with a non-zero exit."""

import pytest
import warp as wp

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.scenefile import load_scene_file

GRID = '[cloth]\nkind = "grid"\nnx = 4\nny = 3\nspacing = 0.1\n'
TOWEL = '[cloth]\nkind = "towel"\nwidth = 0.3\nheight = 0.2\nspacing = 0.1\n'
PAPER = '[cloth]\nkind = "grid"\nnx = 10\nny = 5\nspacing = 0.08\nmaterial = "seed_table_i"\nname = "towel"\n'
HANG = PAPER + '[task]\nkind = "hang"\narm_height = 0.4\n'
SPREAD = PAPER + '[task]\nkind = "spread"\n'
FOLD = PAPER + '[task]\nkind = "fold"\n'
MATERIAL = ("[cloth.material]\ndensity = 0.2\nk_structural = 1.0\nk_shear = 0.1\nk_bending = 0.01\n"
            "d_structural = 0.01\nd_shear = 0.001\nd_bending = 0.0001\n")
SPHERE = '[[colliders]]\nkind = "sphere"\ncenter = [0.0, 0.0, -0.5]\nradius = 0.1\n'


def grid(*lines):
    return GRID + "".join(f"{line}\n" for line in lines)


def cloth(kind, *lines):
    return f'[cloth]\nkind = "{kind}"\n' + "".join(f"{line}\n" for line in lines)


def collider(kind, *lines):
    return GRID + f'[[colliders]]\nkind = "{kind}"\n' + "".join(f"{line}\n" for line in lines)


def task(base, *lines):
    return base + "".join(f"{line}\n" for line in lines)


CASES = [
    # [cloth]: kind, sizes, types
    (cloth("grid").replace('kind = "grid"\n', "nx = 3\n"), "[cloth] needs a kind"),
    ('[cloth]\nkind = 3\n', "[cloth] kind must be one of"),
    (cloth("felt"), '[cloth] kind must be one of'),
    (cloth("Grid"), "[cloth] kind must be one of"),
    (grid().replace("nx = 4", 'nx = "4"'), '[cloth] nx must be an integer >= 2, got "4"'),
    (grid().replace("nx = 4", "nx = 2.5"), "[cloth] nx must be an integer"),
    (grid().replace("nx = 4", "nx = true"), "[cloth] nx must be an integer"),
    (grid().replace("nx = 4", "nx = 1"), "[cloth] nx must be >= 2"),
    (grid().replace("ny = 3", "ny = -4"), "[cloth] ny must be >= 2"),
    (grid().replace("nx = 4", "nx = [4]"), "[cloth] nx must be an integer"),
    (grid().replace("nx = 4", "nx = 4.0"), "[cloth] nx must be an integer"),
    (grid().replace("spacing = 0.1", 'spacing = "big"'), '[cloth] spacing must be a number > 0 [m], got "big"'),
    (grid().replace("spacing = 0.1", "spacing = 0"), "[cloth] spacing must be > 0"),
    (grid().replace("spacing = 0.1", "spacing = -0.1"), "[cloth] spacing must be > 0"),
    (grid().replace("spacing = 0.1", "spacing = [0.1]"), "[cloth] spacing must be a number > 0 [m] or two"),
    (grid().replace("spacing = 0.1", 'spacing = [0.1, "a"]'), "[cloth] spacing[1] must be a number"),
    (grid().replace("spacing = 0.1", "spacing = [0.1, 0.2, 0.3]"), "[cloth] spacing must be a number > 0"),
    (grid().replace("spacing = 0.1", "spacing = nan"), "[cloth] spacing must be finite"),
    (grid().replace("spacing = 0.1", "spacing = inf"), "[cloth] spacing must be finite"),
    (grid().replace("spacing = 0.1", "spacing = true"), "[cloth] spacing must be a number"),
    (grid().replace("spacing = 0.1", "spacing = {a = 1}"), "[cloth] spacing must be a number"),
    (grid('plane = "ab"'), "[cloth] plane must be one of 'xy', 'xz', 'yz'"),
    (grid("plane = 1"), "[cloth] plane must be one of"),
    (grid("origin = [0.0, 0.0]"), "[cloth] origin must be 3 numbers [m]"),
    (grid('origin = "up"'), '[cloth] origin must be 3 numbers [m], as [0.0, 0.0, 0.0], got "up"'),
    (grid('origin = [0.0, 0.0, "z"]'), '[cloth] origin[2] must be a number'),
    (grid("origin = [0.0, 0.0, nan]"), "[cloth] origin[2] must be finite"),
    (grid("origin = 1.0"), "[cloth] origin must be 3 numbers"),
    (grid("particle_mass = 0"), "[cloth] particle_mass must be > 0 [kg]"),
    (grid('particle_mass = "heavy"'), "[cloth] particle_mass must be a number > 0 [kg]"),
    (grid("particle_mass = -1.0"), "[cloth] particle_mass must be > 0"),
    (cloth("grid", "ny = 3", "spacing = 0.1"), "[cloth] kind = \"grid\" needs nx, ny and spacing"),
    (grid("name = 3"), "[cloth] name must be a string"),
    (grid('colour = "red"'), "unknown key(s) ['colour'] in [cloth (grid)]"),
    (cloth("towel", 'width = "wide"'), '[cloth] width must be a number > 0 [m], got "wide"'),
    (cloth("towel", "height = -1.0"), "[cloth] height must be > 0"),
    (cloth("towel", "spacing = 0"), "[cloth] spacing must be > 0"),
    (cloth("towel", "spacing = [0.1, 0.1]"), "[cloth] spacing must be a number > 0"),
    (cloth("towel", "nx = 3"), "unknown key(s) ['nx'] in [cloth (towel)]"),
    (cloth("shirt", "layers = 3"), "[cloth] layers must be in [1, 2], got 3"),
    (cloth("shirt", "layers = 0"), "[cloth] layers must be in [1, 2], got 0"),
    (cloth("shirt", 'layers = "two"'), '[cloth] layers must be an integer in [1, 2], got "two"'),
    (cloth("shirt", "layer_gap = -0.01"), "[cloth] layer_gap must be > 0"),
    (cloth("shirt", 'body_width = "x"'), "[cloth] body_width must be a number"),
    (cloth("shirt", "sleeve_length = 0"), "[cloth] sleeve_length must be > 0"),
    (cloth("shirt", "spacing = 0.05", "armhole = 5.0"), "[cloth]: shirt sizes do not fit"),
    (cloth("pants", "leg_width = [1]"), "[cloth] leg_width must be a number"),
    (cloth("pants", "waist_width = false"), "[cloth] waist_width must be a number"),
    (cloth("pants", "sleeve_length = 0.5"), "unknown key(s) ['sleeve_length'] in [cloth (pants)]"),
    (cloth("mesh"), '[cloth] kind = "mesh" needs a path'),
    (cloth("mesh", "path = 3"), "[cloth] path must be a string, got 3"),
    (cloth("mesh", 'path = "missing.obj"'), "[cloth] path: no mesh file"),
    (cloth("mesh", 'path = "x.obj"', 'quads = "yes"'), '[cloth] quads must be true or false, got "yes"'),
    ("cloth = 3\n", "[cloth] must be a table, got 3"),
    # [cloth] material
    (grid('material = "tweed"'), '[cloth] material "tweed" is not a preset'),
    (grid("material = 3"), "[cloth.material] must be a table, got 3"),
    (grid("material = [1, 2]"), "[cloth.material] must be a table"),
    (GRID + "[cloth.material]\ndensity = 0.2\n", "[cloth.material] lacks k_structural"),
    (GRID + MATERIAL.replace("density = 0.2\n", ""), "[cloth.material] lacks density"),
    (GRID + MATERIAL + 'colour = "red"\n', "unknown key(s) ['colour'] in [cloth.material]"),
    (GRID + MATERIAL.replace("density = 0.2", 'density = "heavy"'), '[cloth.material] density must be a number'),
    (GRID + MATERIAL.replace("density = 0.2", "density = 0"), "[cloth.material] density must be > 0"),
    (GRID + MATERIAL.replace("k_shear = 0.1", "k_shear = -1"), "[cloth.material] k_shear must be >= 0"),
    (GRID + MATERIAL + "thickness = 0\n", "[cloth.material] thickness must be > 0"),
    (GRID + MATERIAL + 'air_damping = "x"\n', "[cloth.material] air_damping must be a number"),
    (GRID + MATERIAL.replace("k_bending = 0.01", "k_bending = true"), "[cloth.material] k_bending must be a number"),
    (GRID + MATERIAL.replace("d_shear = 0.001", "d_shear = inf"), "[cloth.material] d_shear must be finite"),
    # [world]
    (grid("[world]", "gravity = [0.0, 0.0]"), "[world] gravity must be 3 numbers [m/s^2]"),
    (grid("[world]", 'gravity = "down"'), "[world] gravity must be 3 numbers"),
    (grid("[world]", "gravity = [0.0, 0.0, inf]"), "[world] gravity[2] must be finite"),
    (grid("[world]", 'ground = "no"'), '[world] ground must be true or false, got "no"'),
    (grid("[world]", "ground = 1"), "[world] ground must be true or false, got 1"),
    (grid("[world]", 'ground_height = "low"'), "[world] ground_height must be a number"),
    (grid("[world]", "ground_friction = -0.5"), "[world] ground_friction must be >= 0"),
    (grid("[world]", 'wind = [1.0, 2.0, "x"]'), "[world] wind[2] must be a number"),
    (grid("[world]", "wind = 3"), "[world] wind must be 3 numbers [m/s]"),
    (grid("[world]", 'pins = ["collar"]'), "[world] pins[0]: no point named 'collar'"),
    (grid("[world]", "pins = [99]"), "[world] pins[0] 99 is out of range: the cloth has 12 particles"),
    (grid("[world]", "pins = [-1]"), "[world] pins[0] -1 is out of range"),
    (grid("[world]", "pins = [1.7]"), "[world] pins[0] must be a particle index (an integer) or a point name"),
    (grid("[world]", "pins = [true]"), "[world] pins[0] must be a particle index"),
    (grid("[world]", "pins = 3"), "[world] pins must be a list of particle indices or point names"),
    (grid("[world]", 'pins = "bottom_left"'), "[world] pins must be a list"),
    (grid("[world]", "magnet = true"), "unknown key(s) ['magnet'] in [world]"),
    ("world = 3\n" + GRID, "[world] must be a table, got 3"),
    # [[colliders]]
    (collider("sphere", "center = [0.0, 0.0, 0.0]"), "[[colliders]] 1: a sphere needs radius"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", 'radius = "big"'),
     '[[colliders]] 1: radius must be a number > 0 [m], got "big"'),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0"), "[[colliders]] 1: radius must be > 0 [m]"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = -1.0"), "[[colliders]] 1: radius must be > 0"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = [0.1]"), "[[colliders]] 1: radius must be a number"),
    (collider("sphere", "radius = 0.1"), "[[colliders]] 1: a sphere needs center"),
    (collider("sphere", "center = [0.0, 0.0]", "radius = 0.1"), "[[colliders]] 1: center must be 3 numbers"),
    (collider("sphere", 'center = "here"', "radius = 0.1"), "[[colliders]] 1: center must be 3 numbers"),
    (collider("box", "center = [0.0, 0.0, 0.0]"), "[[colliders]] 1: a box needs half_extents"),
    (collider("box", "center = [0.0, 0.0, 0.0]", "half_extents = [0.1, 0.0, 0.1]"),
     "[[colliders]] 1: half_extents[1] must be > 0"),
    (collider("box", "center = [0.0, 0.0, 0.0]", "half_extents = 0.3"),
     "[[colliders]] 1: half_extents must be 3 numbers > 0 [m]"),
    (collider("box", "center = [0.0, 0.0, 0.0]", "half_extents = [0.1, 0.1, 0.1]", 'rotation = "tilted"'),
     '[[colliders]] 1: rotation must be a quaternion [x, y, z, w] or a 3x3 matrix'),
    (collider("box", "center = [0.0, 0.0, 0.0]", "half_extents = [0.1, 0.1, 0.1]", "rotation = [1.0, 2.0]"),
     "[[colliders]] 1: rotation must be a quaternion"),
    (collider("box", "center = [0.0, 0.0, 0.0]", "half_extents = [0.1, 0.1, 0.1]", 'rotation = [[1.0, 0.0, 0.0], '
              '[0.0, 1.0, 0.0], [0.0, 0.0, "one"]]'), '[[colliders]] 1: rotation[2][2] must be a number, got "one"'),
    (collider("capsule", "p0 = [0.0, 0.0, 0.0]", "radius = 0.1"), "[[colliders]] 1: a capsule needs p1"),
    (collider("capsule", "p0 = [0.0, 0.0, 0.0]", "p1 = [1.0, 0.0, 0.0]", 'radius = "thin"'),
     "[[colliders]] 1: radius must be a number > 0"),
    (collider("capsule", "p0 = [0.0, 0.0, 0.0]", "p1 = [1.0, 0.0]", "radius = 0.1"),
     "[[colliders]] 1: p1 must be 3 numbers"),
    (collider("mesh"), "[[colliders]] 1: a mesh needs path"),
    (collider("mesh", 'path = "missing.obj"'), "[[colliders]] 1: path: no mesh file"),
    (collider("mesh", "path = 7"), "[[colliders]] 1: path must be a string"),
    (collider("cone", "radius = 0.1"), "[[colliders]] 1 kind must be one of box, capsule, mesh, sphere"),
    (GRID + "[[colliders]]\nradius = 0.1\n", "[[colliders]] 1 needs a kind"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", "friction = -1.0"),
     "[[colliders]] 1: friction must be >= 0"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", 'friction = "rough"'),
     "[[colliders]] 1: friction must be a number"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", "friction = 0.5", "static_friction = 0.1"),
     "[[colliders]] 1: static_friction (0.1) must be >= friction"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", "name = 5"),
     "[[colliders]] 1: name must be a string"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", 'colour = "red"'),
     "[[colliders]] 1: unknown key(s) ['colour'] for a sphere"),
    (collider("sphere", "center = [0.0, 0.0, 0.0]", "radius = 0.1", "half_extents = [1.0, 1.0, 1.0]"),
     "[[colliders]] 1: unknown key(s) ['half_extents'] for a sphere"),
    ("colliders = 3\n" + GRID, "colliders must be an array of tables"),
    ("colliders = [1]\n" + GRID, "[[colliders]] 1 must be a table, got 1"),
    (GRID + SPHERE + SPHERE.replace("radius = 0.1", 'radius = "big"'),
     '[[colliders]] 2: radius must be a number > 0 [m], got "big"'),
    # [task]
    (PAPER + "[task]\nheight = 1.0\n", "[task] needs a kind"),
    (PAPER + '[task]\nkind = "fly"\n', "[task] kind must be one of fold, hang, spread"),
    (task(HANG, 'grasp = "elbow"'), "[task] grasp: no point named 'elbow' on cloth 'towel'"),
    (task(HANG, "grasp = 999"), "[task] grasp 999 is out of range: the cloth has 50 particles (0..49)"),
    (task(HANG, "grasp = -2"), "[task] grasp -2 is out of range"),
    (task(HANG, "grasp = 1.5"), "[task] grasp must be a particle index (an integer) or a point name, got 1.5"),
    (task(HANG, "grasp = true"), "[task] grasp must be a particle index"),
    (task(HANG, "grasp = [0, 1]"), "[task] grasp must be a particle index"),
    (task(HANG, 'height = "high"'), "[task] height must be a number [m]"),
    (task(HANG, "speed = 0"), "[task] speed must be > 0 [m/s]"),
    (task(HANG, "speed = -1.0"), "[task] speed must be > 0"),
    (task(HANG, 'speed = "fast"'), '[task] speed must be a number > 0 [m/s], got "fast"'),
    (task(HANG, "hold = -1.0"), "[task] hold must be >= 0 [s]"),
    (task(HANG, 'table = "round"'), "[task] table must be one of 'plane', 'box'"),
    (task(HANG, "table = 1"), "[task] table must be one of"),
    (task(HANG, 'arm_colliders = "yes"'), "[task] arm_colliders must be true or false"),
    (task(HANG.replace("arm_height = 0.4\n", ""), "bases = [[0.0, 0.0]]"), "[task] bases[0]: an arm base must be"),
    (task(HANG.replace("arm_height = 0.4\n", ""), 'bases = "here"'), "[task] bases must be a list of arm base poses"),
    (task(HANG.replace("arm_height = 0.4\n", ""), 'bases = [[0.0, 0.0, 0.0, "yaw"]]'),
     "[task] bases[0][3] must be a number"),
    (task(HANG.replace("arm_height = 0.4\n", ""), "bases = []"), "[task] bases must be a list of arm base poses"),
    (task(HANG, 'table_height = "tall"'), "[task] table_height must be a number"),
    (task(HANG.replace("arm_height = 0.4\n", ""), "arm_height = [1.0]"), "[task] arm_height must be a number"),
    (task(HANG, "lift = 1.0"), "unknown key(s) ['lift'] in [task (hang)]"),
    (task(HANG, "grasps = [0, 1]"), "unknown key(s) ['grasps'] in [task (hang)]"),
    (HANG + "[world]\nground = true\n", "a [task] lays the cloth on its own table; leave out [world]"),
    ("task = 3\n" + PAPER, "[task] must be a table, got 3"),
    (task(SPREAD, 'grasps = ["bottom_left"]'), "[task] grasps must be a list of 2 particle indices or point names"),
    (task(SPREAD, 'grasps = ["bottom_left", "bottom_left"]'), "[task] grasps"),
    (task(SPREAD, 'grasps = ["bottom_left", "sleeve"]'), "[task] grasps[1]: no point named 'sleeve'"),
    (task(SPREAD, "slack = 0"), "[task] slack must be in (0, 1]"),
    (task(SPREAD, "slack = 2.0"), "[task] slack must be in (0, 1]"),
    (task(SPREAD, "span = -1.0"), "[task] span must be > 0 [m]"),
    (task(SPREAD, 'span = "wide"'), "[task] span must be a number"),
    (task(FOLD, 'targets = ["top_left"]'), "[task] targets must give one target per grasp (2)"),
    (task(FOLD, 'grasps = "bottom_left"'), "[task] grasps must be a list"),
    (task(FOLD, 'targets = ["nowhere", "top_right"]'), "[task] targets[0]: no point named 'nowhere'"),
    (task(FOLD, "targets = [1.5, 2]"), "[task] targets[0] must be a particle index"),
    (task(FOLD, "span = 1.0"), "unknown key(s) ['span'] in [task (fold)]"),
    # [run]
    (grid("[run]", "duration = 0"), "[run] duration must be > 0 [s]"),
    (grid("[run]", 'duration = "long"'), '[run] duration must be a number > 0 [s], got "long"'),
    (grid("[run]", "fps = -30.0"), "[run] fps must be > 0 [1/s]"),
    (grid("[run]", "fps = [30]"), "[run] fps must be a number"),
    (grid("[run]", "fps = true"), "[run] fps must be a number"),
    (grid("[run]", "speed = 1.0"), "unknown key(s) ['speed'] in [run]"),
    ("run = 3\n" + GRID, "[run] must be a table, got 3"),
    # [solver]
    (grid("[solver]", 'dt = "fast"'), "[solver] dt must be a number > 0 [s], or 'auto'"),
    (grid("[solver]", "dt = -1.0"), "[solver] dt must be > 0"),
    (grid("[solver]", 'integrator = "verlet"'), "[solver] integrator must be one of"),
    (grid("[solver]", 'self_collision = "off"'), "[solver] self_collision must be true or false"),
    (grid("[solver]", "strain_limit = -1.0"), "[solver] strain_limit must be > 0"),
    (grid("[solver]", "friction = 0.5"), "did you mean 'self_contact.friction'"),
    ("solver = 3\n" + GRID, "[solver] must be a table, got 3"),
    # the file as a whole
    (GRID + "[physics]\n", "unknown key(s) ['physics'] in [top level]"),
    ("[world]\nground = true\n", "no [cloth] section"),
    ("[cloth\nkind = 'towel'\n", "is not valid TOML"),
]


@pytest.fixture(scope="module", autouse=True)
def _warp_ready():
    wp.init()  # Warp's own start-up notes are printed now, not inside a test's captured stderr


@pytest.mark.parametrize(("text", "message"), CASES, ids=[f"case{k}" for k in range(len(CASES))])
def test_a_bad_scene_file_names_its_section_and_key(tmp_path, capsys, text, message):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(wc.ConfigurationError) as info:
        load_scene_file(path)
    text = str(info.value)
    assert text.startswith(f"scene file {path}: ") or text.startswith(f"scene file {path} ")
    assert message in text and "\n" not in text
    code = cli.main(["run", str(path), "--no-progress", "--device", "cpu", "--out", str(tmp_path / "x.usd")])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("warp-cloth: error: scene file ") and message in err


def test_there_are_enough_hand_written_cases():
    assert len(CASES) >= 150 and len({text for text, _ in CASES}) == len(CASES)


def test_a_search_over_a_scene_file_names_the_flag_not_the_key(tmp_path, capsys):
    path = tmp_path / "hang.toml"
    path.write_text(HANG)
    assert cli.main(["search", str(path), "--vary", "speed=0.3,fast", "--device", "cpu", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err == '--vary speed must be a number > 0 [m/s], got "fast"\n'.join(["warp-cloth: error: ", ""])
