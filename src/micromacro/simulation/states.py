"""The check of a state handed to the simulation: its shape and finite values, in one line."""

from __future__ import annotations

import numpy as np

from ..exceptions import StateError
from ..model.robot import FlexibleRobot
from .loop import Array


def check_state(x: object, plant: FlexibleRobot, name: str = "x0", extra: int = 0) -> Array:
    """``x`` = [q; q'] (and ``extra`` controller states after them: z, theta_hat) as a float
    array of shape (2 n + extra,) with every value finite.

    Raises:
        StateError: one line naming the shape expected, or the coordinates (and rates) that
            are not finite.
    """
    n = plant.nq
    what = "[q; q']" if not extra else f"[q; q'; {extra} controller states]"
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise StateError(
            f"{name} must be an array of {2 * n + extra} numbers {what}, got {x!r:.60}", name=name
        ) from None
    if a.shape != (2 * n + extra,):
        raise StateError(f"{name} must have shape ({2 * n + extra},) = {what}, got {a.shape}", name=name, value=a)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        names = plant.coordinate_names
        shown = ", ".join(
            f"{names[i]}={a[i]}" if i < n else f"{names[i - n]}'={a[i]}" if i < 2 * n else f"state {i}={a[i]}"
            for i in bad[:8]
        )
        more = f" and {bad.size - 8} more" if bad.size > 8 else ""
        raise StateError(
            f"{name} is not finite at {shown}{more}; every coordinate [rad, m] and rate [rad/s, m/s] must be finite",
            name=name,
            value=a,
        )
    return a


def output_times(t0: float, t_final: float, output_dt: float) -> Array:
    """The output grid [s] of a run from ``t0`` to ``t_final`` at about ``output_dt``: the
    nearest whole number of intervals, at least one (a run shorter than half an interval still
    ends at ``t_final``)."""
    return np.linspace(t0, t_final, max(1, round((t_final - t0) / output_dt)) + 1)
