"""DOP853 with its work compiled: scipy's explicit Runge-Kutta 8(5,3) of Dormand and Prince, the
same coefficients, step control and dense output, with the algebra around the right-hand side in
compiled code.

On the plant alone (the free response, open-loop torques, a prescribed motion) one right-hand side
costs some 15 us; scipy's DOP853 spends about as much again per evaluation in numpy calls of a few
microseconds each (the stages' combinations, the error norm, the dense output, its wrappers).
Here each stage is one compiled call, and the step control runs on Python floats:
:func:`integrate` returns what ``solve_ivp(fun, (t0, t_bound), y0, method="DOP853", t_eval=...)``
returns. Its sums run in another order than numpy's, so the error estimate differs in its last
bits: the steps are scipy's (``tests/test_explicit.py``: the same evaluations on oscillators and on
the plant's free response) except where an error norm within rounding of a step decision tips it
the other way (seen once: a state starting at zero with atol 1e-12, 2186 against 2219 evaluations,
both within the tolerance).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate._ivp import dop853_coefficients as dop
from scipy.integrate._ivp.common import select_initial_step, validate_tol
from scipy.integrate._ivp.ivp import OdeResult

from ..jit import entry_point, njit

Array = NDArray[np.float64]

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0  # scipy's step-size control
N_STAGES = dop.N_STAGES  # 12
A = np.ascontiguousarray(dop.A, dtype=np.float64)  # (16, 16), the extra stages' rows included
B = np.ascontiguousarray(dop.B, dtype=np.float64)
C = np.ascontiguousarray(dop.C, dtype=np.float64)
E3 = np.ascontiguousarray(dop.E3, dtype=np.float64)
E5 = np.ascontiguousarray(dop.E5, dtype=np.float64)
D = np.ascontiguousarray(dop.D, dtype=np.float64)
ERROR_EXPONENT = -1.0 / (7 + 1)  # DOP853's error estimator is of order 7
C_STAGES = [float(c) for c in C]  # the stages' times as Python floats (cheaper in the step loop)


def bound(kernel: Any, *args: object) -> Any:
    """``kernel`` called once with ``args`` (harmless: it writes only its outputs), then its
    compiled entry point for their types (no type dispatch per call), or ``kernel`` itself."""
    kernel(*args)
    ep = entry_point(kernel, args)
    return kernel if ep is None else ep


@njit
def stage_state(y: Array, K: Array, a: Array, s: int, h: float, out: Array) -> None:
    """out = y + h sum_{j < s} a[s, j] K[j]: the state of stage s."""
    n = y.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(s):
            acc += K[j, i] * a[s, j]
        out[i] = y[i] + acc * h


@njit
def advance(y: Array, K: Array, b: Array, h: float, out: Array) -> None:
    """out = y + h sum_j b[j] K[j] (the 8th-order solution)."""
    n = y.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(b.shape[0]):
            acc += K[j, i] * b[j]
        out[i] = y[i] + h * acc


@njit
def error_norm(K: Array, e5: Array, e3: Array, h: float, y: Array, y_new: Array, rtol: float, atol: Array) -> float:
    """DOP853's error norm of the step (scipy's ``_estimate_error_norm``), the scale
    atol + max(|y|, |y_new|) rtol."""
    n = y.shape[0]
    s5 = 0.0
    s3 = 0.0
    for i in range(n):
        scale = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
        a5 = 0.0
        a3 = 0.0
        for j in range(e5.shape[0]):
            a5 += K[j, i] * e5[j]
            a3 += K[j, i] * e3[j]
        a5 /= scale
        a3 /= scale
        s5 += a5 * a5
        s3 += a3 * a3
    if s5 == 0.0 and s3 == 0.0:
        return 0.0
    return abs(h) * s5 / math.sqrt((s5 + 0.01 * s3) * n)


@njit
def dense_coefficients(K: Array, d: Array, h: float, y_old: Array, y: Array, f_new: Array, F: Array) -> None:
    """The interpolant's coefficients F (7, n) of the step from y_old to y (scipy's DOP853
    ``_dense_output_impl``, K holding the 16 extended stages)."""
    n = y.shape[0]
    for i in range(n):
        dy = y[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (f_new[i] + K[0, i])
        for r in range(d.shape[0]):
            acc = 0.0
            for j in range(d.shape[1]):
                acc += d[r, j] * K[j, i]
            F[3 + r, i] = h * acc


@njit
def dense_values(F: Array, y_old: Array, t_old: float, h: float, ts: Array, out: Array, col: int) -> None:
    """The interpolant at the times ``ts`` into the columns col, col + 1, ... of ``out`` (n, N)."""
    n, p = y_old.shape[0], F.shape[0]
    for k in range(ts.shape[0]):
        x = (ts[k] - t_old) / h
        for i in range(n):
            v = 0.0
            for r in range(p):
                v += F[p - 1 - r, i]
                v *= x if r % 2 == 0 else 1.0 - x
            out[i, col + k] = v + y_old[i]


def integrate(
    fun: Callable[[float, Array], Array],
    t0: float,
    y0: Array,
    t_bound: float,
    t_eval: Array,
    *,
    rtol: float = 1e-3,
    atol: float | Array = 1e-6,
    first_step: float | None = None,
    fun_into: Callable[[float, Array, Array], object] | None = None,
) -> OdeResult:
    """Integrate y' = fun(t, y) from ``t0`` to ``t_bound`` [s] (> t0) with DOP853, the solution
    at ``t_eval`` (ascending, within [t0, t_bound]): solve_ivp's result (t, y (n, N), nfev, njev,
    nlu, status 0 or -1, message, success). ``fun_into(t, y, out)``: the same right-hand side
    written into ``out`` (n,) (the stages' rows: no copies); ``fun`` then serves the start."""
    y = np.array(y0, dtype=np.float64)
    n = y.size
    rtol, atol = validate_tol(rtol, atol, n)
    rtol = float(rtol)
    atol_vec = np.ascontiguousarray(np.broadcast_to(np.asarray(atol, dtype=np.float64), (n,)))
    t_eval = np.ascontiguousarray(t_eval, dtype=np.float64)
    calls = [1]  # the evaluations: counted per stage below (fun is called directly, in the stages' loop)

    def counted(t: float, x: Array) -> Array:
        calls[0] += 1
        return fun(t, x)

    t = float(t0)
    f = np.array(fun(t, y), dtype=np.float64)
    if first_step is None:
        h_abs = float(select_initial_step(counted, t, y, t_bound, np.inf, f, 1, 7, rtol, atol))
    else:
        h_abs = float(first_step)
    K = np.empty((dop.N_STAGES_EXTENDED, n))
    rows = list(K)  # the stages' rows as views, made once
    if fun_into is None:

        def fun_into(t: float, x: Array, row: Array) -> None:
            row[:] = fun(t, x)

    F = np.empty((dop.INTERPOLATOR_POWER, n))
    ys, y_new = np.empty(n), np.empty(n)
    out = np.empty((n, t_eval.size))
    K[:] = 0.0
    stage = bound(stage_state, y, K, A, 1, 1e-3, ys)
    step_to = bound(advance, y, K, B, 1e-3, y_new)
    norm = bound(error_norm, K, E5, E3, 1e-3, y, y_new, float(rtol), atol_vec)
    dense = bound(dense_coefficients, K, D, 1e-3, y, y_new, rows[N_STAGES], F)
    values = bound(dense_values, F, y, 0.0, 1e-3, t_eval[:0], out, 0)
    i_out = 0
    status, message = 0, "The solver successfully reached the end of the integration interval."
    while True:
        min_step = 10.0 * abs(math.nextafter(t, math.inf) - t)
        h_abs = max(h_abs, min_step)
        rejected = False
        while True:
            if h_abs < min_step:
                status, message = -1, "Required step size is less than spacing between numbers."
                break
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            K[0] = f
            calls[0] += N_STAGES
            for s in range(1, N_STAGES):
                stage(y, K, A, s, h, ys)
                fun_into(t + C_STAGES[s] * h, ys, rows[s])
            step_to(y, K, B, h, y_new)
            f_new = rows[N_STAGES]
            fun_into(t + h, y_new, f_new)
            err = norm(K, E5, E3, h, y, y_new, rtol, atol_vec)
            if err < 1.0:
                factor = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err**ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * err**ERROR_EXPONENT)
            rejected = True
        if status != 0:
            break
        j = int(np.searchsorted(t_eval, t_new, side="right"))
        if j > i_out:  # output times in (t, t_new]: the dense output's three extra stages
            calls[0] += dop.N_STAGES_EXTENDED - N_STAGES - 1
            for s in range(N_STAGES + 1, dop.N_STAGES_EXTENDED):
                stage(y, K, A, s, h, ys)
                fun_into(t + C_STAGES[s] * h, ys, rows[s])
            dense(K, D, h, y, y_new, f_new, F)
            values(F, y, t, h, t_eval[i_out:j], out, i_out)
            i_out = j
        t = t_new
        y, y_new = y_new.copy(), y
        f = np.array(f_new, dtype=np.float64)
        if t_new == t_bound:
            break
    return OdeResult(
        t=t_eval[:i_out].copy(),
        y=out[:, :i_out].copy(),
        nfev=calls[0],
        njev=0,
        nlu=0,
        status=status,
        message=message,
        success=status >= 0,
    )
