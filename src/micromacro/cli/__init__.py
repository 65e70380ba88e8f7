"""The ``micromacro`` command line: ``get_argument_parser()``, one module per sub-command, and
``main(argv=None)``. Each sub-command module defines ``add_parser(subparsers)`` and keeps its
heavy imports inside the function that runs it. Sub-commands of other packages (the viewer's
``view``) come through the entry-point group of :mod:`micromacro.cli.registry`."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .. import __version__
from ..exceptions import MicromacroError
from . import registry

# sub-command -> module defining add_parser(subparsers) (which sets ``func``); ``view`` plugs in
# the viewer's command (or says that the viewer is missing)
COMMANDS = {
    "reproduce": "micromacro.cli.reproduce",
    "expand": "micromacro.cli.expand",
    "view": "micromacro.cli.view",
    "flexify": "micromacro.cli.flexify",
    "inspect": "micromacro.cli.inspect",
    "sweep": "micromacro.cli.sweep",
    "export": "micromacro.cli.export",
    "figures": "micromacro.cli.figures",
    "compare": "micromacro.cli.compare",
    "run": "micromacro.cli.run",
    "robots": "micromacro.cli.robots",
    "design": "micromacro.cli.design",
}


def get_argument_parser() -> argparse.ArgumentParser:
    """The top-level parser of ``micromacro`` with every sub-command (the docs' CLI reference
    is generated from it)."""
    parser = argparse.ArgumentParser(
        prog="micromacro", description="Flexible micro-macro manipulators: model, control, simulate, view."
    )
    parser.add_argument("--version", action="version", version=f"micromacro {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    done: set[str] = set()
    for module in COMMANDS.values():
        if module in done:
            continue
        done.add(module)
        importlib.import_module(module).add_parser(sub)
    for name in registry.plugin_commands():  # other packages' commands (not the core's own names)
        if name not in COMMANDS:
            registry.add_plugin(sub, name)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok or as expected, 1 a case failed, 2 bad
    input, or a file that cannot be read or written; 130 interrupted), with or without ``--json``
    (docs/cli.md)."""
    parser = get_argument_parser()
    args = parser.parse_args(argv)
    log = logging.getLogger("micromacro")  # the library's notices (e.g. a first-run compilation) on stderr
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("micromacro: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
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
