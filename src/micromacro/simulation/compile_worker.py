"""The second process of :mod:`micromacro.simulation.precompile`: it receives a closed loop's
plant, controller and path (pickled, on its standard input), builds the loop without binding its
kernels (the first process compiles those), and compiles the integration's kernels for the loop's
argument types (:func:`compile_integration_kernels`), writing them to numba's disk cache.

    python -m micromacro.simulation.compile_worker   (started by precompile.start, not by hand)
"""

from __future__ import annotations

import pickle
import sys

import numpy as np

from . import kernels
from .loop import ClosedLoop
from .radau import CompiledRadau


def compile_integration_kernels(loop: ClosedLoop) -> None:
    """The structured Jacobian's kernels for ``loop``'s argument types, by signature (nothing is
    evaluated), and the compiled Radau's algebra on a two-state test problem (its argument types
    do not depend on the robot). The augmented loop (integral action, adaptation) and engines
    without derivatives use finite differences: only the Radau part applies to them."""
    from scipy.integrate import solve_ivp

    x = np.zeros(loop.size)
    derivatives = getattr(loop.engine, "derivatives", None)  # PinocchioEngine's; not every engine has them
    if derivatives is not None and loop.size == 2 * loop.n:
        cl = loop.compiled_loop
        derivs = derivatives(*loop.engine_inputs, loop.data.a_plant, loop.data.a_nom)
        kernels.compiled(kernels.jacobian_inputs, cl, x, 0.0)
        kernels.compiled(kernels.structured_jacobian, cl, x, *derivs, np.empty((x.size, x.size)))
    a = np.array([[-1.0, 1.0], [0.0, -2.0]])
    solve_ivp(lambda t, y: a @ y, (0.0, 1.0), np.ones(2), method=CompiledRadau, jac=lambda t, y: a)
    CompiledRadau(lambda t, y: a @ y, 0.0, np.ones(2), 1.0, jac=a).integrate(np.linspace(0.0, 1.0, 3))


def main() -> int:
    plant, controller, path = pickle.loads(sys.stdin.buffer.read())
    compile_integration_kernels(ClosedLoop(plant, controller, path, bind=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
