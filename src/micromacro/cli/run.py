"""``micromacro run FILE.toml [-o DIR] [--json]``: run one scenario file (or shipped case) and
write its results, as ``micromacro reproduce`` does for several; first prints what the scenario
derived from the robot (constraint joints, micro posture, path) unless ``--json``."""

from __future__ import annotations

import argparse
import math

from .common import add_command, info, load_scenario
from .reproduce import add_output_dir, add_plant_option


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "run",
        help="run one scenario file and write its results and figure",
        examples=[
            ("micromacro run xarm-tool.toml -o results", "a scenario file: results/xarm-tool.npz, .json and .png"),
            ("micromacro run fig3a", "a shipped case by name, into results/"),
            ("micromacro run my.toml --plant converged --json", "on the converged plant; the summary as JSON"),
        ],
        description="Run one scenario file (or shipped case) and write its results and figure; first print what "
        "the scenario derived from the robot (constraint joints, micro posture, path) unless --json.",
    )
    p.add_argument("scenario", help="a scenario .toml file (or a shipped case name)")
    add_output_dir(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    add_plant_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..model.inspection import locked_in_file
    from ..studies.feasibility import check_feasibility
    from . import reproduce

    sc = load_scenario(args.scenario)  # fails fast with a one-line error (a missing file: "not found")
    sc.preflight()  # the names against the robot, with or without --json: exit 2 before any run
    check_feasibility(sc)  # the start pose, the reach along the path, the limits: before any compilation
    if not args.json and sc.kind != "constraint":
        info(args, f"{sc.name}: [controller] kind = {sc.kind}, the plant run once over [run] t_final")
    elif not args.json:
        nominal = sc.nominal_robot()
        cfg = sc.controller_config(nominal)
        # joints locked when loaded ([nominal] locked_joints, grippers), and those the file fixes (flexify --lock)
        locks = [f"{k} = {v:g}" for k, v in nominal.locked_joints.items()]
        in_file = locked_in_file(nominal.source_xml)
        locks += [f"{k} = {v:g} (fixed in the file)" for k, v in in_file.items() if k not in nominal.locked_joints]
        info(
            args,
            f"{sc.name}: robot {nominal.name}, end-effector {nominal.end_effector_frame}, "
            f"locked joints: {', '.join(locks) or 'none'}",
            f"  constraint joints {', '.join(cfg.constraint_joints)} at "
            f"{', '.join(f'{math.degrees(a):.1f}' for a in cfg.micro_angles)} deg; path {sc.path(nominal)}",
        )
    return reproduce.run_cases(args, [sc], "run")
