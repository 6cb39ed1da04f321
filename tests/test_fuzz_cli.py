"""Fuzzing the command line with hypothesis: bad values for every flag of every subcommand.

Every value-taking flag of every command (walked from ``cli._parser().command_parsers``: the option
flags generated from warp_cloth.options, ``--set GROUP.FIELD=VALUE`` and each command's own flags)
gets bad text: words for numbers, NaN and inf, numbers out of the documented range, negative
counts, empty strings, unknown choices and names, unusable output paths. ``cli.main`` must return 2
(usage) or 1 (the library's error) with one stderr line naming the flag as written (``--dt``, not
``dt=``), no traceback, and nothing may run: building a Simulator raises (a bad value accepted is a
found bug) and no output file appears.
"""

import argparse
import math
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from warp_cloth import cli, simulator
from warp_cloth._validate import NONE_WORD
from warp_cloth.cli_options import _VALUES
from warp_cloth.options import FIELDS

FAST = settings(max_examples=6, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

WORDS = st.sampled_from(["abc", "one", "1e", "--", "0x", "1,5", "true", "none", "auto", "é"])
NOT_FINITE = st.sampled_from(["nan", "inf", "-inf", "NaN", "+Infinity"])
EMPTY = st.sampled_from(["", " "])


class SimulationStarted(BaseException):
    """A bad value got past every check and a run began (not an Exception, so main cannot swallow it)."""


def number_text(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def bad_spec_text(spec):
    """Text that ``spec.parse`` must refuse."""
    allowed = set(spec.words) | ({NONE_WORD} if spec.nullable else set()) | set(spec.choices)
    if spec.kind is bool:
        allowed |= {"true", "false"}
    options = [WORDS.filter(lambda s: s not in allowed), EMPTY]
    if spec.kind is bool:
        options.append(st.integers(-3, 3).map(str))
    elif spec.kind is str:
        options.append(st.text(alphabet="abcxyz_0", min_size=1, max_size=6).filter(lambda s: s not in allowed))
    else:
        options.append(NOT_FINITE)
        if spec.kind is int:
            options.append(st.floats(-5, 5, allow_nan=False).filter(lambda x: x != int(x)).map(repr))
        if spec.low is not None:
            low = spec.low
            below = (st.integers(max_value=math.ceil(low) - (0 if spec.low_open and low == int(low) else 1))
                     if spec.kind is int else st.floats(max_value=low, exclude_max=not spec.low_open,
                                                        allow_nan=False, allow_infinity=False))
            options.append(below.map(number_text))
        if spec.high is not None:
            high = spec.high
            above = (st.integers(min_value=math.floor(high) + (0 if spec.high_open and high == int(high) else 1))
                     if spec.kind is int else st.floats(min_value=high, exclude_min=not spec.high_open,
                                                        allow_nan=False, allow_infinity=False))
            options.append(above.map(number_text))
    return st.one_of(options)


COUNT = bad_spec_text(_VALUES["batch_size"])  # an integer >= 1
POSITIVE = bad_spec_text(_VALUES["duration"])  # a finite number > 0
NAME = st.sampled_from(["no_such_thing", "", "x y", "../../etc"])
# Output paths ("{tmp}" is the test's folder): a missing folder, the folder itself, a wrong suffix.
BAD_FILE = st.sampled_from(["{tmp}/missing/x.usd", "{tmp}", "{tmp}/x.txt"])
BAD_PNG = st.sampled_from(["{tmp}/missing/x.png", "{tmp}", "{tmp}/x.usd"])

# The commands' own flags -> the bad text for them; every value-taking flag must be here (the walk checks).
OWN = {
    ("scenes", "--show"): NAME,
    ("run", "--garment"): NAME,
    ("run", "--spacing"): POSITIVE,
    ("run", "--layers"): st.sampled_from(["0", "3", "-1", "1.5", "two", ""]),
    ("run", "--out"): BAD_FILE,
    ("run", "--duration"): POSITIVE,
    ("run", "--fps"): POSITIVE,
    ("run", "--device"): st.sampled_from(["gpu", "cuda:99", "", "cpu:1", "tpu"]),
    ("run", "--json"): st.sampled_from(["{tmp}/missing/m.json", "{tmp}"]),
    ("run", "--depth-out"): BAD_PNG,
    ("run", "--silhouette-out"): BAD_PNG,
    ("run", "--camera"): st.sampled_from(["{tmp}/no_database", "{tmp}/x.usd"]),
    ("run", "--preview"): st.sampled_from(["{tmp}/missing/p.gif", "{tmp}", "{tmp}/p.txt"]),
    ("run", "--preview-size"): st.sampled_from(["0x480", "640", "ax b", "", "-1x5", "640x0", "1.5x2"]),
    ("search", "--grasp"): st.sampled_from(["no_corner", "grid:0", "grid:x", "99999", "1.5", ",", "-1"]),
    ("search", "--vary"): st.sampled_from(["no_such_option=1,2", "speed", "=1", "speed=", "speed=abc"]),
    ("search", "--metric"): NAME,
    ("search", "--batch-size"): COUNT,
    ("search", "--top"): COUNT,
    ("search", "--out"): BAD_FILE,
    ("search", "--duration"): POSITIVE,
    ("search", "--device"): st.sampled_from(["gpu", "cuda:99", "", "tpu"]),
    ("search", "--json"): st.sampled_from(["{tmp}/missing/m.json", "{tmp}"]),
    ("search", "--ray"): st.sampled_from(["", "ftp://host", "ray://", "not an address"]),
    ("search", "--workers"): st.sampled_from(["0", "-2", "1.5", "many", ""]),
    ("search", "--method"): st.sampled_from(["gradients", "", "GRADIENT", "none"]),
    ("search", "--gradient-steps"): COUNT,
    ("search", "--gradient-step-size"): POSITIVE,
    ("dataset", "--grasp"): st.sampled_from(["no_corner", "grid:0", "99999", "1.5", ","]),
    ("dataset", "--materials"): st.sampled_from(["no_such_material", ",", "", "seed_table_i,nope"]),
    ("dataset", "--height"): st.one_of(WORDS.filter(lambda s: s != "auto"), NOT_FINITE, EMPTY),
    ("dataset", "--duration"): POSITIVE,
    ("dataset", "--out"): st.sampled_from(["{tmp}/missing/db", "/proc/warp-cloth-db"]),
    ("dataset", "--batch-size"): COUNT,
    ("dataset", "--dt"): bad_spec_text(FIELDS["time.dt"].spec),
    ("dataset", "--device"): st.sampled_from(["gpu", "cuda:99", "", "tpu"]),
    ("dataset", "--ray"): st.sampled_from(["", "ftp://host", "ray://", "not an address"]),
    ("dataset", "--workers"): st.sampled_from(["0", "-2", "1.5", "many", ""]),
    ("lookup", "-k"): COUNT,
    ("envs", "--demo"): NAME,
    ("envs", "--evaluate"): st.sampled_from(["0", "-1", "1.5", "x", ""]),
    ("envs", "--envs"): st.sampled_from(["0", "-1", "1.5", "x", ""]),
    ("envs", "--garment"): st.sampled_from(["jeans", "", "Towel", "sock"]),
    ("envs", "--seed"): st.sampled_from(["1.5", "x", ""]),
    ("envs", "--device"): st.sampled_from(["gpu", "cuda:99", "tpu", ""]),
    ("envs", "--preview"): st.sampled_from(["{tmp}/missing/p.gif", "{tmp}", "{tmp}/p.txt"]),
    ("envs", "--preview-size"): st.sampled_from(["0x480", "640", "ax b", "", "-1x5", "640x0", "1.5x2"]),
}


def base_argv(command: str, tmp: str) -> list:
    """A cheap, valid start of each command (the bad flag comes after and wins)."""
    return {"scenes": ["scenes"],
            "run": ["run", "pinned", "--out", f"{tmp}/out.usd", "--duration", "0.01", "--no-progress"],
            "search": ["search", "--out", f"{tmp}/out.usd", "--duration", "0.01", "--no-progress"],
            "dataset": ["dataset", "--out", f"{tmp}/out.usd", "--duration", "0.01", "--no-progress"],
            "lookup": ["lookup", f"{tmp}/db", f"{tmp}/obs.png"],
            "envs": ["envs", "--demo", "Hang"]}[command]


def value_flags():
    """(command, flag, action) for every value-taking flag of every command."""
    parser = cli._parser()
    for name, command in parser.command_parsers.items():
        for action in command._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)):
                continue
            if not action.option_strings or action.nargs == 0:
                continue  # positionals (scene names) and switches take no value
            yield name, action.option_strings[-1], action


