"""``micromacro figures [--results DIR] [-o DIR] [--pairs a b]``: the paper's comparison
figure of each case pair, Figs. 4, 5 and 6 overlaid (:func:`~micromacro.results.plots.plot_overlay`),
from the results ``micromacro reproduce`` wrote (``DIR/fig4a.npz``, ``fig5a.npz``, ``fig6a.npz``;
the same for b). Writes ``OUT/overlay-a.png`` and ``OUT/overlay-b.png``."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_command, add_out, info

PAIRS = ("a", "b")
STAGES = (  # (case prefix, label) in drawing order
    ("fig4", "Fig. 4: no compensation"),
    ("fig5", "Fig. 5: G1 = M' kp delta_st (18)"),
    ("fig6", "Fig. 6: G2 = G1 + M' kp delta_ss (19)"),
)
WHAT = {"a": "payload 13 kg vs 10 kg", "b": "link 1 1.05 m vs 1.00 m"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "figures",
        help="overlay Figs. 4, 5 and 6 per case pair (from reproduce's results)",
        examples=[
            ("micromacro reproduce fig4a fig5a fig6a fig4b fig5b fig6b && micromacro figures",
             "results/overlay-a.png and overlay-b.png"),
            ("micromacro figures --results results --pairs a -o figs", "the a pair only, into figs/"),
        ],
        description="Overlay the paper's Figs. 4, 5 and 6 per case pair (from the results reproduce wrote): "
        "OUT/overlay-a.png and OUT/overlay-b.png (replaced when there).",
    )  # fmt: skip
    p.add_argument("--results", default="results", help="where reproduce wrote fig4a.npz ... (default: results/)")
    add_out(p, metavar="DIR", help="output directory (default: the results directory)")
    p.add_argument("--pairs", nargs="+", default=list(PAIRS), choices=PAIRS, help="case pairs (default: a b)")
    p.set_defaults(func=run)


def overlay(results: str | Path, out: str | Path, pair: str) -> Path:
    """Write ``out/overlay-<pair>.png`` from ``results/fig{4,5,6}<pair>.npz``; returns its path.

    Raises:
        ResultFileError: a result is missing (the message names the reproduce command) or bad.
        ParameterError: ``pair`` is not one of :data:`PAIRS`.
    """
    from ..exceptions import ParameterError, ResultFileError
    from ..results.plots import plot_overlay
    from ..results.result import SimulationResult

    if pair not in PAIRS:
        raise ParameterError(f"unknown case pair {pair!r}; valid: {', '.join(PAIRS)}", name="pair", value=pair)
    results = Path(results)
    cases = [f"{prefix}{pair}" for prefix, _ in STAGES]
    missing = [c for c in cases if not (results / f"{c}.npz").is_file()]
    if missing:
        raise ResultFileError(
            f"no {', '.join(f'{c}.npz' for c in missing)} in {results}; run "
            f"`micromacro reproduce {' '.join(cases)} --out {results}` first",
            path=str(results / f"{missing[0]}.npz"),
        )
    stages = {label: SimulationResult.load(results / f"{c}.npz") for c, (_, label) in zip(cases, STAGES, strict=True)}
    title = f"Figs. 4{pair}, 5{pair}, 6{pair} ({WHAT[pair]}, gravity): the three compensation stages"
    return plot_overlay(stages, Path(out) / f"overlay-{pair}.png", title=title)


def run(args: argparse.Namespace) -> int:
    from ..files import check_output_dir

    out = check_output_dir(args.out or args.results, "--out")
    for pair in args.pairs:
        info(args, f"wrote {overlay(args.results, out, pair)}")
    return 0
