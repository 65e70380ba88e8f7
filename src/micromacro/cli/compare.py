"""``micromacro compare [CASE ...] [--json]``: the gravity-compensation methods side by side."""

from __future__ import annotations

import argparse
import json


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "compare",
        help="compare the gravity compensations (paper's two-run G, integral action, adaptive estimate) on fig6a/b",
    )
    p.add_argument(
        "cases", nargs="*", help="case names or scenario .toml files (default: fig6a, fig6b and the new ones)"
    )
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object on stdout")
    p.add_argument(
        "--sweep",
        nargs="+",
        metavar="DIR",
        help="instead: the fraction of grid points reaching 1e-4 m at the final point in each sweep "
        "directory (on the points they share)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.comparison import CASES, compare, sweep_fractions, table
    from ..studies.scenarios import Scenario

    if args.sweep:
        fractions = sweep_fractions(args.sweep)
        if args.json:
            print(json.dumps({"sweeps": fractions}, indent=2, sort_keys=True))
        else:
            print("| sweep | points | ok | reach 1e-4 m at the final point | fraction |")
            print("|---|---|---|---|---|")
            for f in fractions:
                print(f"| {f['sweep']} | {f['points']} | {f['ok']} | {f['reached']} | {f['fraction']:.2f} |")
        return 0

    cases = args.cases or list(CASES)
    for case in cases:
        Scenario.load(case).preflight()  # fails fast on an unknown case or a name the robot lacks
    rows = compare(cases)
    if args.json:
        print(json.dumps({"rows": rows}, indent=2, sort_keys=True))
    else:
        print(table(rows))
    return 0 if all(r.get("status") == "ok" for r in rows) else 1
