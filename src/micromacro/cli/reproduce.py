"""``micromacro reproduce [CASE ...] [-o DIR] [--json] [--view] [--plant converged] [--nominal
converged]``: the paper's figures; ``--plant converged`` runs every case on the converged plant
(each case's ``[plant] structure = "converged"``, docs/converged-plant.md), the controller keeping
the case's model unless ``--nominal converged`` gives the controller the converged model too
(``[nominal] structure = "converged"``)."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..exceptions import ParameterError
from .common import add_command, add_out, info, load_scenario, quiet


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "reproduce",
        help="run the paper's cases (default: all) and write results and figures",
        examples=[
            ("micromacro reproduce", "every shipped paper case, into results/ (a table of their errors at the end)"),
            ("micromacro reproduce fig4a fig5a fig6a -o results", "three cases; then: micromacro figures --pairs a"),
            ("micromacro reproduce fig6a --plant converged --json", "one case on the converged plant, as JSON"),
            ("micromacro reproduce fig6a --plant converged --nominal converged", "both models converged"),
        ],
        description="Run the paper's cases (default: all) and write each one's NAME.npz, NAME.json and NAME.png "
        "into the output directory (a rerun of a case replaces its files).",
    )
    p.add_argument("cases", nargs="*", help="case names or scenario .toml files (default: every shipped case)")
    add_output_dir(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.add_argument("--view", action="store_true", help="open the (last) result in the viewer when done")
    add_plant_option(p)
    p.set_defaults(func=run)


def add_output_dir(p: argparse.ArgumentParser) -> None:
    """``-o/--out DIR`` of ``reproduce`` and ``run`` (default ``results``)."""
    add_out(
        p,
        metavar="DIR",
        default="results",
        help="output directory (default: results/; created if missing; a case's files there are replaced)",
    )


def add_plant_option(p: argparse.ArgumentParser) -> None:
    """The ``--plant case|converged`` and ``--nominal case|converged`` options of ``reproduce``
    and ``run``."""
    p.add_argument(
        "--plant",
        choices=("case", "converged"),
        default="case",
        help="the actual robot: each case's own [plant] (default), or the converged plant (clamped-mass modes, "
        "0.5 %% accurate segments) with the same parametric error, the controller keeping the case's model",
    )
    p.add_argument(
        "--nominal",
        choices=("case", "converged"),
        default="case",
        help="the controller's model: each case's own [nominal] (default), or the converged structure "
        '([nominal] structure = "converged": 2 clamped-mass modes per flexible link, the default segments)',
    )


KEYS = ("peak_error_m", "final_error_m", "peak_macro_deviation_m", "min_Mtilde_singular_value", "wall_s")


def run(args: argparse.Namespace) -> int:
    from ..studies.scenarios import PAPER_CASES, available_cases

    cases = args.cases or [c for c in PAPER_CASES if c in available_cases()]
    return run_cases(args, [load_scenario(c) for c in cases], "reproduce")  # fails fast on an unknown case


def run_cases(args: argparse.Namespace, scenarios: list[Any], command: str) -> int:
    """Run ``scenarios`` and write their results into ``args.out``, the progress bar labelled
    ``command`` (``reproduce`` or ``run``); the table (or ``--json``) at the end, and one line
    saying where the results are and what to try next. 0 when every case ended as expected."""
    from tqdm import tqdm

    from ..files import check_output_dir
    from ..studies.scenarios import check_unique_names
    from ..studies.scenarios import run as run_case

    if args.plant == "converged":
        scenarios = [sc.on_converged_plant() for sc in scenarios]
    if getattr(args, "nominal", "case") == "converged":
        scenarios = [sc.with_nominal_structure("converged") for sc in scenarios]
    check_unique_names(scenarios)  # two cases with one name would overwrite each other's files
    out = check_output_dir(args.out, "--out")  # before the first case runs, not after
    # every case's names against its robot, and room for its files, before the first case runs
    check_free_space(out, sum(sc.output_bytes(sc.preflight()) for sc in scenarios), len(scenarios))
    report: dict[str, dict[str, object]] = {}
    failed = 0
    last = None
    # closed on an error too, so that a one-line error starts on its own line
    with tqdm(scenarios, desc=command, unit="case", file=sys.stderr, disable=args.json or quiet(args)) as bar:
        for sc in bar:
            bar.set_postfix_str(sc.name)
            with Heartbeat(bar, sc.name):  # the case's time shown every second while it runs
                o = run_case(sc)
            entry: dict[str, object] = {"status": o.status}
            if o.message:
                entry["message"] = o.message
            entry.update(o.summary)
            if o.result is not None:
                description = str(sc.data.get("description", "")).strip()
                last = _write(o.result, out, sc.name, f"{sc.name}: {description}" if description else sc.name)
                entry["result"] = str(last)
            entry.setdefault("wall_s", o.wall_s)
            report[sc.name] = entry
            failed += not o.expected
    if args.json:
        print(json.dumps({"cases": report}, indent=2, sort_keys=True))
    else:
        _print_table(report)
        if last is not None:
            info(args, _closing_line(out, last, len(report)))
    if getattr(args, "view", False) and last is not None:
        from .view import view  # the viewer's own command, through the registry

        view(last)
    return 1 if failed else 0


def _closing_line(out: Path, last: Path, cases: int) -> str:
    """Where the results are and what to try next (after the table)."""
    written = f"{last.stem}.npz, .json and .png" if cases == 1 else "each case's NAME.npz, .json and .png"
    return f"results in {out}/ ({written}); view one with: micromacro view {last}"


def _write(result: Any, out: Path, name: str, title: str) -> Path:
    """Write ``out/NAME.npz`` (with its ``.json``) and ``out/NAME.png``; returns the ``.npz``.

    Raises:
        ParameterError: a file cannot be written (a full disk, ...): one line naming it.
    """
    from ..results.plots import plot_result

    try:
        npz = result.save(out / f"{name}.npz")
        plot_result(result, out / f"{name}.png", title=title)
    except OSError as e:
        raise ParameterError(
            f"--out {out}: the results of {name} cannot be written ({e.strerror or type(e).__name__}"
            f"{f': {e.filename}' if e.filename else ''}); its run finished, nothing of it is half "
            "written: free some space or choose another --out, and run it again",
            name="--out",
            value=str(out),
        ) from None
    return npz


def check_free_space(out: Path, need: int, cases: int) -> None:
    """Refuse an output directory whose file system has less room than ``need`` [bytes] (the
    estimate of the cases' files), before any case runs: one line with both sizes.

    Raises:
        ParameterError: less free space than ``need`` (``name`` "--out").
    """
    existing = Path(os.path.abspath(out))
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    try:
        free = shutil.disk_usage(existing).free
    except OSError:
        return  # no figure to check against: the writes will say
    if free < need:
        raise ParameterError(
            f"--out {out}: {free / 1024:.0f} KiB free on its file system, the results of {cases} case(s) need about "
            f"{need / 1024:.0f} KiB (each case's .npz, .json and .png): free some space or choose another --out",
            name="--out",
            value=str(out),
        )


class Heartbeat:
    """While a case runs (a ``with`` block), refresh the progress bar every ``interval`` [s] with
    the case's name and how long it has run, so that a run of minutes shows that it is alive (the
    bar itself moves once per case). Nothing with a disabled bar (``--json``)."""

    def __init__(self, bar: Any, name: str, interval: float = 1.0) -> None:
        self.bar, self.name, self.interval = bar, name, interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Heartbeat:
        if not getattr(self.bar, "disable", True):
            self._thread = threading.Thread(target=self._beat, name="micromacro-heartbeat", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _beat(self) -> None:
        start = time.perf_counter()
        while not self._stop.wait(self.interval):
            self.bar.set_postfix_str(f"{self.name}: running {time.perf_counter() - start:.0f} s")


def _print_table(report: dict[str, dict[str, object]]) -> None:
    cols = ("peak err [m]", "final err [m]", "macro dev [m]", "min s(Mt)", "delta_st [m]", "delta_ss [m]", "wall [s]")
    widths = (13, 13, 13, 10, 12, 12, 8)
    head = f"{'case':18s} {'status':12s} " + " ".join(f"{c:>{w}s}" for c, w in zip(cols, widths, strict=True))
    print(head)
    print("-" * len(head))

    def f(v: object, fmt: str = ".3e") -> str:
        return format(v, fmt) if isinstance(v, float) else "-"

    for name, e in report.items():
        print(
            f"{name:18s} {e['status']!s:12s} {f(e.get('peak_error_m')):>13s} {f(e.get('final_error_m')):>13s} "
            f"{f(e.get('peak_macro_deviation_m'), '.3f'):>13s} {f(e.get('min_Mtilde_singular_value'), '.2e'):>10s} "
            f"{f(e.get('delta_st_m')):>12s} {f(e.get('delta_ss_m')):>12s} {f(e.get('wall_s'), '.1f'):>8s}"
        )
    for name, e in report.items():
        if e.get("message"):
            print(f"{name}: {e['status']}: {e['message']}")
