"""Options, defined once: every field reaches its user from Python, a scene file and the CLI, and is refused alike.

Each field of every group in warp_cloth.options is set (a) as a Simulator keyword, as an option
object and as a group object, (b) in a scene file's [solver] table by flat and by dotted key, and
(c) on the command line by its flag and by ``--set group.field=value``; the value must arrive
where the library uses it (the solver, the contact passes, the step). Bad values of each kind
must raise the library's own ConfigurationError naming the option as the user wrote it.
"""

import dataclasses
import inspect
import math
import re

import pytest

import warp_cloth as wc
from warp_cloth import cli
from warp_cloth.options import FIELDS, GROUPS, SimOptions
from warp_cloth.scenefile import load_scene_file

CLOTH_TOML = ("[cloth]\nkind = 'grid'\nnx = 4\nny = 3\nspacing = 0.05\nmaterial = 'seed_table_i'\n"
              "[world]\npins = [0]\n")


def _scenes():
    """Two worlds (so that the grids of several worlds show) of CLOTH_TOML's pinned Table I grid."""
    scenes = []
    for _ in range(2):
        scene = wc.Scene(wc.Cloth.grid(nx=4, ny=3, spacing=0.05))
        scene.pin([0])
        scenes.append(scene)
    return scenes


CONTACT = {"self_contact.enabled": True}
# key -> (value to set, other options it needs, where the library reads it, what it must read)
PROBES = {
    "time.integrator": ("rk4", {}, lambda sim: sim.solver.integrator, "rk4"),
    "time.dt": (2.0e-4, {}, lambda sim: sim.dt, 2.0e-4),
    "time.dt_safety": (0.25, {"time.dt": "auto"}, lambda sim: sim.dt / sim.stability.dt, pytest.approx(0.25)),
    # dt = 1 s is far beyond this cloth's stable step: refused unless forced
    "time.force": (True, {"time.dt": 1.0}, lambda sim: sim.dt, 1.0),
    # the CPU captures no graph either way: the value must reach the options the run loop reads
    "time.cuda_graph": (False, {}, lambda sim: sim.options.time.cuda_graph, False),
    # a 12-particle cloth on the CPU: "auto" fuses its steps, False does not
    "time.fused": (False, {}, lambda sim: sim.solver.fused is not None, False),
    "springs.kernel": ("csr", {}, lambda sim: sim.solver.use_lattice, False),
    "springs.serial": (False, {}, lambda sim: sim.solver.serial, False),
    "springs.fast_math": (True, {}, lambda sim: sim.solver.fast_math, True),
    "strain_limiting.tau": (0.05, {}, lambda sim: sim.solver.strain_limit, 0.05),
    "strain_limiting.iterations": (3, {}, lambda sim: sim.solver.strain_limit_iterations, 3),
    "self_contact.enabled": (True, {}, lambda sim: sim.contacts.self_collision, True),
    "self_contact.thickness": (0.004, CONTACT, lambda sim: sim.contacts.thickness, 0.004),
    "self_contact.friction": (0.5, CONTACT, lambda sim: sim.contacts.friction, 0.5),
    # 5 cm spacing against a 2 mm thickness: "auto" turns triangles on, False keeps them off
    "self_contact.triangles": (False, CONTACT, lambda sim: sim.contacts.use_triangles, False),
    "self_contact.triangle_search": ("bvh", CONTACT, lambda sim: (sim.contacts.triangle_search,
                                                                   sim.contacts.bvh is not None), ("bvh", True)),
    "self_contact.iterations": (2, CONTACT, lambda sim: sim.contacts.iterations, 2),
    "implicit.cg_tolerance": (1e-3, {"time.integrator": "implicit_euler"}, lambda sim: sim.solver.cg_tolerance, 1e-3),
    "implicit.cg_max_iterations": (50, {"time.integrator": "implicit_euler"},
                                   lambda sim: sim.solver.cg_max_iterations, 50),
    "xpbd.iterations": (3, {"time.integrator": "xpbd"}, lambda sim: sim.solver.iterations, 3),
    "divergence.max_speed": (100.0, {}, lambda sim: sim.max_speed, 100.0),
    "divergence.max_distance": (50.0, {}, lambda sim: sim.max_distance, 50.0),
    "divergence.policy": ("freeze", {}, lambda sim: sim.on_divergence, "freeze"),
    "health.on_violation": ("raise", {}, lambda sim: sim.health.on_violation, "raise"),
    "health.max_oscillation": (3.0, {}, lambda sim: sim.health.bounds()["oscillation"], 3.0),
    "health.strain_tolerance": (0.2, {}, lambda sim: sim.health.bounds()["max_strain"], pytest.approx(0.12)),
    "health.energy_tolerance": (2.0, {}, lambda sim: sim.health.energy_tolerance, 2.0),
    "health.penetration_tolerance": (0.25, {}, lambda sim: sim.health.bounds()["collider_penetration"],
                                     pytest.approx(0.25 * 0.002)),
}


