"""The command line's one convention (issue 29, item 8; docs/cli.md "Conventions"), checked on
the parser objects themselves: every sub-command takes ``-q/--quiet`` and ``-v/--verbose``, every
command that writes takes ``-o/--out`` (and ``--force`` when it writes a file the user names),
every option has a help string, every help ends with examples; ``micromacro --help`` lists the
commands in the order of the work; the older output spellings still parse (hidden); a missing
scenario file is called a missing file; the progress bar names the command; ``--quiet`` and
``--verbose`` do what they say."""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path

import numpy as np
import pytest

from micromacro import cli
from micromacro.cli import common

REPO = Path(__file__).resolve().parents[1]

# what each command writes: a file the user names ("file": -o/--out and --force), a directory of
# results ("dir": -o/--out; a rerun of a case replaces its files, docs/cli.md), or nothing
WRITES = {
    "robots": None,  # its cache is not an output
    "inspect": None,
    "check": None,
    "flexify": "file",
    "expand": "file",
    "design": "file",
    "view": "file",
    "export": "file",
    "run": "dir",
    "reproduce": "dir",
    "compare": "dir",
    "sweep": "dir",
    "figures": "dir",
}
# the older spellings of -o/--out, kept (hidden) so that scripts and docs do not break
ALIASES = {"flexify": ["--output"], "expand": ["--output"], "view": ["--html"]}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.get_argument_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def _options(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in p._actions for s in a.option_strings}


COMMANDS = _subparsers()


def test_every_command_is_classified():
    """A new command must say here what it writes (so that the checks below cover it)."""
    assert set(COMMANDS) <= set(WRITES), set(COMMANDS) - set(WRITES)
    assert set(COMMANDS) >= set(WRITES) - {"check"}  # check: once its module is wired in


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_quiet_and_verbose(name):
    opts = _options(COMMANDS[name])
    assert opts["-q"] is opts["--quiet"] and opts["-v"] is opts["--verbose"], name


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_output_option_and_force_where_it_writes(name):
    opts = _options(COMMANDS[name])
    writes = WRITES[name]
    if writes is None:
        assert "--out" not in opts and "--force" not in opts, name
        return
    assert "-o" in opts and opts["-o"] is opts["--out"] and opts["--out"].dest == "out", name
    assert ("--force" in opts) == (writes == "file"), name
    # the documented spelling is the only one shown: no alias in the help or the usage
    text = COMMANDS[name].format_help()
    assert "-o" in text and "--out" in text
    for alias in (*ALIASES.get(name, []), "--output", "--html"):
        assert alias not in text, (name, alias)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_strings_and_examples(name):
    p = COMMANDS[name]
    for a in p._actions:
        if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
            continue
        assert a.help and len(a.help) > 10, (name, a.option_strings or a.dest)
    assert issubclass(p.formatter_class, argparse.RawDescriptionHelpFormatter), name
    assert p.epilog and p.epilog.startswith("examples:"), name
    examples = [line.strip() for line in p.epilog.splitlines() if line.strip().startswith("micromacro ")]
    assert any(e.startswith(f"micromacro {name}") for e in examples), (name, examples)
    for e in examples:  # every example parses (the commands named in it are real)
        argv = e.split("&&")[0].split()[1:]
        if argv[0] == name:
            COMMANDS[name].parse_args([a.strip("'\"") for a in argv[1:]])


