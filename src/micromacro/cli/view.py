"""``micromacro view RESULT.npz [--html OUT.html]``: the browser viewer (micromacro.viz)."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("view", help="animate a simulation result in the browser (meshcat)")
    p.add_argument("result", help="a result .npz written by simulate / reproduce")
    p.add_argument("--html", metavar="OUT.html", help="write one self-contained HTML file instead of serving")
    p.add_argument("--port", type=int, default=None, help="port of the meshcat server (default: a free one)")
    p.add_argument("--magnify", type=float, default=None, help="deflection magnification factor (default: automatic)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from micromacro.viz.command import view_result  # the viewer package, imported only here

    return view_result(args.result, html=args.html, port=args.port, magnify=args.magnify)
