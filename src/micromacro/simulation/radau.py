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

The compiled steps, the method's constants and the solver's state layout are
:mod:`micromacro.simulation.radau_steps` (re-exported here: ``predict_factor``, the LU aliases
``lu_real`` ... and the rows such as ``R_F``).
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
from .radau_steps import (
    ACCEPTED,
    C_NODES,
    CONTINUE,
    CONVERGED,
    FAILED,
    MAX_FACTOR,
    MIN_FACTOR,
    NEWTON_MAXITER,
    NOT_FINITE,
    NOT_FINITE_MESSAGE,
    R_ATOL,
    R_ERR,
    R_F,
    R_FS,
    R_FX,
    R_Q,
    R_Y,
    R_Z,
    ROWS,
    S_ERROR,
    S_H,
    S_NITER,
    S_RATE,
    S_RTOL,
    S_T,
    S_TOL,
    SLOTS,
    accept,
    dense_values,
    error_again,
    factorize,
    fill_outputs,
    lu_complex,
    lu_real,
    lu_solve_complex,
    lu_solve_real,
    newton_iteration,
    newton_start,
    predict_factor,
)

Array = NDArray[np.float64]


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

    # OdeSolver's state, set by its __init__ and by step() (scipy.integrate is read as untyped,
    # pyproject.toml [tool.mypy]): the time [s], the state, the previous step's time
    t: float
    y: Array
    t_old: float | None
    nfev: int
    njev: int
    nlu: int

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
                if code != FAILED or current_jac or jac is None:  # no jac: current_jac is always True
                    break
                self.J = jac(t, self.y, self.f)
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
        if recompute_jac and jac is not None:
            self.J = jac(t_new, y_new, f_new)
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
        if self.t_old is None or self.y_old is None:  # OdeSolver.dense_output checks it first
            raise RuntimeError("Dense output is available after a successful step was made.")
        q = np.ascontiguousarray(self.w[R_Q : R_Q + 3].T)
        return CompiledRadauDenseOutput(self.t_old, self.t, self.y_old, q)


__all__ = [
    "R_F",
    "CompiledRadau",
    "CompiledRadauDenseOutput",
    "lu_complex",
    "lu_real",
    "lu_solve_complex",
    "lu_solve_real",
    "predict_factor",
]