ALL = list(value_flags())
OPTION_FLAGS = [(c, f, a.key) for c, f, a in ALL if hasattr(a, "key")]
OWN_FLAGS = [(c, f) for c, f, a in ALL if not hasattr(a, "key") and f != "--set"]


def test_every_value_flag_is_fuzzed():
    assert set(OWN_FLAGS) == set(OWN), "a flag with no bad values here, or one here that no longer exists"
    assert len(OPTION_FLAGS) == 55 and {c for c, _, _ in OPTION_FLAGS} == {"run", "search"}


@pytest.fixture
def no_runs(monkeypatch):
    def refuse(*args, **kwargs):
        raise SimulationStarted("a bad value was accepted and a Simulator was built")

    monkeypatch.setattr(simulator.Simulator, "__init__", refuse)


def refused(argv, flags, capsys, tmp, python_names=()):
    """main(argv) exits 1 or 2 with one line naming one of ``flags``, and wrote nothing."""
    capsys.readouterr()
    code = cli.main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code in (1, 2), (argv, code, err)
    assert len(lines) == 1 and "Traceback" not in err, (argv, err)
    assert any(flag in lines[0] for flag in flags), (argv, lines[0])
    for name in python_names:
        assert not re.search(rf"(?<![\w-]){re.escape(name)}=", lines[0]), (argv, lines[0])
    assert not (tmp / "out.usd").exists() and not (tmp / "x.txt").exists(), argv
    return lines[0]


