"""``micromacro expand IN.urdf -o OUT.urdf [--force] [--lock JOINT=VALUE ...]``: write the
expanded rigid-segment URDF (an existing ``OUT`` is replaced only with ``--force``, the input
never)."""

from __future__ import annotations

import argparse

from .common import add_command, add_force, add_out, info, out_option, required_group


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "expand",
        help="write the expanded rigid-segment URDF of a flexible robot",
        examples=[
            ("micromacro expand xarm7_flex.urdf -o xarm7_segments.urdf", "the segments as joints, for other tools"),
            ("micromacro expand models/micro_macro_4link.urdf --segments 16 -o four_link_16.urdf --force",
             "16 segments per link, replacing an older file"),
        ],
    )  # fmt: skip
    p.add_argument("urdf", help="URDF with <flexible> links (or example-robot-data:<name>)")
    req = required_group(p)
    add_out(req, metavar="OUT.urdf", help="where to write the expanded URDF", required=True,
            aliases=("--output",))  # fmt: skip
    add_force(p, "OUT.urdf")
    p.add_argument("--modes", type=int, help="override every flexible link's number of modes")
    p.add_argument("--shape", choices=["clamped-free", "clamped-mass"], help="override every link's mode shape")
    p.add_argument("--segments", type=int, help="override the number of segments")
    p.add_argument("--no-mimic", action="store_true", help="do not write <mimic> tags")
    from .flexify import add_lock_option

    add_lock_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..files import check_output_file, write_atomic
    from ..model.robot import load_robot
    from .flexify import parse_locks
    from .sources import source_path

    check_output_file(args.out, out_option(args), args.force, source=source_path(args.urdf))
    robot = load_robot(
        args.urdf, modes=args.modes, shape=args.shape, segments=args.segments, locked_joints=parse_locks(args.lock)
    )
    write_atomic(args.out, robot.expanded_urdf(mimic=not args.no_mimic).encode())
    n_joints = robot.model.njoints - 1
    virtual = n_joints - robot.n_rigid
    info(
        args,
        f"wrote {args.out}: {n_joints} joints ({robot.n_rigid} rigid, {virtual} virtual)",
        f"coordinates: {', '.join(robot.coordinate_names)}",
    )
    if robot.locked_joints:
        info(args, f"locked joints: {', '.join(f'{k} = {v:g}' for k, v in robot.locked_joints.items())}")
    return 0
