"""Time of the sweep's figure: ``plot_sweep`` (build, lay out, draw, encode, write ``sweep.png``)
for each kind of figure, after its libraries are loaded.

    python benchmarks/sweep_figure.py [--repeats N] [--json]

The cases: the 8-point curve of ``benchmarks/sweep_bench.py`` (all ok), a 12-point curve with
five failed points of four statuses, the 77-point map of ``docs/sweep-fig6a`` (its table as
shipped: 38 ok, 39 failed) and a 200-sample histogram (two parameters, a quarter failed); the
tables are made up except the map's, seeded, the same every run. Only the public API is used,
so the same command times another version of the library (``PYTHONPATH=OTHER/src``). The
figures are the median and the fastest of N calls per case, interleaved across the cases; the
1-minute load average is printed (other processes on the cores skew every figure).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import single_thread  # noqa: F401  (one BLAS thread, before numpy is imported)

REPO = Path(__file__).resolve().parents[1]


def made_up(sw, values: dict, err, status: list[str]):  # type: ignore[no-untyped-def]
    names = list(values)
    recs = [
        {
            "point": i,
            "values": {n: float(values[n][i]) for n in names},
            "status": st,
            "summary": {"final_error_m": float(err[i])} if st == "ok" else {},
            "message": "" if st == "ok" else "made up",
            "wall_s": 1.0,
        }
        for i, st in enumerate(status)
    ]
    return sw.records_table(recs, names)


def cases(sw):  # type: ignore[no-untyped-def]
    """name -> (table, ranges, samples, title)."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)
    x8 = np.linspace(11.0, 15.0, 8)
    x12 = np.linspace(0.5, 2.0, 12)
    st12 = ["diverged", "out-of-reach", "out-of-reach", "unsettled", *["ok"] * 7, "error"]
    shipped = json.loads((REPO / "docs" / "sweep-fig6a" / "sweep.json").read_text())["arguments"]
    n = 200
    return {
        "curve (8 points)": (
            made_up(sw, {"payload_mass": x8}, 1e-6 * (1 + (x8 - 11) ** 2), ["ok"] * 8),
            sw.parse_ranges({"payload_mass": (11.0, 15.0, 8)}),
            None,
            "fig3a-short --vary payload_mass=11:15:8",
        ),
        "curve, 5 failed (12)": (
            made_up(sw, {"motion_time": x12}, 10 ** rng.uniform(-9, -3, 12), st12),
            sw.parse_ranges({"motion_time": (0.5, 2.0, 12)}),
            None,
            "fig6a --vary motion_time=0.5:2:12",
        ),
        "map (77 points)": (
            pd.read_parquet(REPO / "docs" / "sweep-fig6a" / "sweep.parquet"),
            sw.parse_ranges({v["name"]: (v["lo"], v["hi"], v["n"]) for v in shipped["vary"]}),
            None,
            "fig6a --vary payload_mass=10:20:11 --vary link1_length=0.95:1.1:7",
        ),
        "histogram (200)": (
            made_up(
                sw,
                {"payload_mass": rng.uniform(10, 20, n), "kp": rng.uniform(50, 100, n)},
                10 ** rng.normal(-6, 1, n),
                list(rng.choice(["ok"] * 6 + ["out-of-reach", "unsettled"], n)),
            ),
            sw.parse_ranges({"payload_mass": (10.0, 20.0), "kp": (50.0, 100.0)}),
            n,
            "fig6a --vary payload_mass=10:20 --vary kp=50:100 --samples 200 --seed 0",
        ),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="calls per case (default 7)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)

    from micromacro.studies import sweep as sw

    t0 = time.perf_counter()
    sw.load_table_libraries()  # what a sweep loads in the background while its points run
    sw.load_figure_libraries()
    load_s = time.perf_counter() - t0
    table = cases(sw)
    times: dict[str, list[float]] = {k: [] for k in table}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for name, (t, ranges, samples, title) in table.items():
                t1 = time.perf_counter()
                sw.plot_sweep(t, ranges, samples, Path(tmp) / "sweep.png", title=title)
                times[name].append(time.perf_counter() - t1)
    report = {
        "micromacro": str(Path(sw.__file__).resolve().parents[2]),
        "load_average_1min": os.getloadavg()[0],
        "libraries_s": load_s,
        "plot_sweep_s": {k: {"median": sorted(v)[len(v) // 2], "min": min(v), "first": v[0]} for k, v in times.items()},
    }
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=True))
        return 0
    print(f"plot_sweep of {report['micromacro']}, load average {report['load_average_1min']:.2f} at the end")
    for name, r in report["plot_sweep_s"].items():  # type: ignore[union-attr]
        print(f"  {name:22s} median {r['median']:.3f} s, fastest {r['min']:.3f} s, first {r['first']:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
