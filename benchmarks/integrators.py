"""Right-hand-side evaluations per simulated second at a given end-effector accuracy, per integrator.

Every method integrates the first ``span`` seconds of fig6a's compensated motion from its rest state
at t = 0 (explicit methods need ~3e4 evaluations per simulated second on this stiff loop, so the
span is capped for all alike; counts are per simulated second). The accuracy is the largest
distance [m] between the end-effector path (at the 0.01 s output times) and that of a reference run
(Radau, rtol 1e-10). Tolerances go from loose to tight along a quarter-decade ladder of rtol, with
atol in the proportions of the library's default (``simulate``'s rtol and (positions, rates) atol); the loosest
setting that meets the accuracy is reported, and the library default's own accuracy and count.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import inspect
import time

import numpy as np
from fixtures import Fig6a

from micromacro.exceptions import MicromacroError
from micromacro.simulation.integrate import DEFAULT_METHOD, initial_state, simulate

METHODS = ("RK23", "RK45", "DOP853", "LSODA", "Radau", "BDF")
LADDER = tuple(10.0 ** (-k / 4) for k in range(12, 41))  # 1e-3 ... 1e-10, four per decade
REFERENCE = {"method": "Radau", "rtol": 1e-10, "atol": (1e-12, 1e-9)}


_DEFAULTS = inspect.signature(simulate).parameters
DEFAULT_RTOL: float = _DEFAULTS["rtol"].default
DEFAULT_ATOL: tuple[float, float] = _DEFAULTS["atol"].default


def _atol(rtol: float) -> tuple[float, float]:
    """atol in the proportions of the library's default."""
    return (rtol * DEFAULT_ATOL[0] / DEFAULT_RTOL, rtol * DEFAULT_ATOL[1] / DEFAULT_RTOL)


def _run(fx: Fig6a, x0: np.ndarray, span: float, method: str, rtol: float, atol: tuple[float, float]):
    wall = time.perf_counter()
    res = simulate(
        fx.plant, fx.controller, t_final=span, x0=x0, method=method, rtol=rtol, atol=atol, max_evaluations=10**7
    )
    return res, time.perf_counter() - wall


def rhs_per_sim_s(fx: Fig6a, span: float, accuracy: float = 1e-6) -> dict[str, object]:
    x0 = initial_state(fx.plant, fx.controller)
    ref, ref_wall = _run(fx, x0, span, REFERENCE["method"], REFERENCE["rtol"], REFERENCE["atol"])
    out: dict[str, object] = {}
    for method in METHODS:
        tries = []
        best = None
        for rtol in LADDER:
            try:
                res, wall = _run(fx, x0, span, method, rtol, _atol(rtol))
            except MicromacroError as e:
                tries.append({"rtol": rtol, "error": str(e)[:200]})
                continue
            err = float(np.linalg.norm(res.ee - ref.ee, axis=1).max())
            n_eval = res.metadata["integrator"]["rhs_evaluations"]
            row = {"rtol": rtol, "atol": list(_atol(rtol)), "ee_error_m": err, "rhs_evaluations": n_eval}
            tries.append(row)
            if err <= accuracy:
                best = {**row, "rhs_per_sim_s": n_eval / span, "wall_s": wall, "sim_s_per_wall_s": span / wall}
                break
        out[method] = {**(best or {"rhs_per_sim_s": None}), "tries": len(tries), "looser_settings": tries[:-1]}
    res, wall = _run(fx, x0, span, DEFAULT_METHOD, DEFAULT_RTOL, DEFAULT_ATOL)
    default_setting = {
        "method": DEFAULT_METHOD,
        "rtol": DEFAULT_RTOL,
        "atol": list(DEFAULT_ATOL),
        "ee_error_m": float(np.linalg.norm(res.ee - ref.ee, axis=1).max()),
        "rhs_per_sim_s": res.metadata["integrator"]["rhs_evaluations"] / span,
    }
    passing = {m: r["rhs_per_sim_s"] for m, r in out.items() if r.get("rhs_per_sim_s")}
    best_method = min(passing, key=passing.get)  # type: ignore[arg-type]
    default = DEFAULT_METHOD
    return {
        "span_s": span,
        "accuracy_m": accuracy,
        "reference": {**REFERENCE, "atol": list(REFERENCE["atol"]), "wall_s": ref_wall},
        "methods": out,
        "best": best_method,
        "library_default": default,
        "library_default_setting": default_setting,
        "default_vs_best": passing[default] / passing[best_method] if default in passing else None,
        "default_within_10_percent": default in passing and passing[default] <= 1.1 * passing[best_method],
    }


def realtime_factor(fx: Fig6a) -> dict[str, object]:
    """fig6a's compensated run (G2) with the library's defaults over its default span."""
    wall = time.perf_counter()
    res = simulate(fx.plant, fx.controller)
    wall = time.perf_counter() - wall
    span = float(res.t[-1] - res.t[0])
    integ = res.metadata["integrator"]
    return {
        "realtime_factor": span / wall,
        "sim_s": span,
        "wall_s": wall,
        "integration_wall_s": res.metadata["wall_s"],
        "integration_realtime_factor": span / res.metadata["wall_s"],
        "method": integ["method"],
        "rtol": integ["rtol"],
        "atol": integ["atol"],
        "rhs_evaluations": integ["rhs_evaluations"],
    }
