"""A Python callable as the controller: tau = f(t, q, v) (the slow path: one Python call per evaluation)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot
from .protocol import ControllerData, TorqueController

Array = NDArray[np.float64]


class TorqueFunction(TorqueController):
    """Any torque law written in Python: ``tau = f(t, q, v)`` with t [s], q [rad, m] (n,) and
    v [rad/s, m/s] (n,) of the plant, returning m actuator torques [N m, N].

    The slow path (a Python call per evaluation, and d tau / d x by forward differences, 2 n
    calls): write a :class:`~micromacro.control.protocol.TorqueController` with a compiled
    ``calc`` for speed. Its result equals the compiled controller of the same law to the
    integrator's rounding (``tests/test_controllers.py``: the joint PD, to 1e-9).

    Raises (when evaluated): :class:`ControlError` naming the time when ``f`` raises, returns
    another number of torques, or a value that is not finite.
    """

    kind = "function"

    def __init__(self, robot: FlexibleRobot, f: Callable[[float, Array, Array], object]) -> None:
        super().__init__(robot)
        if not callable(f):
            raise ControlError(f"TorqueFunction needs a callable tau = f(t, q, v), got {type(f).__name__}")
        self.f = f
        self.name = getattr(f, "__qualname__", type(f).__name__)

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        n = self.n
        try:
            tau = self.f(t, x[:n].copy(), x[n : 2 * n].copy())
            values = np.asarray(tau, dtype=float)
        except Exception as e:  # the user's code: any error, named with the time
            raise ControlError(
                f"the torque function {self.name} raised {type(e).__name__} at t = {t:.6g} s: {e}"
            ) from None
        if values.shape != (self.m,):
            raise ControlError(
                f"the torque function {self.name} returned shape {values.shape} at t = {t:.6g} s; it must return "
                f"{self.m} torques [N m] (one per actuator: {', '.join(self.actuator_names)})"
            )
        if not all(math.isfinite(v) for v in values):
            bad = [a for a, v in zip(self.actuator_names, values, strict=True) if not math.isfinite(v)]
            raise ControlError(
                f"the torque function {self.name} returned a non-finite torque for {', '.join(bad)} at t = {t:.6g} s"
            )
        data.tau[:] = values
        return data.tau

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "function": self.name}
