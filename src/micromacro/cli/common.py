"""The convention every ``micromacro`` command follows (docs/cli.md "Conventions"), in one place:

- :func:`add_command`: the sub-command's parser, with its examples as the help's epilog;
- :func:`add_out`: ``-o/--out`` for whatever the command writes (a file or a results directory),
  the older spellings (``--output``, ``--html``; ``export --csv``) kept as hidden aliases;
- :func:`add_force`: ``--force`` on every command that writes a file the user names: an existing
  file is replaced only with it, the input never (:func:`micromacro.files.check_output_file`);
- :func:`add_verbosity`: ``-q/--quiet`` (no progress bar, no information lines: the results, the
  warnings and the errors only) and ``-v/--verbose`` (the ``micromacro`` logger at DEBUG);
- :func:`info`: an information line, not printed with ``--quiet``;
- :func:`load_scenario`: a scenario argument that names a missing file says so.

Building these parsers imports nothing heavy (the command modules import their work when run).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# the commands in the order of the work (``micromacro --help`` lists them so): find and model a
# robot, check and run a scenario, study it, then look at and export the results
WORKFLOW = (
    "robots",
    "inspect",
    "flexify",
    "expand",
    "check",
    "run",
    "reproduce",
    "design",
    "compare",
    "sweep",
    "view",
    "export",
    "figures",
)

WORKFLOW_HELP = """\
the commands, in the order of the work:
  1. a robot       robots (example-robot-data's arms), inspect (lengths, masses, frequencies),
                   flexify (mark links flexible), expand (the rigid-segment URDF)
  2. a scenario    {check}run (one scenario file), reproduce (the paper's cases)
  3. a study       design (gains for a rate), compare (compensations, controllers), sweep (parameters)
  4. the results   view (in the browser), export (a table), figures (the paper's overlays)

every command takes -q/--quiet and -v/--verbose; every command that writes takes -o/--out, and
--force when it writes a file you name (a results directory keeps one set of files per case).
`micromacro COMMAND --help` shows a command's options and examples.

examples:
  micromacro inspect example-robot-data:xarm7
  micromacro flexify example-robot-data:xarm7 --link link4 --frequency 7 -o xarm7_flex.urdf
  micromacro run fig3a -o results
  micromacro view results/fig3a.npz
"""


def add_command(
    sub: argparse._SubParsersAction,
    name: str,
    *,
    help: str,
    examples: Sequence[tuple[str, str]],
    description: str | None = None,
) -> argparse.ArgumentParser:
    """A sub-command ``name`` whose ``--help`` ends with ``examples`` (command line, what it does):
    the description and the epilog printed as written (``RawDescriptionHelpFormatter``), and
    ``-q/--quiet``, ``-v/--verbose`` added."""
    import textwrap

    lines = ["examples:"]
    for command, what in examples:
        lines.append(f"  {command}")
        lines.append(f"      {what}")
    p = sub.add_parser(
        name,
        help=help,
        description=textwrap.fill(description or (help[:1].upper() + help[1:] + "."), 100),
        epilog="\n".join(lines),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_verbosity(p)
    return p


class CommandParser(argparse.ArgumentParser):
    """The parser of ``micromacro`` and of its sub-commands (``add_subparsers(parser_class=...)``
    in :func:`micromacro.cli.get_argument_parser`): an :class:`argparse.ArgumentParser` with an
    argument group "required arguments" (``required_arguments``, :func:`required_group`) listed
    in the help right after the positional arguments, before the options. argparse lists the
    groups in the order they are made and its constructor makes "positional arguments" then
    "options" through :meth:`add_argument_group`; the group is made between the two. Empty, it is
    in no help."""

    required_arguments: argparse._ArgumentGroup

    def add_argument_group(self, *args: Any, **kwargs: Any) -> argparse._ArgumentGroup:
        group = super().add_argument_group(*args, **kwargs)
        if not hasattr(self, "required_arguments"):  # the first group: the positional arguments
            self.required_arguments = super().add_argument_group("required arguments")
        return group


def required_group(p: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    """The parser's argument group "required arguments", listed first in its help (after the
    positional arguments) when ``p`` is a :class:`CommandParser` (last otherwise)."""
    if isinstance(p, CommandParser):
        return p.required_arguments
    return p.add_argument_group("required arguments")


def add_verbosity(p: argparse.ArgumentParser) -> None:
    """``-q/--quiet`` and ``-v/--verbose`` (one or the other), read by :func:`micromacro.cli.main`."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress bar and no information lines: only the results, warnings and errors",
    )
    g.add_argument("-v", "--verbose", action="store_true", help="also the debug messages of the micromacro logger")


class _Out(argparse.Action):
    """Stores the output path and which spelling gave it (``args.out_option``: named in messages)."""

    aliases: tuple[str, ...] = ()  # the hidden spellings (add_out)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        namespace.out_option = option_string


def add_out(
    p: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    metavar: str,
    help: str,
    default: str | None = None,
    required: bool = False,
    aliases: Sequence[str] = (),
) -> argparse.Action:
    """``-o/--out METAVAR`` (dest ``out``) on ``p`` (a parser or one of its argument groups), with
    each of ``aliases`` (the older spellings) a hidden spelling of the same option: it parses as
    ``--out`` (``required`` is met by it too) and is in no help, usage or docs, since argparse
    shows only an action's ``option_strings``. ``args.out_option`` is the spelling used."""
    try:  # every spelling goes into the parser's table of option strings (shared with its groups) ...
        action = p.add_argument(
            "-o",
            "--out",
            *aliases,
            dest="out",
            metavar=metavar,
            default=default,
            required=required,
            action=_Out,
            help=help,
        )
    except argparse.ArgumentError as e:
        raise ValueError(f"-o/--out{''.join('/' + a for a in aliases)}: {e.message}") from e
    # ... and the help, the usage and the error messages show the action's option_strings
    action.option_strings = ["-o", "--out"]
    if isinstance(action, _Out):
        action.aliases = tuple(aliases)
    p.set_defaults(out_option="--out")  # a group shares its parser's defaults
    return action


def aliases_of(action: argparse.Action, parser: argparse.ArgumentParser | None = None) -> list[str]:
    """The hidden spellings of ``action`` (:func:`add_out`'s aliases; ``parser`` is not needed)."""
    return sorted(action.aliases) if isinstance(action, _Out) else []


def add_force(p: argparse.ArgumentParser, what: str) -> None:
    """``--force``: replace ``what`` (the file the command writes) if it exists."""
    p.add_argument(
        "--force", action="store_true", help=f"replace {what} if it exists (the input file is never replaced)"
    )


def out_option(args: argparse.Namespace) -> str:
    """The spelling of the output option the command line used (``-o``, ``--out``, ``--html``, ...),
    for messages."""
    return str(getattr(args, "out_option", None) or "--out")


def quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", False))


def info(args: argparse.Namespace, *lines: str) -> None:
    """Print information lines on stdout, unless ``--quiet``."""
    if not quiet(args):
        for line in lines:
            print(line)


def looks_like_file(text: str) -> bool:
    """Whether a scenario argument names a file rather than a shipped case: it ends in ``.toml``
    or holds a path separator."""
    return text.endswith(".toml") or "/" in text or "\\" in text


def load_scenario(text: str) -> Any:
    """``Scenario.load(text)``; a missing file (an argument that :func:`looks_like_file`) is a
    missing file, not an unknown case.

    Raises:
        ScenarioError: the file is missing (or what ``Scenario.load`` raises).
    """
    from ..exceptions import ScenarioError
    from ..studies.scenarios import Scenario, available_cases

    path = Path(text)
    if looks_like_file(text) and not path.exists():
        where = path.parent if str(path.parent) not in ("", ".") else Path.cwd()
        raise ScenarioError(
            f"scenario file {text} not found (no such file in {where}); give the path of a .toml file, or a "
            f"shipped case by name: {', '.join(available_cases())}",
            scenario=text,
        )
    return Scenario.load(text)
