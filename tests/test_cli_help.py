"""The command line's own text: a help line with one default for every option of every command, --version,
and library messages (errors, warnings, failure rows) written in the command's flag words."""

import argparse
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

from warp_cloth import cli, cli_errors, cli_parser

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def every_argument(parser):
    """(command, action, its help line as printed) for every argument of every command."""
    for name, command in parser.command_parsers.items():
        formatter = command._get_formatter()
        for action in command._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            yield name or "warp-cloth", action, formatter._expand_help(action) if action.help else ""


def test_every_option_of_every_command_has_a_help_line_with_at_most_one_default():
    parser = cli._parser()
    assert set(parser.command_parsers) >= {"", "run", "search", "dataset", "lookup", "scenes"}
    seen = 0
    for command, action, text in every_argument(parser):
        name = "/".join(action.option_strings) or action.dest
        assert action.help not in (None, "", argparse.SUPPRESS) and text.strip(), f"{command} {name} has no help"
        assert len(re.findall(r"default", text, flags=re.IGNORECASE)) <= 1, f"{command} {name}: {text!r}"
        seen += 1
    assert seen > 100  # the option flags of run and search are walked too


def test_a_default_is_shown_once_and_where_there_is_one(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: the scene's, else 30)" in text  # --fps: the scene's value, not None
    assert "(default: None)" not in text and "(default: False)" not in text
    assert "(default: SCENE.usd, named after the scene)" in text
    assert "(default: 1e-05)" in text  # an option field's default, from warp_cloth.options
    with pytest.raises(SystemExit):
        cli.main(["lookup", "--help"])
    assert "warp-cloth run hang --depth-out obs.png" in capsys.readouterr().out  # how to make an observation


def test_an_extension_module_adds_a_subcommand_and_a_flag():
    class Extension:
        @staticmethod
        def register(commands):
            envs = commands.add_parser("envs", help="list environments")
            envs.set_defaults(handler=lambda args: None)

        @staticmethod
        def add_flags(parsers):
            parsers["run"].add_argument("--preview", help="write a preview")
            parsers[""].add_argument("--trace", action="store_true", help="trace every step")

    parser = cli._parser([Extension])
    assert parser.parse_args(["envs"]).command == "envs"
    assert parser.parse_args(["--trace", "run", "--preview", "x.gif"]).preview == "x.gif"


def test_version_comes_from_the_package_metadata_else_the_source_tree(monkeypatch, capsys):
    def not_installed(name):
        raise metadata.PackageNotFoundError(name)

    root = Path(__file__).resolve().parents[1]  # the source tree (where CI installed from, too)
    pyproject = tomllib.loads((root / "pyproject.toml").read_text())
    monkeypatch.setattr(cli_parser, "__file__", str(root / "warp_cloth" / "cli_parser.py"))
    monkeypatch.setattr(metadata, "version", not_installed)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"warp-cloth {pyproject['project']['version']}"
    monkeypatch.setattr(metadata, "version", lambda name: "7.8.9" if name == "warp-cloth" else not_installed(name))
    assert cli_parser._version() == "7.8.9"


def test_library_messages_are_written_in_flag_words():
    parser = cli._parser().command_parsers["search"]
    words = cli_errors.flag_words
    assert words('Use dt <= 0.01, dt="auto", or force=True to try anyway', parser) == \
        "Use --dt <= 0.01, --dt auto, or --force to try anyway"
    assert words("say whether 'x' is better large or small: pass maximize=True or False", parser) == \
        "say whether 'x' is better large or small: pass --maximize or --minimize"
    assert words("executor='ray://h:10001' connects through Ray Client", parser) == \
        "--ray ray://h:10001 connects through Ray Client"


def test_a_warning_is_one_line_in_flag_words(capsys):
    cli._warning(UserWarning('particles jitter: use a smaller dt, dt="auto" or\nimplicit_euler'), UserWarning, "x", 1,
                 parser=cli._parser().command_parsers["run"])
    assert capsys.readouterr().err == "warp-cloth: warning: particles jitter: use a smaller dt, --dt auto or " \
                                      "implicit_euler\n"


def test_failure_rows_of_a_search_speak_flags(tmp_path, capsys):
    # dt = 0.05 s is beyond every candidate's stable step: each row says why, with the flags to change it.
    code = cli.main(["search", "hang", "--grasp", "bottom_left,top_right", "--dt", "0.05", "--duration", "0.1",
                     "--device", "cpu", "--no-progress", "--out", str(tmp_path / "best.usd")])
    captured = capsys.readouterr()
    assert code == 1
    rows = [line for line in captured.out.splitlines() if "failed" in line]
    assert len(rows) == 2
    for text in (*rows, captured.err):
        assert "--dt auto" in text and "--force" in text
        assert 'dt="auto"' not in text and "force=True" not in text


def test_an_unknown_metric_is_named_with_the_known_ones(capsys):
    assert cli.main(["search", "hang", "--metric", "foo", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "--metric foo is no metric of the hang task" in err
    for known in ("hang_height", "hang_width", "cleared_table", "max_strain", "lowest_z"):
        assert known in err


@pytest.mark.parametrize("argv, closest", [(["run", "--spacin", "0.05"], "--spacing"),
                                           (["run", "--fast"], "--fast-math"),
                                           (["search", "--metri", "coverage"], "--metric")])
def test_a_flags_prefix_is_refused_with_the_flag_it_begins(argv, closest, capsys):
    assert cli.main(argv) == 2  # argparse's abbreviations would have run it as the longer flag
    err = capsys.readouterr().err
    assert f"unrecognized arguments: {argv[1]}" in err and f"did you mean '{closest}'?" in err


def test_an_unknown_scene_names_the_closest(capsys):
    assert cli.main(["run", "hnag"]) == 1
    assert "unknown scene 'hnag'" in (err := capsys.readouterr().err) and "did you mean 'hang'?" in err


def test_every_option_group_title_is_a_whole_sentence():
    for command in cli._parser().command_parsers.values():
        for group in command._action_groups:
            if group.title and group.title.endswith(".*)"):
                title = group.title.rsplit(" (", 1)[0]
                assert not title.endswith((" a", " and", " the", " what", ",")), group.title