def test_help_lists_the_commands_in_the_order_of_the_work(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    listed = re.findall(r"^    (\w+)", out, flags=re.M)
    assert listed == [c for c in common.WORKFLOW if c in COMMANDS]
    assert listed[:4] == ["robots", "inspect", "flexify", "expand"] and listed[-3:] == ["view", "export", "figures"]
    assert "in the order of the work" in out and "examples:" in out


def test_flexify_shows_what_is_required():
    p = COMMANDS["flexify"]
    groups = {g.title: g for g in p._action_groups}
    required = {s for a in groups["required arguments"]._group_actions for s in a.option_strings}
    assert {"--EI", "--frequency", "--link", "-o", "--out"} <= required
    help_text = p.format_help()
    assert help_text.index("required arguments:") < help_text.index("options:")
    assert "-o OUT.urdf" in p.format_usage() and "[-o OUT.urdf]" not in p.format_usage()  # required in the usage
    assert "clamped-mass" in _options(p)["--shape"].help  # --shape has a help string


@pytest.mark.parametrize(
    ("name", "argv"),
    [
        ("flexify", ["in.urdf", "--output", "x.urdf"]),
        ("expand", ["in.urdf", "--output", "x.urdf"]),
        ("view", ["r.npz", "--html", "x.html"]),
    ],
)
def test_the_older_spellings_still_parse(name, argv):
    args = COMMANDS[name].parse_args(argv)
    assert args.out == "x." + argv[-1].split(".")[-1] and args.out_option == argv[-2]
    new = COMMANDS[name].parse_args([*argv[:-2], "-o", argv[-1]])
    assert new.out == args.out and new.out_option == "-o"


def test_export_csv_is_still_accepted():
    args = COMMANDS["export"].parse_args(["r.npz", "--csv"])
    assert args.csv == "" and args.out is None
    assert COMMANDS["export"].parse_args(["r.npz", "--csv", "t.csv"]).csv == "t.csv"
    assert "--csv" not in COMMANDS["export"].format_help()


@pytest.mark.parametrize("text", ["nope.toml", "sub/nope", "sub/nope.toml"])
@pytest.mark.parametrize("command", ["run", "reproduce", "design", "compare", "inspect"])
def test_a_missing_scenario_file_is_a_missing_file(command, text, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = [command, text] + (["--rate", "100"] if command == "design" else [])
    if command == "inspect" and not text.endswith(".toml"):
        argv = [command, text]  # a URDF path for inspect: its own "URDF file not found"
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    if command == "inspect" and not text.endswith(".toml"):
        assert "not found" in err
    else:
        assert f"scenario file {text} not found" in err and "unknown case" not in err, err
        assert "fig3a" in err  # the shipped cases are named for a typo of one


def test_an_unknown_case_name_is_still_an_unknown_case(capsys):
    assert cli.main(["run", "nope"]) == 2
    assert "unknown case 'nope'" in capsys.readouterr().err


# ------------------------------------------------------------------ progress, quiet, verbose
def _stand_in_result():
    """A small constrained result (no simulation) for the stand-in run."""
    from micromacro.results.result import SimulationResult

    n = 30
    t = np.linspace(0.0, 1.0, n)
    z3 = np.zeros((n, 3))
    delta = np.column_stack([np.linspace(1e-3, 0.0, n), np.zeros(n)])
    meta = {
        "coordinates": ["joint1", "joint2", "joint3", "joint4", "link1:mode1"],
        "controller": {"axes": [0, 1], "constraint_joints": ["joint3", "joint4"]},
        "torque": {"actuators": ["joint1", "joint2", "joint3", "joint4"], "limit": [None, None, None, None]},
    }
    return SimulationResult(
        t=t, q=np.zeros((n, 5)), v=np.zeros((n, 5)), U=np.ones((n, 2)), C=np.ones((n, 2)), delta=delta,
        ddelta=-delta, ee=z3, desired=z3, macro_tip=z3, macro_tip_rigid=z3, reference_macro_tip=z3,
        mtilde_sigma_min=np.ones(n), mtilde_cond=np.ones(n), reach_fraction=np.full(n, 0.5), metadata=meta,
    )  # fmt: skip


@pytest.fixture
def stand_in_run(monkeypatch):
    """``micromacro run`` / ``reproduce``'s case runs replaced by an ``ok`` outcome with a result."""
    import micromacro.studies.scenarios as scenarios

    result = _stand_in_result()
    monkeypatch.setattr(scenarios, "run", lambda sc: scenarios.Outcome(sc.name, "ok", "", result, {"wall_s": 0.0}))


@pytest.mark.parametrize("command", ["run", "reproduce"])
def test_the_progress_bar_names_the_command_and_the_run_ends_with_what_next(command, stand_in_run, tmp_path, capsys):
    assert cli.main([command, "fig3a", "-o", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert re.search(rf"(^|\r){command}: ", captured.err), captured.err
    other = "reproduce" if command == "run" else "run"
    assert not re.search(rf"(^|\r){other}: ", captured.err), captured.err
    last = captured.out.strip().splitlines()[-1]
    assert (
        last
        == f"results in {tmp_path}/ (fig3a.npz, .json and .png); view one with: micromacro view {tmp_path}/fig3a.npz"
    )
    assert (tmp_path / "fig3a.npz").is_file() and (tmp_path / "fig3a.png").is_file()


def test_quiet_prints_the_results_only(stand_in_run, tmp_path, capsys):
    assert cli.main(["run", "fig3a", "-o", str(tmp_path), "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""  # no bar, no notice
    lines = captured.out.strip().splitlines()
    assert lines[0].startswith("case ") and lines[-1].startswith("fig3a ")  # the table, nothing else
    assert "locked joints" not in captured.out and "view one with" not in captured.out


def test_verbose_and_quiet_set_the_logger(monkeypatch, tmp_path, capsys):
    log = logging.getLogger("micromacro")
    missing = str(tmp_path / "missing.npz")
    for flag, level in (("-v", logging.DEBUG), ("-q", logging.WARNING), (None, logging.INFO)):
        assert cli.main(["export", missing, *([flag] if flag else [])]) == 2
        capsys.readouterr()
        if any(getattr(h, "micromacro_cli", False) for h in log.handlers):
            assert log.level == level, flag
    with pytest.raises(SystemExit):  # one or the other
        cli.main(["export", missing, "-q", "-v"])
    capsys.readouterr()


def test_library_notices_in_the_command_lines_terms_and_once(monkeypatch, capsys):
    """The gripper notice (``load_robot``) names the scenario key, not the Python keyword, and a
    notice logged by both robots of a run (the nominal and the plant) prints once."""
    from micromacro.cli import export

    message = "%s: gripper joint(s) locked by default: %s (lock_grippers=False keeps them movable)"

    def work(args):
        for _ in range(2):
            logging.getLogger("micromacro.model.robot").info(message, "arm", "finger = 0")
        return 0

    monkeypatch.setattr(export, "run", work)
    assert cli.main(["export", "r.npz"]) == 0
    err = capsys.readouterr().err
    if not any(getattr(h, "micromacro_cli", False) for h in logging.getLogger("micromacro").handlers):
        pytest.skip("the micromacro logger has another handler (not the command line's)")
    assert err.count("gripper joint(s) locked by default") == 1, err
    assert "[nominal] lock_grippers = false" in err and "lock_grippers=False" not in err
    assert cli.main(["export", "r.npz"]) == 0  # a new command prints it again
    assert capsys.readouterr().err.count("locked by default") == 1


def test_the_result_figure_says_only_what_it_draws():
    """Issue 29, item 10: no dangling "case:" title; "(dashed: limits)" only with limit lines drawn."""
    from micromacro.results.plots import clean_title, torque_title

    assert clean_title("xarm-tool: ") == "xarm-tool" and clean_title("fig3a: payload") == "fig3a: payload"
    assert torque_title(False) == "applied torques U, C" and torque_title(True).endswith("(dashed: limits)")
