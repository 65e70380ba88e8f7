"""The first run after an installation: compilation before ``micromacro run fig3a`` integrates.

    python benchmarks/first_run.py [--case fig3a] [--json]

Each measurement is a new interpreter running ``micromacro run CASE`` (the CLI's own code path)
with numba's cache in a new empty directory (``NUMBA_CACHE_DIR``: what a fresh installation has),
timed from the interpreter's start to the first step of the integration (the first scipy
``OdeSolver`` constructed in that process: the compiled Radau of the shipped cases). The same
run with the cache it just filled gives the setup that is not compilation (imports, the robots,
the rigid reference); the difference is the compilation before the integration starts:

- ``serial_s``: one process compiles every kernel (the default);
- ``parallel_s``: with ``MICROMACRO_BACKGROUND_COMPILE=1``, the integration's kernels compiled by a
  second process meanwhile (:mod:`micromacro.simulation.precompile`);
- ``ratio``: parallel / serial.

The issue's target is at most 20 s on an idle 2-core machine: the load average is printed with
the figures (the kernels take longer to compile on a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

PROBE = """
import sys, time
start = float(sys.argv[1])
from scipy.integrate._ivp import base
init = base.OdeSolver.__init__
def first_step(self, *a, **k):
    if not getattr(base, "_timed", False):
        base._timed = True
        print(f"INTEGRATING {time.time() - start:.3f}", file=sys.stderr, flush=True)
    init(self, *a, **k)
base.OdeSolver.__init__ = first_step
from micromacro import cli
sys.exit(cli.main(["run", sys.argv[2], "--json", "--quiet"]))
"""


def time_to_integration(case: str, cache: str, background: bool) -> float:
    """Seconds from a new interpreter's start to its first integration step."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, MICROMACRO_BACKGROUND_COMPILE="1" if background else "0")
    start = time.time()
    done = subprocess.run(
        [sys.executable, "-c", PROBE, repr(start), case], env=env, capture_output=True, text=True, check=False
    )
    for line in done.stderr.splitlines():
        if line.startswith("INTEGRATING "):
            return float(line.split()[1])
    raise SystemExit(f"{case}: no integration step seen (exit {done.returncode}):\n{done.stderr[-2000:]}")


def measure(case: str, background: bool) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="micromacro-first-run-") as cache:
        fresh = time_to_integration(case, cache, background)
        cached = time_to_integration(case, cache, background)
    return {"fresh_s": fresh, "cached_s": cached, "compile_s": fresh - cached}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="fig3a")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    serial = measure(args.case, background=False)
    parallel = measure(args.case, background=True)
    out = {
        "case": args.case,
        "cores": os.cpu_count(),
        "load_average_at_start": round(load, 2),
        "serial_s": round(serial["compile_s"], 1),
        "parallel_s": round(parallel["compile_s"], 1),
        "ratio": round(parallel["compile_s"] / serial["compile_s"], 2),
        "setup_cached_s": round(parallel["cached_s"], 1),
    }
    if args.json:
        print(json.dumps(out))
        return
    load_text = f"{out['cores']} cores, load average {out['load_average_at_start']}"
    print(f"first run of `micromacro run {args.case}` ({load_text})")
    print(f"  compilation before the integration, one process:   {out['serial_s']:6.1f} s")
    print(f"  compilation before the integration, two processes: {out['parallel_s']:6.1f} s  (ratio {out['ratio']})")
    print(f"  setup before the integration with the cache filled: {out['setup_cached_s']:6.1f} s")


if __name__ == "__main__":
    main()
