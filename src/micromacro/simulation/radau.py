"""Radau IIA of order 5 as scipy implements it, with the solver's own algebra compiled.

:class:`CompiledRadau` is scipy's ``Radau`` (``scipy/integrate/_ivp/radau.py``: Hairer & Wanner's
RADAU5, "Solving Ordinary Differential Equations II", Sec. IV.8) step for step: the same
constants, the same simplified Newton iteration on the collocation system in the eigenbasis of
the Butcher matrix (one real and one complex linear system per iteration) and its convergence
test, the same embedded error estimate (and its second solve after a rejection), the same
step-size controller (Gustafsson's predictive controller, Sec. IV.8 eq. 8.25), the same rules
for reusing the Jacobian and the LU factorisations, and the same cubic collocation polynomial as
dense output and as the Newton iteration's first guess. What differs is where the arithmetic
runs: scipy's is numpy and LAPACK called from Python, about fifteen interpreted array operations
per Newton iteration (a few microseconds each); here each Newton iteration is one compiled call
after the three right-hand-side evaluations, the LU factorisations (partial pivoting, LAPACK's
``getf2`` order) and the triangular solves are compiled, and the solver's state lives in a few
preallocated arrays.

Results agree with scipy's to rounding: the LU and the dot products round differently from
LAPACK / BLAS (FMA, summation order), which can flip a Newton or step-size decision that sits on
its threshold; the steps, evaluations and solutions are otherwise the same (tests/test_radau.py).

A sparse Jacobian (or ``jac_sparsity``) is not supported: use scipy's ``Radau`` for those.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import DenseOutput, OdeSolver
from scipy.integrate._ivp.common import (
    EPS,
    num_jac,
    select_initial_step,
    validate_first_step,
    validate_max_step,
    validate_tol,
    warn_extraneous,
)
from scipy.integrate._ivp.ivp import MESSAGES as SOLVE_IVP_MESSAGES
from scipy.integrate._ivp.ivp import OdeResult
from scipy.linalg import LinAlgWarning
from scipy.sparse import issparse

from ..exceptions import ParameterError
from ..jit import njit

Array = NDArray[np.float64]

# ----------------------------------------------------------------------------- the method's constants
# (scipy's radau.py, from Hairer & Wanner Sec. IV.8)
S6 = 6**0.5
C = np.array([(4 - S6) / 10, (4 + S6) / 10, 1])  # the collocation nodes
E = np.array([-13 - 7 * S6, -13 + 7 * S6, -1]) / 3  # the embedded error estimate's weights
# eigenvalues of the inverse Butcher matrix A^-1 = T diag(MU_REAL, MU_COMPLEX, conj) T^-1
MU_REAL = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)
MU_COMPLEX = 3 + 0.5 * (3 ** (1 / 3) - 3 ** (2 / 3)) - 0.5j * (3 ** (5 / 6) + 3 ** (7 / 6))
MU_COMPLEX_RE = MU_COMPLEX.real
MU_COMPLEX_IM = MU_COMPLEX.imag
T = np.array(
    [
        [0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
        [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
        [1, 1, 0],
    ]
)
TI = np.array(
    [
        [4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
        [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
        [0.50287263494578682, -2.57192694985560522, 0.59603920482822492],
    ]
)
# the dense output's cubic: y(t_old + x h) = y_old + Q (x, x^2, x^3), Q = Z^T P
P = np.array(
    [
        [13 / 3 + 7 * S6 / 3, -23 / 3 - 22 * S6 / 3, 10 / 3 + 5 * S6],
        [13 / 3 - 7 * S6 / 3, -23 / 3 + 22 * S6 / 3, 10 / 3 - 5 * S6],
        [1 / 3, -8 / 3, 10 / 3],
    ]
)
NEWTON_MAXITER = 6  # Newton iterations per attempt
MIN_FACTOR = 0.2  # the smallest step decrease
MAX_FACTOR = 10.0  # the largest step increase

C_NODES = tuple(float(c) for c in C)  # the nodes as Python floats (the stage times t + h C, in Python)

# ----------------------------------------------------------------------------- the solver's state
# rows of the work array w ((ROWS + n) x n): vectors of length n, then the real LU's pivots and factors
R_Y = 0  # y at the step's start
R_F = 1  # f(t, y)
R_SCALE = 2  # atol + rtol |y| (the Newton iteration's norm)
R_W = 3  # W = T^-1 Z, 3 rows
R_Z = 6  # Z (the stage increments), 3 rows
R_Z0 = 9  # the Newton iteration's first guess, 3 rows
R_FS = 12  # f at the 3 stages, 3 rows
R_Q = 15  # Q^T of the dense output over the last step, 3 rows
R_YOLD = 18  # y at the last step's start (the dense output's y_old)
R_ZE = 19  # Z^T E / h
R_ERR = 20  # the error estimate
R_SCALE2 = 21  # atol + rtol max(|y|, |y_new|) (the error's norm)
R_ATOL = 22  # atol, broadcast
R_FX = 23  # f(t, y + error) after a rejection
R_DW = 24  # the Newton increment dW, 3 rows
R_PIV = 27  # the real LU's pivots, then the complex LU's (as floats)
R_LU = 29  # the real LU, n rows (the complex LU: the rows 0 .. n-1 of the complex array cw, row n scratch)
ROWS = 29
# slots of the scalar array s
S_T = 0  # t at the step's start [the time unit of fun]
S_H = 1  # the step tried (signed)
S_RTOL = 2
S_TOL = 3  # the Newton iteration's tolerance
S_K = 4  # the current Newton iteration (0-based)
S_NORM_OLD = 5  # the last iteration's |dW| (nan: none yet)
S_RATE = 6  # the convergence rate (nan: none yet)
S_NITER = 7  # the iterations of the last Newton solve
S_ERROR = 8  # the error estimate's norm of the converged step
S_T_OLD = 9  # the dense output's interval [t_old, t_old + h_dense]
S_H_DENSE = 10
SLOTS = 11
# outcomes of a Newton iteration
CONTINUE = 0  # the next stage states are filled in
FAILED = 1  # diverging, too slow, a non-finite stage derivative, or out of iterations
CONVERGED = 2  # converged, the error estimate's norm > 1 (s[S_ERROR])
ACCEPTED = 3  # converged with the error's norm <= 1: the step is taken (y_new in the stage array's row 3)
NOT_FINITE = 4  # a linear system's right-hand side is not finite (scipy's lu_solve raises)
NOT_FINITE_MESSAGE = "array must not contain infs or NaNs"  # scipy's (numpy's asarray_chkfinite)
SFMIN = np.finfo(float).tiny  # LAPACK's safe minimum: below it a pivot divides instead of scaling


# ----------------------------------------------------------------------------- compiled linear algebra
@njit
def lu_factor(a: Array, piv: Array) -> int:
    """LU factorisation with partial pivoting of the square ``a`` (real or complex) in place (L
    below the unit diagonal, U on and above it) in LAPACK ``dgetf2`` / ``zgetf2``'s order: the pivot
    maximises |re| + |im| (|a| for a real ``a``, the imaginary part being 0); the row interchanges
    in ``piv`` (n,) as floats (row k swapped with row piv[k]). Returns 0, or 1 + the first column
    whose pivot is exactly zero (LAPACK's ``info > 0``: the factors are complete, a solve divides
    by that zero). numba compiles it once per dtype."""
    n = a.shape[0]
    info = 0
    for k in range(n):
        p = k
        amax = abs(a[k, k].real) + abs(a[k, k].imag)
        for i in range(k + 1, n):
            v = abs(a[i, k].real) + abs(a[i, k].imag)
            if v > amax:
                amax, p = v, i
        piv[k] = p
        if a[p, k] != 0.0:
            if p != k:
                for j in range(n):
                    a[k, j], a[p, j] = a[p, j], a[k, j]
            d = a[k, k]
            if abs(d) >= SFMIN:
                r = 1.0 / d
                for i in range(k + 1, n):
                    a[i, k] *= r
            else:
                for i in range(k + 1, n):
                    a[i, k] /= d
        elif info == 0:
            info = k + 1
        for i in range(k + 1, n):
            m = a[i, k]
            if m != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= m * a[k, j]
    return info


lu_real = lu_factor  # the real system's factorisation (dgetf2)
lu_complex = lu_factor  # the complex one's (zgetf2)


@njit
def lu_solve(a: Array, piv: Array, b: Array) -> None:
    """Solve (P L U) x = b in place from :func:`lu_factor`'s factors and pivots (real or complex;
    numba compiles it once per dtype)."""
    n = a.shape[0]
    for k in range(n):
        p = int(piv[k])
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= a[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * b[j]
        b[i] = acc / a[i, i]


lu_solve_real = lu_solve  # with lu_real's factors
lu_solve_complex = lu_solve  # with lu_complex's factors


@njit
def rms_norm(x: Array, scale: Array) -> float:
    """scipy's norm(x / scale) for x (rows, n), scale (n,): sqrt(sum((x / scale)^2) / size)
    (as sqrt(sum) / sqrt(size))."""
    rows, n = x.shape
    acc = 0.0
    for i in range(rows):
        for j in range(n):
            v = x[i, j] / scale[j]
            acc += v * v
    return math.sqrt(acc) / (rows * n) ** 0.5


# ----------------------------------------------------------------------------- compiled steps
@njit
def factorize(jac: Array, h: float, w: Array, cw: NDArray[np.complex128]) -> int:
    """LU of MU_REAL / h I - J (w's rows R_LU ..., pivots in row R_PIV) and of MU_COMPLEX / h I - J
    (cw's rows 0 .. n-1, pivots in w's row R_PIV + 1), formed as scipy's ``MU / h * I - J``.
    Returns -1 when a matrix is not finite (scipy's lu_factor raises), else the first zero
    pivot's info of either (0: none)."""
    n = jac.shape[0]
    lur = w[R_LU : R_LU + n]
    luc = cw[:n]
    mr = MU_REAL / h
    mc = complex(MU_COMPLEX_RE / h, MU_COMPLEX_IM / h)
    for i in range(n):
        for j in range(n):
            eye = 1.0 if i == j else 0.0
            lur[i, j] = mr * eye - jac[i, j]
            luc[i, j] = mc * eye - jac[i, j]
            if not (math.isfinite(lur[i, j]) and math.isfinite(luc[i, j].real) and math.isfinite(luc[i, j].imag)):
                return -1
    info_r = lu_real(lur, w[R_PIV])
    info_c = lu_complex(luc, w[R_PIV + 1])
    return info_r if info_r else info_c


@njit
def newton_start(w: Array, s: Array, stages: Array, guess: int) -> None:
    """Start the collocation system's Newton iteration (scipy's solve_collocation_system) at
    (t, h) = s[S_T], s[S_H] from Z0: zero (``guess`` 0, the first step), the last step's
    collocation polynomial at t + h C (1), or the stored Z0 again (2: a retry with a fresh
    Jacobian); with guess 0 or 1 also the norm's scale atol + rtol |y|. Writes the first stage
    states y + Z0 into ``stages`` rows 0-2 and W = T^-1 Z0."""
    n = w.shape[1]
    t, h = s[S_T], s[S_H]
    if guess == 0:
        for i in range(3):
            for j in range(n):
                w[R_Z0 + i, j] = 0.0
    elif guess == 1:
        t_old, hd = s[S_T_OLD], s[S_H_DENSE]
        for i in range(3):
            x = (t + h * C[i] - t_old) / hd
            p1 = x
            p2 = p1 * x
            p3 = p2 * x
            for j in range(n):
                yi = w[R_Q, j] * p1 + w[R_Q + 1, j] * p2 + w[R_Q + 2, j] * p3 + w[R_YOLD, j]
                w[R_Z0 + i, j] = yi - w[R_Y, j]
    if guess != 2:
        rtol = s[S_RTOL]
        for j in range(n):
            w[R_SCALE, j] = w[R_ATOL, j] + abs(w[R_Y, j]) * rtol
    for j in range(n):
        z0, z1, z2 = w[R_Z0, j], w[R_Z0 + 1, j], w[R_Z0 + 2, j]
        for i in range(3):
            w[R_W + i, j] = TI[i, 0] * z0 + TI[i, 1] * z1 + TI[i, 2] * z2
            w[R_Z + i, j] = w[R_Z0 + i, j]
            stages[i, j] = w[R_Y, j] + w[R_Z0 + i, j]
    s[S_K] = 0.0
    s[S_NORM_OLD] = np.nan
    s[S_RATE] = np.nan


@njit
def error_estimate(w: Array, s: Array) -> float:
    """The embedded error estimate of the converged step: error = (MU_REAL / h I - J)^-1
    (f + Z^T E / h) (row R_ERR), its norm in atol + rtol max(|y|, |y_new|). -1 when
    f + Z^T E / h is not finite (scipy's lu_solve raises)."""
    n = w.shape[1]
    h, rtol = s[S_H], s[S_RTOL]
    err = w[R_ERR]
    for j in range(n):
        ze = (w[R_Z, j] * E[0] + w[R_Z + 1, j] * E[1] + w[R_Z + 2, j] * E[2]) / h
        w[R_ZE, j] = ze
        err[j] = w[R_F, j] + ze
        if not math.isfinite(err[j]):
            return -1.0
        y_new = w[R_Y, j] + w[R_Z + 2, j]
        w[R_SCALE2, j] = w[R_ATOL, j] + max(abs(w[R_Y, j]), abs(y_new)) * rtol
    lu_solve_real(w[R_LU : R_LU + n], w[R_PIV], err)
    return rms_norm(w[R_ERR : R_ERR + 1], w[R_SCALE2])


@njit
def error_again(w: Array) -> float:
    """After a rejected step whose error is still > 1: the error estimate again from
    f(t, y + error) (row R_FX): (MU_REAL / h I - J)^-1 (f(t, y + error) + Z^T E / h), its norm.
    -1 when that right-hand side is not finite."""
    n = w.shape[1]
    err = w[R_ERR]
    for j in range(n):
        err[j] = w[R_FX, j] + w[R_ZE, j]
        if not math.isfinite(err[j]):
            return -1.0
    lu_solve_real(w[R_LU : R_LU + n], w[R_PIV], err)
    return rms_norm(w[R_ERR : R_ERR + 1], w[R_SCALE2])


@njit
def accept(w: Array, s: Array, y_new: Array) -> None:
    """Take the step: y_old = y, y = y_new = y + Z[2] (also into ``y_new``), the dense output
    Q = Z^T P over [t, t + h]."""
    n = w.shape[1]
    for j in range(n):
        z0, z1, z2 = w[R_Z, j], w[R_Z + 1, j], w[R_Z + 2, j]
        for m in range(3):
            w[R_Q + m, j] = z0 * P[0, m] + z1 * P[1, m] + z2 * P[2, m]
        w[R_YOLD, j] = w[R_Y, j]
        y_new[j] = w[R_Y, j] + z2
        w[R_Y, j] = y_new[j]
    s[S_T_OLD] = s[S_T]
    s[S_H_DENSE] = s[S_H]  # t_new - t


@njit
def newton_iteration(w: Array, s: Array, cw: NDArray[np.complex128], stages: Array) -> int:
    """One Newton iteration on the collocation system from the stage derivatives F (rows R_FS):
    the real and complex solves for dW, its norm, the rate test (stop when the rate is >= 1 or
    the predicted error after the remaining iterations exceeds the tolerance), W += dW,
    Z = T W, the convergence test (rate / (1 - rate) |dW| < tol). Sets s[S_NITER] and s[S_RATE].

    Returns CONTINUE with the next stage states y + Z in ``stages`` rows 0-2, FAILED or
    NOT_FINITE; once converged, the error estimate (:func:`error_estimate`, its norm in
    s[S_ERROR]) and, when its norm is <= 1 (the step is taken whatever came before), the step
    (:func:`accept`, y_new into ``stages`` row 3): ACCEPTED, else CONVERGED."""
    n = w.shape[1]
    k = int(s[S_K])
    s[S_NITER] = k + 1
    for i in range(3):
        for j in range(n):
            if not math.isfinite(w[R_FS + i, j]):
                return FAILED
    h = s[S_H]
    mr = MU_REAL / h
    mc = complex(MU_COMPLEX_RE / h, MU_COMPLEX_IM / h)
    fr = w[R_DW]
    fc = cw[n]
    finite = True
    for j in range(n):
        f0, f1, f2 = w[R_FS, j], w[R_FS + 1, j], w[R_FS + 2, j]
        fr[j] = (f0 * TI[0, 0] + f1 * TI[0, 1] + f2 * TI[0, 2]) - mr * w[R_W, j]
        fcj = complex(f0 * TI[1, 0] + f1 * TI[1, 1] + f2 * TI[1, 2], f0 * TI[2, 0] + f1 * TI[2, 1] + f2 * TI[2, 2])
        fc[j] = fcj - mc * complex(w[R_W + 1, j], w[R_W + 2, j])
        if not (math.isfinite(fr[j]) and math.isfinite(fc[j].real) and math.isfinite(fc[j].imag)):
            finite = False
    if not finite:
        return NOT_FINITE
    lu_solve_real(w[R_LU : R_LU + n], w[R_PIV], fr)
    lu_solve_complex(cw[:n], w[R_PIV + 1], fc)
    for j in range(n):
        w[R_DW + 1, j] = fc[j].real
        w[R_DW + 2, j] = fc[j].imag
    dw_norm = rms_norm(w[R_DW : R_DW + 3], w[R_SCALE])
    tol = s[S_TOL]
    has_rate = k > 0  # scipy: dW_norm_old is not None
    rate = dw_norm / s[S_NORM_OLD] if has_rate else np.nan
    if has_rate:
        s[S_RATE] = rate
        if rate >= 1.0 or math.pow(rate, float(NEWTON_MAXITER - k)) / (1.0 - rate) * dw_norm > tol:
            return FAILED
    for j in range(n):
        w0 = w[R_W, j] + w[R_DW, j]
        w1 = w[R_W + 1, j] + w[R_DW + 1, j]
        w2 = w[R_W + 2, j] + w[R_DW + 2, j]
        w[R_W, j], w[R_W + 1, j], w[R_W + 2, j] = w0, w1, w2
        for i in range(3):
            w[R_Z + i, j] = T[i, 0] * w0 + T[i, 1] * w1 + T[i, 2] * w2
    if dw_norm == 0.0 or (has_rate and rate / (1.0 - rate) * dw_norm < tol):
        error_norm = error_estimate(w, s)
        if error_norm < 0.0:
            return NOT_FINITE
        s[S_ERROR] = error_norm
        if error_norm > 1.0:  # (a nan norm is accepted, as scipy's "if error_norm > 1" does)
            return CONVERGED
        accept(w, s, stages[3])
        return ACCEPTED
    s[S_NORM_OLD] = dw_norm
    if k + 1 == NEWTON_MAXITER:
        return FAILED
    s[S_K] = k + 1
    for i in range(3):
        for j in range(n):
            stages[i, j] = w[R_Y, j] + w[R_Z + i, j]
    return CONTINUE


@njit
def dense_values(q: Array, y_old: Array, t_old: float, h: float, t: Array) -> Array:
    """y(t) = y_old + Q (x, x^2, x^3), x = (t - t_old) / h, at the times ``t`` (m,): (n, m)."""
    n, m = y_old.shape[0], t.shape[0]
    out = np.empty((n, m))
    for k in range(m):
        x = (t[k] - t_old) / h
        p1 = x
        p2 = p1 * x
        p3 = p2 * x
        for j in range(n):
            out[j, k] = q[j, 0] * p1 + q[j, 1] * p2 + q[j, 2] * p3 + y_old[j]
    return out


@njit
def fill_outputs(w: Array, s: Array, t: float, t_eval: Array, i: int, y_out: Array) -> int:
    """After a step to ``t``: y at the output times t_eval[i], t_eval[i + 1], ... <= t from the
    step's collocation polynomial (:func:`dense_values`'s arithmetic on the rows R_Q, R_YOLD and
    the slots S_T_OLD, S_H_DENSE) into the columns of ``y_out`` (n, len(t_eval)); returns the
    index of the first output time after t (numpy's searchsorted(t_eval, t, "right"))."""
    n, m = w.shape[1], t_eval.shape[0]
    t_old, h = s[S_T_OLD], s[S_H_DENSE]
    while i < m and t_eval[i] <= t:
        x = (t_eval[i] - t_old) / h
        p1 = x
        p2 = p1 * x
        p3 = p2 * x
        for j in range(n):
            y_out[j, i] = w[R_Q, j] * p1 + w[R_Q + 1, j] * p2 + w[R_Q + 2, j] * p3 + w[R_YOLD, j]
        i += 1
    return i


def predict_factor(h_abs: float, h_abs_old: float | None, error_norm: float, error_norm_old: float | None) -> float:
    """The step-size factor (Hairer & Wanner Sec. IV.8, eq. 8.25: Gustafsson's predictive
    controller when the previous step's size and error are known, else the classical one),
    scipy's predict_factor on Python floats (error_norm = 0 gives inf, as numpy's)."""
    if error_norm_old is None or h_abs_old is None or error_norm == 0:
        multiplier = 1.0
    else:
        multiplier = h_abs / h_abs_old * (error_norm_old / error_norm) ** 0.25
    return min(1.0, multiplier) * (math.inf if error_norm == 0 else error_norm**-0.25)


class CompiledRadauDenseOutput(DenseOutput):
    """The cubic collocation polynomial over one step (scipy's RadauDenseOutput), compiled."""

    def __init__(self, t_old: float, t: float, y_old: Array, Q: Array) -> None:
        super().__init__(t_old, t)
        self.h = t - t_old
        self.Q = Q
        self.order = Q.shape[1] - 1
        self.y_old = y_old

    def _call_impl(self, t: Array) -> Array:
        if t.ndim == 0:
            return dense_values(self.Q, self.y_old, self.t_old, self.h, np.array([t], dtype=float))[:, 0]
        return dense_values(self.Q, self.y_old, self.t_old, self.h, np.ascontiguousarray(t, dtype=float))


class CompiledRadau(OdeSolver):
    """Implicit Runge-Kutta method of the Radau IIA family of order 5: scipy's ``Radau``
    (same parameters, attributes, results to rounding) with its own algebra compiled.

    Use it as ``solve_ivp(fun, t_span, y0, method=CompiledRadau, jac=...)`` or directly:
    ``CompiledRadau(fun, t0, y0, t_bound, rtol=, atol=, jac=, first_step=)`` then ``step()``,
    ``dense_output()``, ``t``, ``y``, ``status``, ``nfev``, ``njev``, ``nlu``, ``step_size``,
    ``h_abs`` (the next step's size), or :meth:`integrate` (solve_ivp's result with ``t_eval``,
    without its per-step overhead). The Newton iteration calls ``fun`` itself (not through
    OdeSolver's ``fun`` wrapper), counting ``nfev`` as scipy does.

    Parameters are scipy's Radau's: ``fun(t, y)`` -> (n,); ``jac``: a callable ``jac(t, y)``
    -> (n, n), a constant (n, n) array, or None (scipy's finite differences,
    ``scipy.integrate._ivp.common.num_jac``, as scipy's Radau does); ``first_step`` (None:
    scipy's select_initial_step), ``max_step``, ``rtol``, ``atol`` (scalar or (n,)),
    ``vectorized``.

    Raises:
        ValueError: scipy's errors for bad input (y0 not 1-D, complex or not finite, atol's
            shape or sign, first_step or max_step not > 0, jac's shape), and scipy's
            "array must not contain infs or NaNs" where scipy's LU raises it.
        ParameterError: a sparse ``jac`` or a ``jac_sparsity`` (use scipy's Radau).
    """

    def __init__(
        self,
        fun: Callable[[float, Array], Any],
        t0: float,
        y0: Any,
        t_bound: float,
        max_step: float = np.inf,
        rtol: float = 1e-3,
        atol: float | Array = 1e-6,
        jac: Callable[[float, Array], Any] | Array | None = None,
        jac_sparsity: Any = None,
        vectorized: bool = False,
        first_step: float | None = None,
        **extraneous: Any,
    ) -> None:
        warn_extraneous(extraneous)
        super().__init__(fun, t0, y0, t_bound, vectorized)
        # the Newton iteration calls the user's fun itself (nfev counted there): its results go
        # straight into the stage-derivative rows, the float conversion numpy's assignment
        self.stage_fun: Callable[[float, Array], Any] = self.fun_single if vectorized else fun
        if jac_sparsity is not None or issparse(jac):
            what = "jac_sparsity" if jac_sparsity is not None else "jac"
            raise ParameterError(
                f"CompiledRadau takes a dense Jacobian only, got a sparse {what}: use scipy's Radau "
                "(method='Radau') for sparse Jacobians",
                name=what,
            )
        self.y_old: Array | None = None
        self.max_step = validate_max_step(max_step)
        self.rtol, self.atol = validate_tol(rtol, atol, self.n)
        self.f = self.fun(self.t, self.y)
        if first_step is None:
            self.h_abs = select_initial_step(
                self.fun, self.t, self.y, t_bound, max_step, self.f, self.direction, 3, self.rtol, self.atol
            )
        else:
            self.h_abs = validate_first_step(first_step, t0, t_bound)
        self.h_abs_old: float | None = None
        self.error_norm_old: float | None = None
        self.newton_tol = max(10 * EPS / rtol, min(0.03, rtol**0.5))
        n = self.n
        self.w = np.zeros((ROWS + n, n))
        self.w[R_Y] = self.y
        self.w[R_F] = self.f
        self.w[R_ATOL] = self.atol
        self.s = np.zeros(SLOTS)
        self.s[S_RTOL] = float(self.rtol)
        self.s[S_TOL] = self.newton_tol
        self.cw = np.zeros((n + 1, n), dtype=np.complex128)
        self.stage_f_rows = (self.w[R_FS], self.w[R_FS + 1], self.w[R_FS + 2])  # views made once
        self.jac_factor: Array | None = None
        self.jac, self.J = self.validate_jac(jac)
        self.current_jac = True
        self.lu_valid = False
        self.has_dense = False

    def validate_jac(self, jac: Any) -> tuple[Callable[[float, Array, Array | None], Array] | None, Array]:
        """(the Jacobian's callable jac(t, y, f) or None when constant, J at (t0, y0)), as scipy's
        Radau._validate_jac for dense Jacobians; J contiguous float64 (n, n), its shape checked
        at every call (scipy checks the first)."""
        t0, y0, n = self.t, self.y, self.n

        def checked(J: Any) -> Array:
            J = np.ascontiguousarray(J, dtype=float)
            if J.shape != (n, n):
                raise ValueError(f"`jac` is expected to have shape {(n, n)}, but actually has {J.shape}.")
            return J

        if jac is None:

            def jac_wrapped(t: float, y: Array, f: Array | None) -> Array:
                self.njev += 1
                J, self.jac_factor = num_jac(self.fun_vectorized, t, y, f, self.atol, self.jac_factor, None)
                return np.ascontiguousarray(J, dtype=float)

            return jac_wrapped, jac_wrapped(t0, y0, self.f)
        if callable(jac):
            J0 = jac(t0, y0)
            self.njev = 1
            if issparse(J0):
                raise ParameterError(
                    "CompiledRadau takes a dense Jacobian only, got a sparse one from jac: use scipy's Radau "
                    "(method='Radau') for sparse Jacobians",
                    name="jac",
                )

            def jac_called(t: float, y: Array, _: Array | None = None) -> Array:
                self.njev += 1
                return checked(jac(t, y))

            return jac_called, checked(J0)
        return None, checked(jac)

    def factor(self, h: float) -> None:
        """LU of MU_REAL / h I - J and MU_COMPLEX / h I - J (two LU, as scipy counts them)."""
        self.nlu += 2
        info = factorize(self.J, h, self.w, self.cw)
        if info < 0:
            raise ValueError(NOT_FINITE_MESSAGE)
        if info > 0:
            warnings.warn(f"Diagonal number {info} is exactly zero. Singular matrix.", LinAlgWarning, stacklevel=3)
        self.lu_valid = True

    def newton(self, t: float, h: float, guess: int) -> tuple[int, Array]:
        """Solve the collocation system from Z0 (``guess``: see :func:`newton_start`): the last
        iteration's outcome (FAILED, CONVERGED or ACCEPTED) and the last stage array (its row 3:
        y_new when ACCEPTED). The stage states given to ``fun`` are rows of a new array at every
        iteration (never changed after the call)."""
        w, s, cw, rhs, n = self.w, self.s, self.cw, self.stage_fun, self.n
        F0, F1, F2 = self.stage_f_rows
        c0, c1, c2 = C_NODES
        t0, t1, t2 = t + h * c0, t + h * c1, t + h * c2
        stages = np.empty((4, n))
        newton_start(w, s, stages, guess)
        nfev = self.nfev
        try:
            while True:
                nfev += 1
                F0[:] = rhs(t0, stages[0])
                nfev += 1
                F1[:] = rhs(t1, stages[1])
                nfev += 1
                F2[:] = rhs(t2, stages[2])
                stages = np.empty((4, n))
                code = newton_iteration(w, s, cw, stages)
                if code != CONTINUE:
                    if code == NOT_FINITE:
                        raise ValueError(NOT_FINITE_MESSAGE)
                    return code, stages
        finally:
            self.nfev = nfev

    def _step_impl(self) -> tuple[bool, str | None]:
        # Python floats (the same values): numpy's scalars (np.sign's direction) cost several
        # times more per operation
        t = float(self.t)
        w, s = self.w, self.s
        direction, t_bound = float(self.direction), float(self.t_bound)
        max_step = self.max_step
        min_step = 10 * abs(math.nextafter(t, direction * math.inf) - t)
        if self.h_abs > max_step:
            h_abs, h_abs_old, error_norm_old = max_step, None, None
        elif self.h_abs < min_step:
            h_abs, h_abs_old, error_norm_old = min_step, None, None
        else:
            h_abs, h_abs_old, error_norm_old = float(self.h_abs), self.h_abs_old, self.error_norm_old
        current_jac = self.current_jac
        jac = self.jac
        rejected = False
        s[S_T] = t
        while True:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            h = h_abs * direction
            t_new = t + h
            if direction * (t_new - t_bound) > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            s[S_H] = h
            guess = 1 if self.has_dense else 0
            while True:
                if not self.lu_valid:
                    self.factor(h)
                code, stages = self.newton(t, h, guess)
                guess = 2
                if code != FAILED or current_jac:
                    break
                self.J = jac(t, self.y, self.f)  # type: ignore[misc]
                current_jac = True
                self.lu_valid = False
            if code == FAILED:
                h_abs *= 0.5
                self.lu_valid = False
                continue
            n_iter = int(s[S_NITER])
            error_norm = float(s[S_ERROR])
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            if code == CONVERGED and rejected:  # error_norm > 1 after a rejection: estimated again
                w[R_FX] = self.fun(t, w[R_Y] + w[R_ERR])
                error_norm = error_again(w)
                if error_norm < 0:
                    raise ValueError(NOT_FINITE_MESSAGE)
                if not error_norm > 1:
                    accept(w, s, stages[3])
                    code = ACCEPTED
            if code == ACCEPTED:
                break
            factor = predict_factor(h_abs, h_abs_old, error_norm, error_norm_old)
            h_abs *= max(MIN_FACTOR, safety * factor)
            self.lu_valid = False
            rejected = True
        y_new = stages[3]
        rate = float(s[S_RATE])
        recompute_jac = jac is not None and n_iter > 2 and rate > 1e-3
        factor = predict_factor(h_abs, h_abs_old, error_norm, error_norm_old)
        factor = min(MAX_FACTOR, safety * factor)
        if not recompute_jac and factor < 1.2:
            factor = 1
        else:
            self.lu_valid = False
        self.nfev += 1
        f_new = self.fun_single(t_new, y_new)
        w[R_F] = f_new
        if recompute_jac:
            self.J = jac(t_new, y_new, f_new)  # type: ignore[misc]
            current_jac = True
        elif jac is not None:
            current_jac = False
        self.h_abs_old = self.h_abs
        self.error_norm_old = error_norm
        self.h_abs = h_abs * factor
        self.y_old = self.y
        self.t = t_new
        self.y = y_new
        self.f = f_new
        self.current_jac = current_jac
        self.t_old = t
        self.has_dense = True
        return True, None

    def integrate(self, t_eval: Any) -> OdeResult:
        """Step to t_bound, filling the state at the output times ``t_eval`` [the time unit of
        fun] (1-D, increasing, within [t, t_bound]) from each step's collocation polynomial in
        compiled code: what ``solve_ivp(fun, (t, t_bound), y, method=CompiledRadau,
        t_eval=t_eval, ...)`` returns, to the last bit (the same steps, the same polynomial at
        the same times), without solve_ivp's per-step dense-output object, search and
        concatenation. (A zero span gives the state at t0 for an output time t0, where
        solve_ivp's bookkeeping drops it.)

        Returns:
            scipy's OdeResult: ``t`` (m,) the output times reached, ``y`` (n, m) the states
            there, ``status`` (0: t_bound reached, -1: a step failed), ``message`` (solve_ivp's),
            ``success``, ``nfev``, ``njev``, ``nlu``; ``sol``, ``t_events``, ``y_events`` None.

        Raises:
            ParameterError: ``t_eval`` not 1-D, not finite, not increasing, outside
                [t, t_bound], or the span not forward (use solve_ivp for a backward one).
        """
        te = np.asarray(t_eval, dtype=float)
        if te.ndim != 1 or not np.isfinite(te).all():
            raise ParameterError(f"t_eval must be a 1-D array of finite times, got shape {te.shape}", name="t_eval")
        if self.direction < 0:
            raise ParameterError(
                f"integrate runs forward only, got t = {self.t} > t_bound = {self.t_bound}: use solve_ivp",
                name="t_bound",
            )
        if te.size and (te[0] < self.t or te[-1] > self.t_bound):
            raise ParameterError(
                f"t_eval must lie within [{self.t}, {self.t_bound}], got [{te[0]}, {te[-1]}]", name="t_eval"
            )
        if np.any(np.diff(te) <= 0):
            raise ParameterError("t_eval must be strictly increasing", name="t_eval")
        te = np.ascontiguousarray(te)
        m = te.shape[0]
        y_out = np.empty((self.n, m))
        w, s = self.w, self.s
        i, status, message = 0, None, None
        while status is None:
            message = self.step()
            if self.status == "finished":
                status = 0
            elif self.status == "failed":
                status = -1
                break
            t = self.t
            if self.n == 0 or t == self.t_old:  # no step taken: solve_ivp's ConstantDenseOutput
                while i < m and te[i] <= t:
                    y_out[:, i] = self.y
                    i += 1
            else:
                i = fill_outputs(w, s, t, te, i, y_out)
        return OdeResult(
            t=te[:i].copy(),
            y=y_out[:, :i].copy() if i < m else y_out,
            sol=None,
            t_events=None,
            y_events=None,
            nfev=self.nfev,
            njev=self.njev,
            nlu=self.nlu,
            status=status,
            message=SOLVE_IVP_MESSAGES.get(status, message),
            success=status >= 0,
        )

    @property
    def Z(self) -> Array:
        """The last step's stage increments Z (3, n) (a copy)."""
        return self.w[R_Z : R_Z + 3].copy()

    def _dense_output_impl(self) -> CompiledRadauDenseOutput:
        q = np.ascontiguousarray(self.w[R_Q : R_Q + 3].T)
        return CompiledRadauDenseOutput(self.t_old, self.t, self.y_old, q)  # type: ignore[arg-type]
