"""The viewer's ``micromacro view RESULT.npz [-o OUT.html [--force]] [--host H] [--port P] [--magnify K]``.

The core's command line finds :func:`add_parser` through the entry point ``view`` of the group
``micromacro.commands`` (``pyproject.toml``). Building the parser imports nothing heavy: meshcat
and the scene are imported when the command runs.
"""

from __future__ import annotations

import argparse

from micromacro.cli.common import add_command, add_force, add_out


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "view",
        help="animate a simulation result in the browser (meshcat)",
        examples=[
            ("micromacro view results/fig3a.npz", "served on this machine until Ctrl-C (the URL is printed)"),
            ("micromacro view results/fig3a.npz -o fig3a.html --magnify 20", "one self-contained HTML file"),
        ],
    )
    p.add_argument("result", help="a result .npz written by simulate / reproduce")
    add_out(p, metavar="OUT.html", help="write one self-contained HTML file instead of serving", aliases=("--html",))
    add_force(p, "OUT.html")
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
    from micromacro.files import check_output_file

    from .command import view_result

    if args.out is not None:  # named as given (-o, --out or the older --html) before any work
        check_output_file(args.out, args.out_option, args.force, source=args.result)
    return view_result(
        args.result, html=args.out, port=args.port, magnify=args.magnify, host=args.host, force=args.force
    )