def _setting(key):
    value, context, observe, expected = PROBES[key]
    return {**context, key: value}, observe, expected


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return '"none"'
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _text(value) -> str:
    """A value as typed on the command line."""
    return _toml(value).strip('"')


def _cli_args(argv):
    return cli._parser().parse_args(["run", *argv])


def test_every_field_has_a_probe():
    assert set(PROBES) == set(FIELDS)
    assert len(FIELDS) == sum(len(dataclasses.fields(cls)) for cls in GROUPS.values())


@pytest.mark.parametrize("key", sorted(FIELDS))
def test_a_field_reaches_its_user_from_python(key):
    setting, observe, expected = _setting(key)
    flat = {FIELDS[k].flat: v for k, v in setting.items()}
    by_keyword = wc.Simulator(_scenes(), device="cpu", **flat)
    assert observe(by_keyword) == expected
    by_object = wc.Simulator(_scenes(), device="cpu", options=SimOptions.from_values(setting))
    assert observe(by_object) == expected
    groups: dict = {}
    for k, v in setting.items():
        groups.setdefault(FIELDS[k].group, {})[FIELDS[k].name] = v
    by_groups = wc.Simulator(_scenes(), device="cpu", options=[GROUPS[g](**kw) for g, kw in groups.items()])
    assert observe(by_groups) == expected
    # the probe tells the value from the default: without the field the library reads something else
    context = {FIELDS[k].flat: v for k, v in setting.items() if k != key}
    try:
        assert observe(wc.Simulator(_scenes(), device="cpu", **context)) != expected
    except wc.ConfigurationError:
        assert key == "time.force"  # refused without it


@pytest.mark.parametrize("key", sorted(FIELDS))
@pytest.mark.parametrize("dotted", [False, True])
def test_a_field_reaches_its_user_from_a_scene_file(tmp_path, key, dotted):
    setting, observe, expected = _setting(key)
    lines = [f"{k if dotted else FIELDS[k].flat} = {_toml(v)}" for k, v in setting.items()]
    path = tmp_path / "scene.toml"
    path.write_text(CLOTH_TOML + "[solver]\n" + "\n".join(lines) + "\n")
    loaded = [load_scene_file(path) for _ in range(2)]
    sim = wc.Simulator([f.scene for f in loaded], device="cpu", **loaded[0].solver)
    assert observe(sim) == expected
    assert observe(wc.Simulator([f.scene for f in loaded], device="cpu", options=loaded[0].options)) == expected


@pytest.mark.parametrize("key", sorted(FIELDS))
@pytest.mark.parametrize("form", ["flag", "set"])
def test_a_field_reaches_its_user_from_the_command_line(key, form):
    setting, observe, expected = _setting(key)
    argv = []
    for k, v in setting.items():
        argv += [FIELDS[k].flag, _text(v)] if form == "flag" else ["--set", f"{k}={_text(v)}"]
    options = cli.solver_options(_cli_args(argv))
    assert observe(wc.Simulator(_scenes(), device="cpu", options=options)) == expected


def test_the_docs_name_every_field_of_every_group():
    from pathlib import Path

    import warp_cloth.options

    readme = " ".join((Path(__file__).parents[1] / "README.md").read_text().split())
    for group, cls in GROUPS.items():
        names = [f.name for f in dataclasses.fields(cls)]
        assert f"`{group}` ({', '.join(names)})" in readme
        assert f"\n    {group:16} {', '.join(names)}\n" in warp_cloth.options.__doc__


