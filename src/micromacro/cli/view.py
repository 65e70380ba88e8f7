"""``micromacro view RESULT.npz [--html OUT.html] [--port P] [--magnify K]``: the browser viewer.

The command belongs to the viewer (``micromacro.viz``), which registers it in the entry-point
group :data:`micromacro.cli.registry.GROUP`; this module plugs it in (the core never imports the
viewer), or, when the viewer is not installed, a ``view`` command that says so in one line.
"""

from __future__ import annotations

import argparse
import os

from . import registry

NAME = "view"
MISSING = (
    f"the viewer is not installed: no {NAME!r} command in the entry-point group {registry.GROUP} "
    "(install micromacro with its viewer: pip install -e .)"
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    if not registry.add_plugin(sub, NAME):
        registry.add_unavailable(
            sub, NAME, MISSING, summary="animate a simulation result in the browser (not installed)"
        )


def view(result: str | os.PathLike[str]) -> int:
    """Show the result file ``result`` as ``micromacro view RESULT`` does (``reproduce --view``);
    returns the command's exit status. Raises what the command raises (a ``MicromacroError``
    when the viewer is missing or cannot show the file)."""
    parser = argparse.ArgumentParser(prog="micromacro")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([NAME, os.fspath(result)])
    return int(args.func(args) or 0)
