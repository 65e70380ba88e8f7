"""Sweep benchmark: points per minute on 1 and 2 Dask workers, and the overhead over a plain loop.

    python benchmarks/sweep_bench.py [--scenario CASE_OR_TOML] [--points K] [--json]

The same K points (payload_mass from 11 to 15 kg) run three ways in one process: a plain serial
loop of ``scenarios.run`` (each point builds its models from scratch), then ``micromacro.sweep``
on a LocalCluster of 1 and of 2 process workers (writing checkpoints, the table and the figure to a
temporary directory). Points per minute count the run phase (from the first submitted point to the
written table); the cluster start-up is reported apart. The default scenario is a short fig3a
(2 s of settling, rest at 1e-2 rad/s, about 2 s a point); ``--scenario fig6a`` measures the study's
case (three closed-loop runs a point).

The per-point overhead is (1-worker sweep's run phase - serial loop) / K: what Dask, the
checkpoints and the table cost per point, less what the workers' model cache saves (the nominal
robot and the controller are built once per worker instead of once per point). The framework
overhead is (run phase - sum of the points' own run times) / K, on 1 worker; it splits into Dask
dispatch plus checkpoints plus what of closing the cluster outlasts the fold (the cluster closes
in the background meanwhile), and folding the table and drawing the figure (once per sweep).
The start-up is the cluster's start and the workers' import of the library (as the serial
loop's import is outside its timing); the run phase is everything else in the sweep call, from
checking its arguments to the written figure and the closed cluster.
The machine's 1-minute load average is printed: other processes on the cores skew every figure.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import single_thread  # noqa: F401  (one BLAS thread, before numpy is imported)

REPO = Path(__file__).resolve().parents[1]


def short_fig3a(directory: Path) -> Path:
    text = (REPO / "models" / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{REPO / "models" / "micro_macro_4link.urdf"}"')
    text = text.replace("settle = 15.0", "settle = 2.0").replace("velocity = 1e-6", "velocity = 1e-2")
    text = text.replace('name = "fig3a"', 'name = "fig3a-short"')
    path = directory / "fig3a-short.toml"
    path.write_text(text)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", help="case name or .toml (default: a short fig3a)")
    ap.add_argument("--points", type=int, default=8, help="points per run (default 8)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)

    from micromacro.studies.scenarios import Scenario, run

    sw = importlib.import_module("micromacro.studies.sweep")
    with tempfile.TemporaryDirectory() as tmp:
        scenario = args.scenario or str(short_fig3a(Path(tmp)))
        base = Scenario.load(scenario)
        vary = {"payload_mass": (11.0, 15.0, args.points)}
        points = sw.make_points(sw.parse_ranges(vary))

        t, c = time.perf_counter(), time.process_time()
        for p in points:
            run(base.with_values(p))
        serial, serial_cpu = time.perf_counter() - t, time.process_time() - c

        runs = {}
        for w in (1, 2):
            res = sw.sweep(scenario, vary, workers=w, out=Path(tmp) / f"w{w}")
            runs[w] = res
        k = len(points)
        cpu = {w: sum(json.loads(f.read_text())["cpu_s"] for f in (Path(tmp) / f"w{w}" / "checkpoints").glob("*.json"))
               for w in runs}  # fmt: skip
        phase = {w: r.elapsed_s - r.startup_s for w, r in runs.items()}
        report = {
            "scenario": base.name,
            "points": k,
            "cores": sw.default_workers(),
            "load_average_1min": os.getloadavg()[0],
            "serial_s": serial,
            "serial_points_per_min": 60 * k / serial,
            "workers": {
                str(w): {
                    "startup_s": r.startup_s,
                    "run_s": phase[w],
                    "points_per_min": 60 * k / phase[w],
                    "points_per_min_with_startup": 60 * k / r.elapsed_s,
                    "statuses": r.summary["statuses"],
                    "model_builds": r.summary["model_builds"],
                }
                for w, r in runs.items()
            },
            "scaling_2_over_1": phase[1] / phase[2],
            "overhead_per_point_s": (phase[1] - serial) / k,
            "overhead_per_point_fraction": (phase[1] - serial) / serial,
            "framework_overhead_per_point_s": (phase[1] - float(runs[1].table["wall_s"].sum())) / k,
            "fold_s": runs[1].fold_s,
            "dispatch_overhead_per_point_s": (phase[1] - runs[1].fold_s - float(runs[1].table["wall_s"].sum())) / k,
            "serial_per_point_s": serial / k,
            "serial_cpu_per_point_s": serial_cpu / k,
            "worker_cpu_per_point_s": {str(w): v / k for w, v in cpu.items()},
        }
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=True))
        return 0
    print(f"sweep benchmark: {report['scenario']}, {k} points, {report['cores']} cores, ", end="")
    print(f"load average {report['load_average_1min']:.2f} at the end")
    head = f"{'':22s} {'startup [s]':>11s} {'run [s]':>8s} {'points/min':>10s} {'incl. startup':>13s}"
    print(head)
    print("-" * len(head))
    print(f"{'serial loop':22s} {'-':>11s} {serial:8.1f} {report['serial_points_per_min']:10.1f} {'-':>13s}")
    for w, r in report["workers"].items():  # type: ignore[union-attr]
        label = f"sweep, {w} worker{'s' if w != '1' else ''}"
        print(
            f"{label:22s} {r['startup_s']:11.1f} {r['run_s']:8.1f} {r['points_per_min']:10.1f} "
            f"{r['points_per_min_with_startup']:13.1f}"
        )
    print(f"scaling, 2 workers over 1: x{report['scaling_2_over_1']:.2f}")
    print(
        f"per-point overhead of the 1-worker sweep over the serial loop: {report['overhead_per_point_s']:+.3f} s "
        f"({100 * report['overhead_per_point_fraction']:+.1f}% of {report['serial_per_point_s']:.2f} s a point)"
    )
    print(
        f"framework overhead per point, 1 worker: {report['framework_overhead_per_point_s']:.3f} s, of which "
        f"{report['dispatch_overhead_per_point_s']:.3f} s Dask, checkpoints and the close beyond the fold, "
        "the rest the table and figure "
        f"({report['fold_s']:.2f} s once)"
    )
    wc = report["worker_cpu_per_point_s"]
    print(
        f"CPU time per point: serial loop {report['serial_cpu_per_point_s']:.2f} s, in the workers "
        f"{wc['1']:.2f} s (1 worker), {wc['2']:.2f} s (2 workers)"  # type: ignore[index]
    )
    b = report["workers"]["2"]["model_builds"]  # type: ignore[index]
    if b:
        print(
            f"model builds on 2 workers for {b['points']} points: nominal {b['nominal']}, "
            f"controller {b['controller']}, plant {b['plant']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
