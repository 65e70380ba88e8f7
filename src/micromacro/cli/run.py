"""``micromacro run FILE.toml [--out DIR] [--json]``: run one scenario file (or shipped case) and
write its results, as ``micromacro reproduce`` does for several; first prints what the scenario
derived from the robot (constraint joints, micro posture, path) unless ``--json``."""

from __future__ import annotations

import argparse
import math


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run one scenario file and write its results and figure")
    p.add_argument("scenario", help="a scenario .toml file (or a shipped case name)")
    p.add_argument("--out", default="results", help="output directory (default: results/)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    from .reproduce import add_plant_option

    add_plant_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.scenarios import Scenario
    from . import reproduce

    sc = Scenario.load(args.scenario)  # fails fast with a one-line error
    sc.preflight()  # the names against the robot, with or without --json: exit 2 before any run
    if not args.json and sc.kind != "constraint":
        print(f"{sc.name}: [controller] kind = {sc.kind}, the plant run once over [run] t_final")
    elif not args.json:
        nominal = sc.nominal_robot()
        cfg = sc.controller_config(nominal)
        locked = ", ".join(f"{k} = {v:g}" for k, v in nominal.locked_joints.items()) or "none"
        print(f"{sc.name}: robot {nominal.name}, end-effector {nominal.end_effector_frame}, locked joints: {locked}")
        print(
            f"  constraint joints {', '.join(cfg.constraint_joints)} at "
            f"{', '.join(f'{math.degrees(a):.1f}' for a in cfg.micro_angles)} deg; path {sc.path(nominal)}"
        )
    return reproduce.run(
        argparse.Namespace(cases=[args.scenario], out=args.out, json=args.json, view=False, plant=args.plant)
    )