def test_a_scene_files_solver_values_are_overridden_on_the_command_line():
    file_values = {"self_collision_friction": 0.1, "strain_limit": 0.2, "dt": 1e-3}
    options = cli.solver_options(_cli_args(["--strain-limit", "none", "--set", "self_contact.friction=0.7"]),
                                 file_values)
    assert options.self_contact.friction == 0.7 and options.strain_limiting.tau is None
    assert options.time.dt == 1e-3  # the file's, not the command line's default
    assert cli.solver_options(_cli_args([])).time.dt == "auto"  # neither says: the CLI steps with dt = auto
    # a bare boolean flag means true
    assert cli.solver_options(_cli_args(["--force", "--self-collision"])).self_contact.enabled is True


def test_the_words_stand_for_what_their_help_says(tmp_path):
    sim = wc.Simulator(_scenes(), device="cpu", strain_limit=None, serial=None, collision_thickness=None,
                       self_collision=True, self_collision_triangles="auto", dt="auto")
    assert sim.solver.strain_limit is None and sim.solver.serial is True  # serial: the CPU's way
    assert sim.contacts.thickness == _scenes()[0].cloth.material.thickness and sim.contacts.use_triangles
    assert 0 < sim.dt < 1e-2
    path = tmp_path / "scene.toml"
    path.write_text(CLOTH_TOML + "[solver]\nstrain_limit = 'none'\n")
    assert wc.Simulator(load_scene_file(path).scene, device="cpu",
                        **load_scene_file(path).solver).solver.strain_limit is None
    assert cli.solver_options(_cli_args(["--set", "strain_limiting.tau=none"])).strain_limiting.tau is None


def test_option_objects_round_trip_and_keywords_win():
    options = SimOptions.from_values({"integrator": "xpbd", "xpbd.iterations": 5, "self_contact.friction": 0.2})
    assert SimOptions.from_values(options.flat()) == options
    sim = wc.Simulator(_scenes(), device="cpu", options=options, xpbd_iterations=7)
    assert sim.solver.integrator == "xpbd" and sim.solver.iterations == 7 and sim.contacts.friction == 0.2
    assert options.override("xpbd.iterations=9", "dt=auto").xpbd.iterations == 9
    assert sim.options.xpbd.iterations == 7
    assert wc.Simulator(_scenes(), device="cpu", options={"self_contact.friction": 0.4}).contacts.friction == 0.4
    with pytest.raises(wc.ConfigurationError, match=re.escape("options['self_contact.friction'] must be >= 0")):
        wc.Simulator(_scenes(), device="cpu", options={"self_contact.friction": -0.4})
    nested = wc.Simulator(_scenes(), device="cpu", options={"xpbd": {"iterations": 6}}, integrator="xpbd")
    assert nested.solver.iterations == 6
    with pytest.raises(wc.ConfigurationError, match="'self_contact' is an option group: set its fields, as "):
        wc.Simulator(_scenes(), device="cpu", self_contact=True)
    with pytest.raises(wc.ConfigurationError, match="xpbd group more than once"):
        wc.Simulator(_scenes(), device="cpu", options=[wc.options.XPBDOptions(), wc.options.XPBDOptions()])
    with pytest.raises(wc.ConfigurationError, match="options must be a SimOptions"):
        wc.Simulator(_scenes(), device="cpu", options="xpbd")
    with pytest.raises(wc.ConfigurationError, match=re.escape("SimOptions.xpbd must be of type XPBDOptions")):
        SimOptions(xpbd={"iterations": 3})
    parameters = inspect.signature(wc.Simulator).parameters
    for option in FIELDS.values():
        assert parameters[option.flat].default == option.default


