"""No torque: the free response (a release, a drift), tau = 0."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .protocol import ControllerData, TorqueController

Array = NDArray[np.float64]


class ZeroTorque(TorqueController):
    """tau = 0 [N m] on every actuator: the plant's free response. ``simulate(plant)`` with no
    controller uses it."""

    kind = "none"

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        return data.tau  # zeros, never written

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        return data.dtau  # zeros
