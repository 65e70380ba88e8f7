"""The second process of :mod:`micromacro.simulation.precompile`: it receives a closed loop's
plant, controller and path (pickled, on its standard input), builds the loop without binding its
kernels (the first process compiles those), and compiles the structured Jacobian's kernels for
the loop's argument types (:func:`compile_jacobian_kernels`), writing them to numba's disk cache.

    python -m micromacro.simulation.compile_worker   (started by precompile.start, not by hand)
"""

from __future__ import annotations

import pickle
import sys

import numba
import numpy as np

from . import kernels
from .loop import ClosedLoop
from .radau import CompiledRadau


def compile_jacobian_kernels(loop: ClosedLoop) -> None:
    """The structured Jacobian's kernels (:func:`~micromacro.simulation.kernels.jacobian_inputs`,
    :func:`~micromacro.simulation.kernels.structured_jacobian`) for ``loop``'s argument types, by
    signature: nothing is evaluated, and the loop need not be bound (``bind=False``). The augmented
    loop (integral action, adaptation) and engines without derivatives use finite differences:
    nothing to compile for them."""
    engine = loop.jacobian_engine
    if engine is None:
        return
    x = np.zeros(loop.size)
    derivs = engine.derivatives(*loop.engine_inputs, loop.data.a_plant, loop.data.a_nom)
    jac = np.empty((x.size, x.size))
    cl = kernels.loop_type(loop.model, loop.data)
    kernels.jacobian_inputs.compile((cl, numba.typeof(x), numba.types.float64))
    kernels.structured_jacobian.compile((cl, *(numba.typeof(a) for a in (x, *derivs, jac))))


def compile_radau_kernels() -> None:
    """The compiled Radau's algebra, on a two-state test problem (its argument types do not
    depend on the robot)."""
    from scipy.integrate import solve_ivp

    a = np.array([[-1.0, 1.0], [0.0, -2.0]])
    solve_ivp(lambda t, y: a @ y, (0.0, 1.0), np.ones(2), method=CompiledRadau, jac=lambda t, y: a)
    CompiledRadau(lambda t, y: a @ y, 0.0, np.ones(2), 1.0, jac=a).integrate(np.linspace(0.0, 1.0, 3))


def main() -> int:
    plant, controller, path = pickle.loads(sys.stdin.buffer.read())
    compile_jacobian_kernels(ClosedLoop(plant, controller, path, bind=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
