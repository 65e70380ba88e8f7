"""The integration methods and how ``method="auto"`` chooses between them.

The closed loop of the paper's controller is stiff (the macro PD acting through the rigid model's
inertia on joints whose own inertia in the flexible plant is small: a pole near -1.4e4 1/s on the
paper arm), so it needs an implicit method: the compiled Radau IIA
(:class:`~micromacro.simulation.radau.CompiledRadau`) with the structured Jacobian. The plant under
zero torque, open-loop torques, a soft joint PD or a prescribed motion is not: its fastest
eigenvalue is its highest elastic frequency, and an explicit method (DOP853) needs 3-10 times fewer
evaluations than Radau at the same accuracy (docs/integrators.md, "Which method for which problem").

``"auto"`` measures: the spectral radius rho [1/s] of df/dx at the start (the eigenvalues of the
Jacobian there). DOP853 is stable for |h lambda| <= ~4 at 12 evaluations a step, so with
rho <= :data:`EXPLICIT_RHO` its stability alone costs at most 3 rho evaluations per simulated
second (15,000 at the limit) and the step is set by accuracy: DOP853. Above it the compiled Radau.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Eigenvalues = NDArray[np.inexact[Any]]  # [1/s], real or complex (numpy's eigvals)

DEFAULT_METHOD = "auto"
IMPLICIT = ("Radau", "BDF", "LSODA", "scipy-Radau")
EXPLICIT = ("RK45", "RK23", "DOP853")
METHODS = ("auto", "Radau", "BDF", "LSODA", "RK45", "RK23", "DOP853", "scipy-Radau")
# "auto": chosen per problem (choose); "Radau": the compiled Radau IIA; "DOP853": the compiled DOP853
# (micromacro.simulation.explicit: scipy's algorithm and steps, its algebra compiled); the others scipy's
EXPLICIT_RHO = 5000.0  # [1/s] the spectral radius up to which "auto" takes DOP853


def solver(method: str) -> str | type:
    """What ``solve_ivp`` gets for ``method``: "Radau" is :class:`~micromacro.simulation.radau.CompiledRadau`
    (scipy's Radau IIA algorithm with its own work compiled, the same steps and results to
    rounding), "scipy-Radau" scipy's own (the reference, and the fallback when the compiled one
    cannot be imported), any other a scipy method by name."""
    if method == "Radau":
        try:
            from .radau import CompiledRadau
        except ImportError:  # pragma: no cover - the compiled solver ships with the package
            return "Radau"
        return CompiledRadau
    return "Radau" if method == "scipy-Radau" else method


def spectral_radius(eigenvalues: Eigenvalues) -> float:
    """max |lambda| [1/s] (0 for none)."""
    return float(np.max(np.abs(eigenvalues))) if np.size(eigenvalues) else 0.0


def choose(rho: float) -> str:
    """The method ``"auto"`` takes for a problem whose Jacobian at the start has the spectral
    radius ``rho`` [1/s]: DOP853 up to :data:`EXPLICIT_RHO`, the compiled Radau above."""
    return "DOP853" if rho <= EXPLICIT_RHO else "Radau"
