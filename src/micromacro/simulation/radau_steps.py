"""The compiled Radau IIA's constants, state layout and steps (:mod:`micromacro.simulation.radau`).

scipy's ``Radau`` (``scipy/integrate/_ivp/radau.py``; Hairer & Wanner, "Solving Ordinary
Differential Equations II", Sec. IV.8) as compiled functions on a few preallocated arrays: the
method's constants, the rows of the work array and the slots of the scalar array that hold the
solver's state, the factorisation of the two Newton matrices (the library's LU,
:mod:`micromacro.linalg`, in LAPACK's ``getf2`` order), one Newton iteration on the collocation
system, the embedded error estimate, the accepted step and the dense output's cubic.
:class:`~micromacro.simulation.radau.CompiledRadau` drives them from Python.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..jit import njit
from ..linalg import lu_factor, lu_solve

Array = NDArray[np.float64]

lu_real = lu_factor  # the real system's factorisation (dgetf2)
lu_complex = lu_factor  # the complex one's (zgetf2)
lu_solve_real = lu_solve  # with lu_real's factors
lu_solve_complex = lu_solve  # with lu_complex's factors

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


# ----------------------------------------------------------------------------- norms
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
