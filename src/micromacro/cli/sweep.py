"""``micromacro sweep SCENARIO --vary NAME=LO:HI:N [--vary ...] -o DIR``: a parameter sweep
or Monte Carlo study of a scenario on Dask (see :mod:`micromacro.studies.sweep`)."""

from __future__ import annotations

import argparse
import json
import sys

from .common import add_command, add_out, info, quiet, required_group


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "sweep",
        help="run a scenario over a grid or random samples of parameters, on a local or existing Dask cluster",
        examples=[
            (
                "micromacro sweep fig6a --vary payload_mass=8:14:4 --vary kp=50:150:3 -o sweep-fig6a",
                "a 4 x 3 grid on a local cluster",
            ),
            (
                "micromacro sweep fig6a --vary payload_mass=8:14 --samples 20 --seed 1 -o mc",
                "20 random points in the box",
            ),
            (
                "micromacro sweep fig6a --vary payload_mass=8:14:4 --vary kp=50:150:3 -o sweep-fig6a --resume",
                "continue an interrupted sweep: only its missing points",
            ),
        ],
        description=(
            "Run a scenario's whole procedure at every point of a grid (the product of the --vary ranges) "
            "or at --samples random points in their box, on Dask: a local cluster of process workers by "
            "default, or the cluster of --scheduler. Writes DIR/sweep.json (the arguments), "
            "DIR/checkpoints/ (one file per finished point), DIR/sweep.parquet and DIR/sweep.png. "
            "An existing DIR is refused unless it is empty, or holds this very sweep and --resume is given."
        ),
    )
    p.add_argument("scenario", help="a case name (e.g. fig6a) or a scenario .toml file")
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME=LO:HI:N",
        help="a varied parameter: N values np.linspace(LO, HI, N) (with --samples: NAME=LO:HI, N ignored); "
        "repeat for a grid",
    )
    p.add_argument("--samples", type=int, metavar="K", help="K points drawn uniformly in the box instead of a grid")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the samples, 0 <= S < 2**32 (default 0)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://HOST:PORT) instead of a local cluster",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=10.0,  # [s] studies.sweep.DEFAULT_TIMEOUT (not imported: building the parser stays light)
        metavar="SECONDS",
        help="how long to try to reach --scheduler (default 10 s)",
    )
    p.add_argument("--workers", type=int, metavar="W", help="local cluster size (default: one per core)")
    req = required_group(p)
    add_out(req, metavar="DIR", help="output directory (new, empty, or this very sweep's with --resume)",
            required=True)  # fmt: skip
    p.add_argument("--resume", action="store_true", help="continue the sweep in DIR: run only its missing points")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object (no progress bar)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exceptions import SweepError
    from ..files import check_output_dir
    from ..studies.sweep import check_seed, sweep  # looked up when the command runs (tests replace sweep)

    if args.scheduler is not None and args.workers is not None:
        raise SweepError(
            "--workers sets the size of the local cluster; it cannot be used with --scheduler", argument="--workers"
        )
    if not args.vary:
        raise SweepError("nothing to vary: give at least one --vary NAME=LO:HI:N", argument="--vary")
    check_seed(args.seed)
    check_output_dir(args.out, "--out")  # before the cluster starts, not when the first point is written
    try:
        res = sweep(
            args.scenario,
            args.vary,
            samples=args.samples,
            seed=args.seed,
            client=args.scheduler,
            out=args.out,
            resume=args.resume,
            workers=args.workers,
            progress=not (args.json or quiet(args)),
            timeout=args.timeout,
        )
    except KeyboardInterrupt:
        print(
            f"micromacro sweep: the finished points are in {args.out}/checkpoints; "
            "rerun the same command with --resume to continue",
            file=sys.stderr,
        )
        raise
    s = res.summary
    status = 1 if s.get("all_failed") else 0  # every point failed: the sweep failed
    if status:
        first = res.table["message"].iloc[0] if len(res.table) else ""
        print(f"micromacro sweep: every point failed (first: {first})", file=sys.stderr)
    if args.json:
        print(json.dumps(s, sort_keys=True))
        return status
    counts = s["statuses"]  # status -> number of points
    statuses = ", ".join(f"{n} {k}" for k, n in counts.items()) if isinstance(counts, dict) else ""
    print(f"{s['points']} points ({statuses}); ran {s['ran']}, resumed {s['resumed']}")  # the result: not quiet
    if s["median_final_error_m"] is not None:
        print(
            f"final error over the ok points: median {s['median_final_error_m']:.3e} m, "
            f"worst {s['worst_final_error_m']:.3e} m"
        )
    info(args, f"wrote {args.out}/sweep.parquet and {args.out}/sweep.png")
    return status
