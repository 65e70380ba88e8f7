"""``micromacro compare [CASE ...] [--json]``: the gravity-compensation methods side by side;
``micromacro compare --controllers paper,pd,... CASE``: the paper's controller and the baselines on
the same plant, path and task at one control rate (:mod:`micromacro.studies.controller_comparison`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .common import add_command, add_out, load_scenario

# the options of --controllers only (None: not given) -> compare_controllers' keyword
CONTROLLER_OPTIONS = {
    "plant": "plant",
    "rate": "rate_hz",
    "delay_samples": "delay_samples",
    "settle": "settle",
    "tolerance": "tolerance",
    "nominal_modes": "nominal_modes",
    "nominal_shape": "nominal_shape",
    "set": "values",
    "out": None,
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "compare",
        help="compare the gravity compensations (paper's two-run G, integral action, adaptive estimate) on fig6a/b, "
        "or with --controllers the paper's controller and the baselines on one plant at one rate",
        examples=[
            ("micromacro compare", "the gravity compensations on fig6a, fig6b and their variants: one table"),
            ("micromacro compare --controllers paper,pd,lqr fig3a -o plots", "three controllers on fig3a; "
             "plots/fig3a-controllers.png"),
            ("micromacro compare --sweep sweeps/a sweeps/b", "the fraction of grid points reaching 1e-4 m"),
        ],
    )  # fmt: skip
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
    g = p.add_argument_group("controllers (--controllers)")
    g.add_argument(
        "--controllers",
        metavar="LIST",
        help="instead: run these controllers on each CASE, comma-separated: paper (the paper's constraint "
        "controller), pd (joint PD), computed-torque, damping, shaped, composite, lqr; 'all' for every one",
    )
    g.add_argument("--plant", choices=("case", "converged"), help="the plant: the case's own or converged (default)")
    g.add_argument("--rate", type=float, metavar="HZ", help="the control rate [Hz] (default 1000)")
    g.add_argument(
        "--delay-samples", type=int, metavar="K", help="the delay from a sample to its torque [periods] (default 1)"
    )
    g.add_argument("--settle", type=float, metavar="S", help="[s] simulated after the path's motion (default 2)")
    g.add_argument("--tolerance", type=float, metavar="M", help="the settle band of the path error [m] (default 1e-4)")
    g.add_argument("--nominal-modes", type=int, metavar="N", help="the controllers' model: N modes per flexible link")
    g.add_argument(
        "--nominal-shape", metavar="SHAPE", help="the controllers' model's mode shape: clamped-free or clamped-mass"
    )
    g.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="a scenario parameter for every controller, e.g. armature=5 [kg m^2] (repeatable; the names of "
        "micromacro sweep --vary)",
    )
    add_out(g, metavar="DIR", help="write each case's plot there as <case>-controllers.png (replaced)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exceptions import ParameterError

    given = [f"--{k.replace('_', '-')}" for k in CONTROLLER_OPTIONS if getattr(args, k) is not None]
    if args.controllers is not None:
        if args.sweep:
            raise ParameterError("--controllers and --sweep are two different comparisons: give one", name="--sweep")
        return run_controllers(args)
    if given:
        raise ParameterError(f"{given[0]} is an option of --controllers: add --controllers LIST", name=given[0])

    from ..studies.comparison import CASES, compare, sweep_fractions, table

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
        load_scenario(case).preflight()  # fails fast on an unknown case or a name the robot lacks
    rows = compare(cases)
    if args.json:
        print(json.dumps({"rows": rows}, indent=2, sort_keys=True))
    else:
        print(table(rows))
    return 0 if all(r.get("status") == "ok" for r in rows) else 1


def run_controllers(args: argparse.Namespace) -> int:
    """``--controllers``: each case's rows (a table, or JSON with ``--json``); each case's plot
    into ``--out``. 0 when every run ended ``ok``, else 1."""
    from pathlib import Path

    from ..exceptions import ParameterError
    from ..files import check_output_dir
    from ..studies import controller_comparison as cc

    options = {key: getattr(args, k) for k, key in CONTROLLER_OPTIONS.items() if key and getattr(args, k) is not None}
    names = [k.strip() for k in str(args.controllers).split(",") if k.strip()]
    kinds = cc.check_kinds(list(cc.CONTROLLERS) if names == ["all"] else names)
    if not args.cases:
        raise ParameterError("--controllers needs a CASE (a case name or a scenario .toml file)", name="cases")
    if "values" in options:
        options["values"] = _values(options["values"])
    out = None if args.out is None else check_output_dir(args.out, "--out")
    for case in args.cases:
        load_scenario(case).preflight()  # fails fast on an unknown case or a name the robot lacks
    rows: list[dict[str, object]] = []
    for case in args.cases:
        case_rows = cc.compare_controllers(case, kinds, **options)
        if out is not None:
            name = str(case_rows[0]["case"])
            cc.plot(case_rows, Path(out) / f"{name}-controllers.png", title=_title(case_rows[0]))
        rows += case_rows
    if args.json:
        print(json.dumps({"rows": cc.json_rows(rows)}, indent=2, sort_keys=True))
    else:
        print(cc.table(rows))
    return 0 if all(r["status"] == "ok" for r in rows) else 1


def _values(items: list[str]) -> dict[str, float]:
    """NAME=VALUE items of --set as a dict (:class:`ParameterError` naming a malformed one)."""
    from ..exceptions import ParameterError

    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not (sep and name.strip()):
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(
                f"--set {item!r}: give NAME=VALUE with a number, e.g. --set armature=5", name="--set", value=item
            ) from None
    return out


def _title(r: dict[str, Any]) -> str:
    """The plot's title of one case's comparison (``r``: a row of the controller comparison, its
    values from JSON)."""
    values = r.get("values")
    changed = ", ".join(f"{k} = {v:g}" for k, v in values.items()) if isinstance(values, dict) else ""
    return (
        f"{r['case']}{f' ({changed})' if changed else ''} on the {r['plant']} plant, model {r['nominal']}: "
        f"{float(r['rate_hz']):g} Hz, {r['delay_samples']} sample(s) of delay"
    )