def test_the_help_explains_every_field_with_one_default(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping: each help line whole
    for command in ("run", "search"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        fixed = cli._parser().command_parsers[command].get_default("option_exclude")
        assert set(fixed) == ({"divergence.policy"} if command == "search" else set())
        for option in FIELDS.values():
            if option.key in fixed:  # search freezes diverging candidates: no --on-divergence there
                assert f"{option.flag} " not in text
                continue
            assert option.flag in text and f"--set {option.key})" in text
            assert " ".join(option.spec.help.split()) in text
        assert "(default: None)" not in text and "--set GROUP.FIELD=VALUE" in text
        for choice in FIELDS["time.integrator"].spec.choices:
            assert choice in text


def test_search_refuses_the_option_it_fixes():
    args = cli._parser().parse_args(["search", "--set", "divergence.policy=raise"])
    with pytest.raises(wc.ConfigurationError, match="does not apply here: a search freezes"):
        cli.solver_options(args)
    assert cli.solver_options(cli._parser().parse_args(["search", "--set", "xpbd.iterations=3"])).xpbd.iterations == 3


def _bad_values(spec):
    """(Python/TOML value, command-line text) pairs this spec must refuse."""
    bad = []
    if spec.kind is bool:
        bad += [("off", "off"), (1, "1"), (0, "0"), ("true", "yes")]
    elif spec.kind is int:
        bad += [(True, "true"), (2.5, "2.5"), ("3", "three"), (spec.low - 1, str(spec.low - 1))]
    elif spec.kind is float:
        bad += [(True, "true"), ("abc", "abc"), (math.nan, "nan"), (math.inf, "inf"), (-math.inf, "-inf")]
        if spec.low is not None:
            low = spec.low if spec.low_open else spec.low - 1.0
            bad.append((low, repr(low)))
        if spec.high is not None:
            high = spec.high if spec.high_open else spec.high + 1.0
            bad.append((high, repr(high)))
    else:
        bad += [("nonsense", "nonsense"), (3, "3"), (True, "true")]
    if not spec.nullable:
        bad.append((None, "none"))
    return bad


BAD = [(key, value, text) for key, option in sorted(FIELDS.items()) for value, text in _bad_values(option.spec)]


@pytest.mark.parametrize(("key", "value", "text"), BAD)
def test_a_bad_value_is_refused_by_name_everywhere(tmp_path, key, value, text):
    option = FIELDS[key]
    with pytest.raises(wc.ConfigurationError, match=f"^{option.flat} must"):
        wc.Simulator(_scenes(), device="cpu", **{option.flat: value})
    with pytest.raises(wc.ConfigurationError, match=f"^{key} must"):
        GROUPS[option.group](**{option.name: value})
    with pytest.raises(wc.ConfigurationError, match=f"^{option.flag} must"):
        cli.solver_options(_cli_args([f"{option.flag}={text}"]))  # "=": -inf is not read as a flag
    with pytest.raises(wc.ConfigurationError, match=f"^--set {key} must"):
        cli.solver_options(_cli_args(["--set", f"{key}={text}"]))
    if value is None:
        return  # TOML has no null
    for name in (option.flat, key):
        path = tmp_path / "scene.toml"
        path.write_text(CLOTH_TOML + f"[solver]\n{name} = {_toml(value)}\n")
        with pytest.raises(wc.ConfigurationError, match=f"^scene file [^:]*scene.toml: \\[solver\\] {name} must"):
            load_scene_file(path)


def test_unknown_names_are_refused_with_the_closest_one(tmp_path, capsys):
    with pytest.raises(wc.ConfigurationError, match="did you mean 'self_collision'"):
        wc.Simulator(_scenes(), device="cpu", self_colision=True)
    with pytest.raises(wc.ConfigurationError, match="unknown option 'lattice_rows_per_thread'"):
        wc.Simulator(_scenes(), device="cpu", lattice_rows_per_thread=2)  # the column-strip kernel is gone
    path = tmp_path / "scene.toml"
    path.write_text(CLOTH_TOML + "[solver]\nfriction = 0.5\n")
    with pytest.raises(wc.ConfigurationError, match=r"\[solver\].*did you mean 'self_contact.friction'"):
        load_scene_file(path)
    with pytest.raises(wc.ConfigurationError, match=re.escape("did you mean 'xpbd.iterations'")):
        cli.solver_options(_cli_args(["--set", "xpbd.iteration=3"]))
    assert cli.main(["run", "--xpbd-iteratons", "3", "--no-progress"]) == 2
    assert "did you mean '--xpbd-iterations'" in capsys.readouterr().err
    with pytest.raises(wc.ConfigurationError, match=re.escape("both set time.dt")):
        cli.solver_options(_cli_args(["--dt", "1e-3", "--set", "time.dt=2e-3"]))
    path.write_text(CLOTH_TOML + "[solver]\ndt = 1e-3\ntime.dt = 2e-3\n")
    with pytest.raises(wc.ConfigurationError, match=re.escape("time.dt again")):
        load_scene_file(path)
