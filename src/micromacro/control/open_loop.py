"""Open-loop torques: a table of actuator torques over time, interpolated linearly."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.robot import FlexibleRobot
from .protocol import ControllerData, TorqueController
from .trajectory import interval

Array = NDArray[np.float64]


class TorqueTable(NamedTuple):
    """times (K,) [s], strictly increasing; torques (K, m) [N m, N]."""

    times: Array
    torques: Array


@njit
def interpolate(table: TorqueTable, t: float, out: Array) -> None:
    """The torques at ``t`` [s] into ``out`` (m,): linear between the table's times, its first
    row before them and its last after."""
    times, tau = table.times, table.torques
    k = times.shape[0]
    if t <= times[0] or k == 1:
        out[:] = tau[0]
        return
    if t >= times[k - 1]:
        out[:] = tau[k - 1]
        return
    lo = interval(times, t)
    hi = lo + 1
    w = (t - times[lo]) / (times[hi] - times[lo])
    for j in range(out.shape[0]):
        out[j] = (1.0 - w) * tau[lo, j] + w * tau[hi, j]


class OpenLoopTorques(TorqueController):
    """tau(t) [N m, N] from a table, linear in time between its rows, held before the first and
    after the last; independent of the state (d tau / d x = 0).

    Args:
        robot: the robot the torques are for.
        times: (K,) [s], strictly increasing.
        torques: (K, m) [N m, N], one column per actuator (``robot.actuator_names``).
    """

    kind = "open-loop"

    def __init__(self, robot: FlexibleRobot, times: ArrayLike, torques: ArrayLike) -> None:
        super().__init__(robot)
        t = np.atleast_1d(np.asarray(times, dtype=float))
        tau = np.asarray(torques, dtype=float)
        if tau.ndim == 1 and self.m == 1 and tau.size == t.size:
            tau = tau[:, None]
        if t.ndim != 1 or t.size == 0 or tau.shape != (t.size, self.m):
            raise ControlError(
                f"open-loop torques must be a ({t.size}, {self.m}) table: one row per time, one column per actuator "
                f"({', '.join(self.actuator_names)}), got {np.shape(torques)}",
                setting="torques",
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(tau))):
            raise ControlError("open-loop times [s] and torques [N m] must be finite", setting="torques")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise ControlError("open-loop times [s] must be strictly increasing", setting="times")
        self.table = TorqueTable(np.ascontiguousarray(t), np.ascontiguousarray(tau))

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        interpolate(self.table, t, data.tau)
        return data.tau

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        interpolate(self.table, t, data.tau)
        return data.dtau  # zeros: the torques do not depend on the state

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "times": self.table.times.tolist(), "torques": self.table.torques.tolist()}
