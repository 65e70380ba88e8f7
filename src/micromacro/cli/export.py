"""``micromacro export RESULT.npz --csv [OUT.csv] [--force]``: a result's arrays as one table
(:meth:`~micromacro.results.result.SimulationResult.to_dataframe`), for plotting of your own. The
table goes to ``OUT.csv`` (default: ``RESULT.csv`` beside the result), written atomically; an
existing file is replaced only with ``--force``, the result's own files never."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("export", help="write a result's arrays as a table (CSV) for your own plotting")
    p.add_argument("result", help="a result .npz written by reproduce, simulate or SimulationResult.save")
    p.add_argument(
        "--csv",
        nargs="?",
        const="",
        metavar="OUT.csv",
        help="write CSV: one row per output time, one column per array entry (default file: RESULT.csv)",
    )
    p.add_argument("--force", action="store_true", help="replace OUT.csv if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exceptions import ParameterError
    from ..files import check_output_file, write_atomic
    from ..results.result import SimulationResult

    if args.csv is None:
        raise ParameterError("choose the output format: --csv [OUT.csv] (the only format so far)", name="--csv")
    source = Path(args.result)
    out = Path(args.csv) if args.csv else source.with_suffix(".csv")
    if out.suffix.lower() in (".npz", ".json") and out.with_suffix("") == source.with_suffix(""):
        raise ParameterError(f"--csv {out} is one of the result's own files; write to another file", name="--csv")
    check_output_file(out, "--csv", args.force, source=source)  # before reading: fail fast
    result = SimulationResult.load(source)
    df = result.to_dataframe()
    write_atomic(out, df.to_csv(index=False, float_format="%.10g").encode())
    print(f"wrote {out}: {len(df)} rows x {len(df.columns)} columns (units: SimulationResult.to_dataframe)")
    return 0
