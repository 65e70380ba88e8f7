"""The library's one LU factorisation (partial pivoting, in place, compiled) and its solves.

LAPACK's ``dgetf2`` / ``zgetf2`` order (Golub & Van Loan, "Matrix Computations", Alg. 3.4.1): at
column k the pivot is the first row maximising |re| + |im| (|a| for a real matrix), the whole rows
are swapped, the multipliers below the diagonal are scaled by the pivot's reciprocal (divided by
the pivot when it is below LAPACK's safe minimum) and the trailing block updated where a
multiplier is not zero. The solve applies the row interchanges first, then the unit-lower and the
upper triangular substitutions (LAPACK's ``getrs``). numba compiles each once per dtype (real and
complex). Two users:

- the constraint law (:mod:`micromacro.control.law`): Mtilde (10) with p + 1 right-hand sides,
  :func:`solve`, which refuses a zero or non-finite pivot;
- the compiled Radau IIA (:mod:`micromacro.simulation.radau_steps`): the real and the complex
  system of each Newton iteration, :func:`lu_factor` and :func:`lu_solve`, as scipy's LAPACK
  calls do.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .jit import njit

Array = NDArray[np.float64]
SFMIN = np.finfo(float).tiny  # LAPACK's safe minimum: below it a pivot divides instead of scaling


@njit(inline=True)
def lu_factor(a: Array, piv: Array) -> int:
    """LU factorisation with partial pivoting of the square ``a`` (real or complex) in place (L
    below the unit diagonal, U on and above it); the row interchanges in ``piv`` (n,) as floats
    (row k swapped with row piv[k]). Returns 0, or 1 + the first column whose pivot is exactly
    zero (LAPACK's ``info > 0``: the factors are complete, a solve divides by that zero)."""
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


@njit(inline=True)
def lu_solve(a: Array, piv: Array, b: Array) -> None:
    """Solve (P L U) x = b in place for one right-hand side ``b`` (n,) from :func:`lu_factor`'s
    factors and pivots (real or complex)."""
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


@njit(inline=True)
def solve(a: Array, piv: Array, b: Array) -> bool:
    """Solve a X = b in place: ``a`` (n, n) overwritten by its factors (:func:`lu_factor`, row
    interchanges in ``piv`` (n,)), ``b`` (n, r) by X, column by column (:func:`lu_solve`). False
    (``b`` not written) when a pivot is zero or not finite (a singular or non-finite ``a``)."""
    if lu_factor(a, piv) != 0:
        return False
    for k in range(a.shape[0]):
        if not math.isfinite(a[k, k]):
            return False
    for c in range(b.shape[1]):
        lu_solve(a, piv, b[:, c])
    return True
