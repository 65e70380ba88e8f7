"""``micromacro robots [--json] [--refresh]``: the robots of ``example-robot-data`` (name, movable
joints, the gripper joints locked by default, the default end-effector, whether it loads).

Loading every robot takes tens of seconds, so the table is cached in
``cache_dir()/robots-<example-robot-data version>.json``
(:func:`micromacro.model.example_robots.cache_dir`) and the later calls only read it;
``--refresh`` builds it again. The command says how long the table took and where it came from.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from .common import add_command, info


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "robots",
        help="list the robots of example-robot-data: name, joints, whether it loads (cached)",
        description="List the robots of example-robot-data (load one as example-robot-data:<name>).",
        examples=[
            ("micromacro robots", "the table (read from the cache after the first call)"),
            ("micromacro inspect example-robot-data:ur10", "then: one of them, its link lengths and joint offsets"),
        ],
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--refresh", action="store_true", help="load every robot again instead of reading the cache")
    p.set_defaults(func=run)


def table(refresh: bool = False) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """(one row per robot name, how it was made: ``cached``, ``seconds``, ``cache``).

    A row: ``name``, ``file`` (below the package's ``robots/``), ``joints`` (movable joints in
    the file), ``locked_by_default`` (gripper joints), ``actuated`` (rigid joints left),
    ``end_effector`` (the default frame), ``loads`` (bool) and ``error`` (why not, one line)."""
    import time

    from ..model.example_robots import available_robots, cache_dir, data_dir, data_version

    start = time.perf_counter()
    cache = cache_dir() / f"robots-{data_version()}.json"
    robots = available_robots()
    if not refresh and cache.is_file():
        try:
            rows = json.loads(cache.read_text())
            if sorted(r["name"] for r in rows) == sorted(robots):
                return rows, {"cached": True, "seconds": time.perf_counter() - start, "cache": str(cache)}
        except (ValueError, KeyError, TypeError):
            pass  # a damaged cache is rebuilt
    from ..files import write_atomic
    from ..model.frames import movable_joints
    from ..model.robot import load_robot  # Pinocchio: only when the robots are loaded
    from ..model.urdf import parse_urdf

    base = data_dir() / "robots"
    by_file: dict[str, dict[str, Any]] = {}
    rows = []
    for name, path in robots.items():
        key = str(path)
        if key not in by_file:
            row: dict[str, Any] = {"file": str(path.relative_to(base))}
            try:
                row["joints"] = len(movable_joints(parse_urdf(path).getroot()))
                robot = load_robot(f"example-robot-data:{name}", rigid=True)
                row.update(
                    loads=True,
                    error="",
                    actuated=robot.n_rigid,
                    locked_by_default=robot.locked_by_default,
                    end_effector=robot.end_effector_frame,
                )
            except Exception as e:  # any failure of a third-party file is a row, not a crash
                row.update(loads=False, error=" ".join(f"{type(e).__name__}: {e}".split())[:200])
                row.setdefault("joints", None)
            by_file[key] = row
        rows.append({"name": name, **by_file[key]})
    try:
        write_atomic(cache, json.dumps(rows, indent=1).encode())
    except OSError:
        pass  # not writable: the next call loads them again
    return rows, {"cached": False, "seconds": time.perf_counter() - start, "cache": str(cache)}


def run(args: argparse.Namespace) -> int:
    import logging

    log = logging.getLogger("micromacro")
    level = log.level
    log.setLevel(logging.WARNING)  # one "locked by default" notice per gripper robot would drown the table
    try:
        rows, how = table(refresh=args.refresh)
    finally:
        log.setLevel(level)
    if args.json:
        print(json.dumps({"robots": rows, **how}, indent=2))
        return 0
    print(f"{'name':36s} {'joints':>6s} {'loads':5s}  end-effector / locked gripper joints / error")
    for r in rows:
        if r["loads"]:
            names = r["locked_by_default"]
            shown = ", ".join(names[:3]) + (f", ... ({len(names)} joints)" if len(names) > 3 else "")
            locked = f"  (locked: {shown})" if names else ""
            print(f"{r['name']:36s} {r['joints']!s:>6s} {'yes':5s}  {r['end_effector']}{locked}")
        else:
            print(f"{r['name']:36s} {r['joints']!s:>6s} {'no':5s}  {r['error']}")
    src = f"read from the cache {how['cache']}" if how["cached"] else f"loaded every robot, cached in {how['cache']}"
    info(args, f"\n{len(rows)} robots in {how['seconds']:.2f} s ({src}); load one as example-robot-data:<name>")
    return 0
