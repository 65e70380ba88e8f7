"""The viewer's ``micromacro view RESULT.npz [--html OUT.html [--force]] [--host H] [--port P] [--magnify K]``.

The core's command line finds :func:`add_parser` through the entry point ``view`` of the group
``micromacro.commands`` (``pyproject.toml``). Building the parser imports nothing heavy: meshcat
and the scene are imported when the command runs.
"""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("view", help="animate a simulation result in the browser (meshcat)")
    p.add_argument("result", help="a result .npz written by simulate / reproduce")
    p.add_argument("--html", metavar="OUT.html", help="write one self-contained HTML file instead of serving")
    p.add_argument("--force", action="store_true", help="with --html: replace OUT.html if it exists")
    p.add_argument(
        "--host",
        default="127.0.0.1",  # micromacro.viz.server.DEFAULT_HOST (not imported: building the parser stays light)
        help="address the server listens on (default 127.0.0.1: this machine only; 0.0.0.0: every interface, "
        "the page is then visible to others on the network)",
    )
    p.add_argument("--port", type=int, default=None, help="port of the meshcat server (default: a free one)")
    p.add_argument("--magnify", type=float, default=None, help="deflection magnification factor (default: automatic)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .command import view_result

    return view_result(
        args.result, html=args.html, port=args.port, magnify=args.magnify, host=args.host, force=args.force
    )
