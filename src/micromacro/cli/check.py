"""``micromacro check FILE_OR_CASE [--json]``: a scenario's feasibility before its run, in about a
second and without any simulation (:func:`micromacro.studies.feasibility.check_feasibility`): the
names the file gives against the robot (:meth:`Scenario.preflight`), the start pose within the
joint limits, every path point within the arm's reach, the rigid reference solvable and within the
joint limits. Prints the checks passed with their margins (exit status 0); a scenario that cannot
run exits with status 2 and one line naming the keys to change and the direction that helps."""

from __future__ import annotations

import argparse
import json
import math

from .common import add_command, load_scenario


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = add_command(
        sub,
        "check",
        help="check a scenario before its run: start pose, reach and joint limits along the path (no simulation)",
        examples=[
            ("micromacro check fig3a", "a shipped case: the checks passed and their margins"),
            (
                "micromacro check xarm-tool.toml",
                "a scenario file; a path out of reach exits 2 naming the key to change (e.g. [path] radius smaller)",
            ),
            ("micromacro check my.toml --json", "the checks as one JSON object"),
        ],
        description="Check a scenario before its run, without any simulation: the names it gives against the "
        "robot, the start pose within the joint limits, every path point within the arm's reach, the rigid "
        "reference solvable there with the micro joints at their reference angles and within the joint limits. "
        "Exit status 0 when feasible, 2 with one line naming the keys to change otherwise.",
    )
    p.add_argument("scenario", help="a scenario .toml file (or a shipped case name)")
    p.add_argument("--json", action="store_true", help="print the checks as one JSON object on stdout")
    p.set_defaults(func=check)


def check(args: argparse.Namespace) -> int:
    """Run ``micromacro check``; returns 0 (feasible). An infeasible scenario raises the one-line
    :class:`~micromacro.exceptions.ScenarioError` that :func:`micromacro.cli.main` prints (status 2)."""
    from ..studies.feasibility import check_feasibility

    sc = load_scenario(args.scenario)  # a missing file says so
    sc.preflight()  # the names against the robot (one line naming the key)
    report = check_feasibility(sc)
    if args.json:
        print(
            json.dumps(
                {
                    "scenario": report.scenario,
                    "source": report.source,
                    "kind": report.kind,
                    "feasible": True,
                    "points": report.points,
                    "seconds": report.seconds,
                    "checks": [
                        {
                            "name": c.name,
                            "margin": c.margin if math.isfinite(c.margin) else None,  # None: nothing to limit it
                            "unit": c.unit,
                            "detail": c.detail,
                        }
                        for c in report.checks
                    ],
                    "warnings": list(report.warnings),
                }
            )
        )
    elif getattr(args, "quiet", False):
        print(str(report).splitlines()[0])
        for w in report.warnings:
            print(f"  warning: {w}")
    else:
        print(report)
    return 0
