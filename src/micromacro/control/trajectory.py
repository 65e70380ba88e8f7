"""A joint trajectory as a compiled cubic spline: positions, velocities and accelerations at t.

The joint PD's reference (:mod:`micromacro.control.pd`) and a prescribed motion given as a table
(:mod:`micromacro.control.prescribed`) evaluate it in compiled code: :class:`Spline` is the frozen
model (knots and the piecewise coefficients), :func:`evaluate` its evaluation. Outside the knots the
trajectory holds its end values at rest.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from ..exceptions import ParameterError
from ..jit import njit

Array = NDArray[np.float64]


class Spline(NamedTuple):
    """A cubic spline through k joint values at K knots (built by :func:`spline`).

    Attributes:
        knots: (K,) [s], strictly increasing.
        pieces: (K - 1, k, 4): on [knots[i], knots[i + 1]) the coefficients of dt^3, dt^2, dt, 1
            (dt = t - knots[i] [s]) of each joint [rad or m].
        first, last: (k,) the values held before the first knot and after the last.
    """

    knots: Array
    pieces: Array
    first: Array
    last: Array


def spline(times: ArrayLike, values: ArrayLike, what: str = "trajectory", *, at_rest: bool = True) -> Spline:
    """The :class:`Spline` through ``values`` (K, k) [rad or m] at ``times`` (K,) [s]: scipy's
    cubic spline with zero end velocities (``at_rest``, a rest-to-rest trajectory) or not-a-knot
    ends; one knot gives a constant.

    Raises:
        ParameterError: times not strictly increasing or not finite, values of another length or
            not finite (``what`` names the table in the message).
    """
    t = np.atleast_1d(np.asarray(times, dtype=float))
    y = np.asarray(values, dtype=float)
    if y.ndim == 1:
        y = y[:, None] if t.size > 1 or y.size == 1 else y[None, :]
    if t.ndim != 1 or y.ndim != 2 or y.shape[0] != t.size or t.size == 0:
        raise ParameterError(
            f"{what}: the values must be a (K, joints) table with one row per time, got times {t.shape} and "
            f"values {np.shape(values)}",
            name=what,
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ParameterError(f"{what}: every time [s] and value must be finite", name=what)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ParameterError(f"{what}: the times [s] must be strictly increasing, got {t.tolist()!r:.80}", name=what)
    if t.size == 1:
        knots = np.array([t[0], t[0] + 1.0])
        pieces = np.zeros((1, y.shape[1], 4))
        pieces[0, :, 3] = y[0]
    else:
        cs = CubicSpline(t, y, axis=0, bc_type="clamped" if at_rest else "not-a-knot")
        knots = np.array(cs.x, dtype=np.float64)
        pieces = np.ascontiguousarray(np.asarray(cs.c).transpose(1, 2, 0))  # (K - 1, k, 4)
    out = Spline(knots, pieces, np.array(y[0], dtype=np.float64), np.array(y[-1], dtype=np.float64))
    for a in out:
        a.setflags(write=False)
    return out


@njit(inline=True)
def interval(knots: Array, t: float) -> int:
    """The piece of ``t`` [s] by bisection: lo with knots[lo] <= t < knots[lo + 1] (``knots``
    ascending, knots[0] <= t < knots[-1])."""
    lo, hi = 0, knots.shape[0] - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if knots[mid] <= t:
            lo = mid
        else:
            hi = mid
    return lo


@njit
def evaluate(s: Spline, t: float, q: Array, v: Array, a: Array) -> None:
    """Positions q, velocities v and accelerations a of the spline ``s`` at ``t`` [s] into the
    (k,) arrays; the end values at rest outside the knots."""
    knots, pieces = s.knots, s.pieces
    n_knots, k = knots.shape[0], q.shape[0]
    if t < knots[0] or t > knots[n_knots - 1]:
        end = s.first if t < knots[0] else s.last
        for i in range(k):
            q[i] = end[i]
            v[i] = 0.0
            a[i] = 0.0
        return
    lo = interval(knots, t)
    dt = t - knots[lo]
    for i in range(k):
        c = pieces[lo, i]
        q[i] = ((c[0] * dt + c[1]) * dt + c[2]) * dt + c[3]
        v[i] = (3.0 * c[0] * dt + 2.0 * c[1]) * dt + c[2]
        a[i] = 6.0 * c[0] * dt + 2.0 * c[1]
