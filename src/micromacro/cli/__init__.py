"""The ``micromacro`` command line: ``get_argument_parser()``, one module per sub-command, and
``main(argv=None)``. Each sub-command module defines ``add_parser(subparsers)`` and keeps its
heavy imports inside the function that runs it. Sub-commands of other packages (the viewer's
``view``) come through the entry-point group of :mod:`micromacro.cli.registry`."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import sys

from ..exceptions import MicromacroError
from ..version import __version__
from . import registry
from .common import WORKFLOW, WORKFLOW_HELP, CommandParser, add_verbosity

# sub-command -> module defining add_parser(subparsers) (which sets ``func``), in the order of the
# work (common.WORKFLOW: ``micromacro --help`` lists them so); ``view`` plugs in the viewer's
# command (or says that the viewer is missing); ``check`` only when its module is there
_MODULES = {name: f"micromacro.cli.{name}" for name in WORKFLOW}
COMMANDS = {
    name: module
    for name, module in _MODULES.items()
    if name != "check" or importlib.util.find_spec("micromacro.cli.check") is not None
}

# the library's notices in the Python API's terms -> the command line's
_CLI_TERMS = {"lock_grippers=False": "a scenario's [nominal] lock_grippers = false"}


def get_argument_parser() -> argparse.ArgumentParser:
    """The top-level parser of ``micromacro`` with every sub-command, in the order of the work
    (the docs' CLI reference is generated from it)."""
    parser = CommandParser(
        prog="micromacro",
        description="Flexible micro-macro manipulators: model, control, simulate, view.",
        epilog=WORKFLOW_HELP.format(check="check (a scenario file, before its run), " if "check" in COMMANDS else ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"micromacro {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=CommandParser)
    done: set[str] = set()
    for module in COMMANDS.values():
        if module in done:
            continue
        done.add(module)
        importlib.import_module(module).add_parser(sub)
    for name in registry.plugin_commands():  # other packages' commands (not the core's own names)
        if name not in COMMANDS:
            registry.add_plugin(sub, name)
    for p in sub.choices.values():  # a plugin's command without the convention's -q / -v gets them
        if "-" in p.prefix_chars and p.get_default("quiet") is None:  # no args.quiet (what main reads)
            add_verbosity(p)
    return parser


class _StderrHandler(logging.StreamHandler):
    """A handler on ``sys.stderr`` as it is when each record is written (not the stream of the
    first command: a later redirection, or a test's capture, closed since, would receive it)."""

    micromacro_cli = True  # the command line's own handler (_logger finds it by this mark)

    @property
    def stream(self) -> object:
        return sys.stderr

    @stream.setter
    def stream(self, value: object) -> None:
        pass


class _CliNotices(logging.Filter):
    """The ``micromacro`` logger's notices as the command line prints them: in its terms
    (:data:`_CLI_TERMS`), and each one once per command (two robots of one run, the nominal and
    the plant, log the same notice)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        for api, cli in _CLI_TERMS.items():
            message = message.replace(api, cli)
        if message in self.seen:
            return False
        self.seen.add(message)
        record.msg, record.args = message, None
        return True


def _logger(args: argparse.Namespace) -> logging.Logger:
    """The ``micromacro`` logger for this command: its notices on stderr (at INFO; WARNING with
    ``--quiet``, DEBUG with ``--verbose``), through :class:`_CliNotices`."""
    log = logging.getLogger("micromacro")  # the library's notices (e.g. a first-run compilation) on stderr
    ours = [h for h in log.handlers if getattr(h, "micromacro_cli", False)]
    if not log.handlers:
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("micromacro: %(message)s"))
        log.addHandler(handler)
        ours = [handler]
    for h in ours:
        for f in [f for f in h.filters if isinstance(f, _CliNotices)]:
            h.removeFilter(f)
        h.addFilter(_CliNotices())  # a new one per command: a notice of the last command is not "seen"
    if getattr(args, "verbose", False):
        log.setLevel(logging.DEBUG)
    elif getattr(args, "quiet", False):
        log.setLevel(logging.WARNING)
    elif ours:
        log.setLevel(logging.INFO)
    return log


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok or as expected, 1 a case failed, 2 bad
    input, or a file that cannot be read or written; 130 interrupted), with or without ``--json``
    (docs/cli.md)."""
    parser = get_argument_parser()
    args = parser.parse_args(argv)
    _logger(args)
    try:
        return int(args.func(args) or 0)
    except MicromacroError as e:
        print(f"micromacro {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a file that cannot be read or written (a full disk, no permission): one line
        where = f"{e.filename}: " if e.filename else ""
        print(f"micromacro {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"micromacro {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
