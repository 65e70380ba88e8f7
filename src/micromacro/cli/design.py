"""``micromacro design CASE --rate HZ [--delay-samples K] [-o FILE] [--force]``: gains for the rate a
controller has (:mod:`micromacro.studies.design`): the error gains and the macro PD of the family
whose sampled loop holds at that rate with that delay and gives the smallest peak path error,
written as a scenario; or the statement that none in the family holds (exit 1)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import add_command, add_force, add_out, info, load_scenario, out_option


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "design",
        help="choose the error gains and the macro PD for a controller's rate and delay; write the scenario",
        examples=[
            ("micromacro design fig6a --rate 500", "fig6a-500hz.toml here (then: micromacro run fig6a-500hz.toml)"),
            ("micromacro design fig6a --rate 200 --delay-samples 1 --table -o slow.toml --force",
             "every candidate as a table; the design written to slow.toml, replacing it"),
        ],
    )  # fmt: skip
    p.add_argument("case", help="a shipped case name or a scenario .toml file")
    p.add_argument("--rate", type=float, required=True, metavar="HZ", help="the controller's rate [Hz]")
    p.add_argument("--delay-samples", type=int, default=0, metavar="K", help="whole samples of delay (default 0)")
    p.add_argument(
        "--plant",
        choices=("case", "converged"),
        default="case",
        help="the actual robot: the case's own [plant] (default) or the converged plant",
    )
    p.add_argument("--nominal-modes", type=int, metavar="N", help="the controller model's modes per flexible link")
    p.add_argument(
        "--nominal-shape", choices=("clamped-free", "clamped-mass"), help="the controller model's mode shapes"
    )
    p.add_argument(
        "--literal",
        action="store_true",
        help="the literal test: every eigenvalue of the sampled loop within radius 0.95 (unreachable: "
        "docs/controllers.md)",
    )
    add_out(p, metavar="FILE", help="the designed scenario (default: CASE-RATEhz.toml here)")
    add_force(p, "FILE")
    p.add_argument("--table", action="store_true", help="also print every candidate as a markdown table")
    p.add_argument("--json", action="store_true", help="print the design as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from ..exceptions import ParameterError
    from ..files import check_output_file
    from ..studies import design as dz

    if args.nominal_modes is not None and args.nominal_modes < 1:
        raise ParameterError(f"--nominal-modes must be >= 1, got {args.nominal_modes}", name="nominal_modes")
    sc = load_scenario(args.case)
    sc.preflight()  # names against the robot: exit 2 before any work
    if sc.kind != "constraint":
        raise ParameterError(
            f"{sc.name}: design chooses the paper controller's gains; [controller] kind = {sc.kind!r}", name="case"
        )
    if args.plant == "converged":
        sc = sc.on_converged_plant()
    nominal = {k: v for k, v in (("modes", args.nominal_modes), ("shape", args.nominal_shape)) if v is not None}
    if nominal:
        sc = dz.copy_with(sc, nominal=nominal)
    target = Path(args.out) if args.out else Path(f"{sc.name}-{args.rate:g}hz.toml")
    check_output_file(target, out_option(args), args.force, source=sc.source)  # before the design's runs
    d = dz.design(sc, args.rate, args.delay_samples, literal=args.literal)
    out = None
    if d.chosen is not None:
        out = dz.write(d, target)
    if args.json:
        print(json.dumps({
            "case": d.case, "rate_hz": d.rate_hz, "delay_samples": d.delay_samples, "literal": d.literal,
            "statement": d.statement(), "scenario": None if out is None else str(out),
            "chosen": None if d.chosen is None else dataclasses.asdict(d.chosen),
            "candidates": [dataclasses.asdict(c) for c in d.candidates],
        }, indent=2))  # fmt: skip
    else:
        if args.table:
            print(dz.table(d))
        print(d.statement())
        if out is not None:
            info(args, f"wrote {out}: micromacro run {out}")
    return 0 if d.chosen is not None else 1
