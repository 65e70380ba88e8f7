"""``micromacro export RESULT.npz [-o OUT.csv] [--force]``: a result's arrays as one table
(:meth:`~micromacro.results.result.SimulationResult.to_dataframe`), for plotting of your own. The
table goes to ``OUT.csv`` (default: ``RESULT.csv`` beside the result), written atomically as CSV
(the one format so far); an existing file is replaced only with ``--force``, the result's own
files never. ``--csv [OUT.csv]`` is the older spelling (kept)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_command, add_force, add_out, info


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "export",
        help="write a result's arrays as a table (CSV) for your own plotting",
        examples=[
            ("micromacro export results/fig3a.npz", "results/fig3a.csv: one row per output time"),
            ("micromacro export results/fig3a.npz -o fig3a-table.csv --force", "to another file, replacing it"),
        ],
    )
    p.add_argument("result", help="a result .npz written by reproduce, simulate or SimulationResult.save")
    add_out(
        p,
        metavar="OUT.csv",
        help="the CSV file: one row per output time, one column per array entry (default: RESULT.csv)",
    )
    p.add_argument("--csv", nargs="?", const="", metavar="OUT.csv", help=argparse.SUPPRESS)  # the older spelling
    add_force(p, "OUT.csv")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exceptions import ParameterError
    from ..files import check_output_file, write_atomic
    from ..results.result import SimulationResult

    if args.out is not None and args.csv:
        raise ParameterError(f"-o {args.out} and --csv {args.csv}: give the file once (-o OUT.csv)", name="--out")
    option = "--csv" if args.csv else "-o"
    source = Path(args.result)
    given = args.out or args.csv
    out = Path(given) if given else source.with_suffix(".csv")
    if out.suffix.lower() in (".npz", ".json") and out.with_suffix("") == source.with_suffix(""):
        raise ParameterError(f"{option} {out} is one of the result's own files; write to another file", name=option)
    check_output_file(out, option, args.force, source=source)  # before reading: fail fast
    result = SimulationResult.load(source)
    df = result.to_dataframe()
    write_atomic(out, df.to_csv(index=False, float_format="%.10g").encode())
    info(args, f"wrote {out}: {len(df)} rows x {len(df.columns)} columns (units: SimulationResult.to_dataframe)")
    return 0
