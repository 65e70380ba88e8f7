"""The first run after an installation: compilation before ``micromacro run fig3a`` integrates.

    python benchmarks/first_run.py [--case fig3a] [--rounds N] [--parallel-only] [--json]

Each measurement is a new interpreter running ``micromacro run CASE`` (the CLI's own code path)
with numba's cache in a new empty directory (``NUMBA_CACHE_DIR``: what a fresh installation has).
Three marks are timed from the interpreter's start, on the first scipy ``OdeSolver`` of the
process (the compiled Radau of the shipped cases):

- ``solver``: its construction begins (the right-hand side's kernels are compiled);
- ``ready``: its construction ends: its first f and Jacobian are evaluated (the structured
  Jacobian's kernels compiled too), and the first step begins. This is where the integration
  starts: the issue's target (at most 20 s of compilation, idle 2-core machine) is read here;
- ``stepped``: its first step ends (the Radau algebra compiled too: everything the run compiles).

The same run with the cache it just filled gives the setup that is not compilation (imports, the
robots, the rigid reference); the difference is the compilation before each mark, in two modes:
``parallel`` (the default on two cores: the structured Jacobian compiled by a second process
meanwhile, :mod:`micromacro.simulation.precompile`) and ``serial``
(``MICROMACRO_BACKGROUND_COMPILE=0``: one process compiles everything). The load average is
printed with the figures: the kernels take longer to compile on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

PROBE = """
import sys, time
start = float(sys.argv[1])
from scipy.integrate._ivp import base
init = base.OdeSolver.__init__
def mark(what):
    print(f"{what} {time.time() - start:.3f}", file=sys.stderr, flush=True)
def first_solver(self, *a, **k):
    first = not getattr(base, "_timed", False)
    if first:
        base._timed = True
        mark("SOLVER")  # the first step begins when the construction (its first f and Jacobian) is over
        cls = type(self)
        step = cls._step_impl
        def first_step(solver):
            if getattr(cls, "_stepped", False):
                return step(solver)
            mark("READY")
            out = step(solver)
            cls._stepped = True
            mark("STEPPED")
            return out
        cls._step_impl = first_step
    init(self, *a, **k)
base.OdeSolver.__init__ = first_solver
from micromacro import cli
sys.exit(cli.main(["run", sys.argv[2], "--json", "--quiet", "--out", sys.argv[3]]))
"""
MARKS = {"SOLVER": "solver_s", "READY": "ready_s", "STEPPED": "stepped_s"}


def times_to_integration(case: str, cache: str, background: bool) -> dict[str, float]:
    """Seconds from a new interpreter's start to the first solver's construction (``solver_s``),
    to its end (``ready_s``: its first f and Jacobian evaluated) and to the end of its first step
    (``stepped_s``)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, MICROMACRO_BACKGROUND_COMPILE="1" if background else "0")
    start = time.time()
    with tempfile.TemporaryDirectory(prefix="micromacro-first-run-out-") as out:
        done = subprocess.run(
            [sys.executable, "-c", PROBE, repr(start), case, out], env=env, capture_output=True, text=True, check=False
        )
    marks = {}
    for line in done.stderr.splitlines():
        word, _, value = line.partition(" ")
        if word in MARKS:
            marks[MARKS[word]] = float(value)
    if len(marks) < len(MARKS):
        seen = sorted(marks)
        tail = done.stderr[-2000:]
        raise SystemExit(f"{case}: the integration's marks {seen} only (exit {done.returncode}):\n{tail}")
    return marks


def measure(case: str, background: bool) -> dict[str, float]:
    """Compilation [s] before each mark: the fresh run's time less the cached run's."""
    with tempfile.TemporaryDirectory(prefix="micromacro-first-run-") as cache:
        fresh = times_to_integration(case, cache, background)
        cached = times_to_integration(case, cache, background)
    return {**{f"compile_{k}": fresh[k] - cached[k] for k in fresh}, "cached_ready_s": cached["ready_s"]}


LABELS = {
    "solver_s": "to the integrator's construction",
    "ready_s": "to its first step (f, J evaluated: integrating)",
    "stepped_s": "to the end of its first step (all compiled)",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="fig3a")
    ap.add_argument("--rounds", type=int, default=1, help="fresh/cached pairs of each mode; the medians (default 1)")
    ap.add_argument("--parallel-only", action="store_true", help="the default mode only (two processes)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    modes = {"parallel": True} if args.parallel_only else {"parallel": True, "serial": False}
    runs = {mode: [measure(args.case, background) for _ in range(args.rounds)] for mode, background in modes.items()}
    out: dict[str, object] = {"case": args.case, "cores": os.cpu_count(), "load_average_at_start": round(load, 2)}
    out["rounds"] = args.rounds
    for mode, results in runs.items():
        for key in (*LABELS, "cached_ready_s"):
            name = key if key == "cached_ready_s" else "compile_" + key
            out[f"{mode}_{key}"] = round(statistics.median(r[name] for r in results), 1)
    if args.json:
        print(json.dumps(out))
        return
    load_text = f"{out['cores']} cores, load average {out['load_average_at_start']}, median of {args.rounds}"
    print(f"first run of `micromacro run {args.case}` ({load_text})")
    print(f"  compilation [s]{'':38s}" + "".join(f"{mode:>12s}" for mode in runs))
    for key, label in LABELS.items():
        print(f"  {label:52s}" + "".join(f"{out[f'{mode}_{key}']:12.1f}" for mode in runs))
    setup = "".join(f"{out[f'{mode}_cached_ready_s']:12.1f}" for mode in runs)
    print(f"  {'setup to the first f and Jacobian, cache filled [s]':52s}{setup}")


if __name__ == "__main__":
    main()
