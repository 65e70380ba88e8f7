"""Compile the closed loop's kernels of shipped cases now, into numba's disk cache:

    python -m micromacro.studies.warm [CASE ...]      (default: fig3a)

Each case's loop is built (its warm-up compiles the right-hand side; on two cores a second process
compiles the structured Jacobian meanwhile: :mod:`micromacro.simulation.precompile`), then the
Jacobian's kernels are compiled (or loaded from what the second process wrote), then the compiled
Radau's algebra. The test suite runs this once before its workers start (tests/shared_runs.py); a
user may run it after an installation so that the first real run does not wait for the
compilation.
"""

from __future__ import annotations

import sys

from ..simulation.compile_worker import compile_jacobian_kernels, compile_radau_kernels
from ..simulation.loop import ClosedLoop
from .scenarios import Scenario


def warm(cases: list[str]) -> None:
    """Compile (or load) the kernels of each case's closed loop."""
    for case in cases:
        plant, _, controller = Scenario.load(case).build()
        compile_jacobian_kernels(ClosedLoop(plant, controller, controller.path))
    compile_radau_kernels()


def main(argv: list[str] | None = None) -> int:
    warm((sys.argv[1:] if argv is None else argv) or ["fig3a"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