@pytest.mark.parametrize(("command", "flag", "key"), OPTION_FLAGS, ids=[f"{c} {f}" for c, f, _ in OPTION_FLAGS])
def test_bad_option_flag_values_are_refused_by_name(command, flag, key, tmp_path, capsys, no_runs):
    spec = FIELDS[key].spec

    @FAST
    @given(text=bad_spec_text(spec))
    def check(text):
        argv = [*base_argv(command, str(tmp_path)), f"{flag}={text}"]
        refused(argv, [flag], capsys, tmp_path, python_names=[FIELDS[key].flat])

    check()


@pytest.mark.parametrize(("command", "flag"), sorted(OWN), ids=[f"{c} {f}" for c, f in sorted(OWN)])
def test_bad_own_flag_values_are_refused_by_name(command, flag, tmp_path, capsys, no_runs):
    @FAST
    @given(text=OWN[(command, flag)])
    def check(text):
        text = text.replace("{tmp}", str(tmp_path))
        given_flag = [flag, text] if flag.startswith("--") is False else [f"{flag}={text}"]
        argv = [*base_argv(command, str(tmp_path)), *given_flag]
        dest = next(a.dest for c, f, a in ALL if (c, f) == (command, flag))
        refused(argv, [flag], capsys, tmp_path, python_names=[dest] if "_" in dest else [])

    check()


KEYS = sorted(FIELDS)
BAD_ASSIGNMENTS = st.one_of(
    st.sampled_from(KEYS).flatmap(lambda key: bad_spec_text(FIELDS[key].spec).map(lambda t: f"{key}={t}")),
    st.sampled_from(["nogroup.dt=1", "time.nofield=1", "time=1", "=1", "time.dt", ".=", "time.dt.x=1", ""]),
)


@pytest.mark.parametrize("command", ["run", "search"])
def test_bad_set_assignments_are_refused_by_name(command, tmp_path, capsys, no_runs):
    @settings(FAST, max_examples=30)
    @given(text=BAD_ASSIGNMENTS)
    def check(text):
        argv = [*base_argv(command, str(tmp_path)), "--set", text]
        key = text.partition("=")[0]
        refused(argv, ["--set", key] if key else ["--set"], capsys, tmp_path,
                python_names=[FIELDS[key].flat] if key in FIELDS else [])

    check()


# What the fuzzing found (each was accepted, ran, or named no flag before its fix), kept as fixed cases.
FOUND = [
    ("run", "--dt=--", "--dt"),  # argparse 3.11 reads "=--" as [] (an internal AttributeError)
    ("run", "--self-collision=--", "--self-collision"),  # ... or as a switch's const: switched on in silence
    ("run", "--duration=--", "--duration"),  # [] skipped the check: the run started
    ("run", "--preview-size=0x480", "--preview-size"),  # checked only with --preview, else ignored
    ("search", "--metric=", "--metric"),  # empty fell back to the task's metric
    ("search", "--ray=", "--ray"),  # Ray's "Invalid address format:" named no flag
    ("search", "--ray=ftp://host", "--ray"),  # Ray's RuntimeError, printed as an internal error
    ("envs", "--device=gpu", "--device"),  # never checked: the environments' worlds were built
]


@pytest.mark.parametrize(("command", "given_flag", "flag"), FOUND, ids=[f"{c} {g}" for c, g, _ in FOUND])
def test_what_the_fuzzing_found_stays_fixed(command, given_flag, flag, tmp_path, capsys, no_runs):
    line = refused([*base_argv(command, str(tmp_path)), given_flag], [flag], capsys, tmp_path)
    assert "internal error" not in line
