"""Macro torques U: computed torque of the rigid nominal robot along the rigid reference.

    U = S_U [ M_r(theta) (q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')) + h_r(theta, theta') ]

with M_r, h_r the rigid version of the nominal robot (Pinocchio's rigid model of the same URDF,
gravity as the nominal model has it), theta the measured joint angles, and the PD acting on the
macro joint errors only (Kp, Kd are zero on the micro joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..robot import FlexibleRobot
from .reference import RigidReference

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MacroGains:
    """PD gains of the macro joints' computed torque.

    Attributes:
        kp: stiffness [1/s^2] (acceleration per rad of joint error).
        kd: damping [1/s].
    """

    kp: float = 25.0
    kd: float = 10.0

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ControlError(f"macro gain {name} must be > 0, got {v}")


class MacroComputedTorque:
    """The macro law. ``rigid`` is the rigid version of the controller's nominal robot."""

    def __init__(self, rigid: FlexibleRobot, reference: RigidReference, macro: list[int], gains: MacroGains) -> None:
        self.rigid = rigid
        self.reference = reference
        self.macro = list(macro)
        self.gains = gains
        n = rigid.n_rigid
        self._kp = np.zeros(n)
        self._kd = np.zeros(n)
        self._kp[self.macro] = gains.kp
        self._kd[self.macro] = gains.kd
        self._model = rigid.model
        self._data = rigid.model.createData()

    def __call__(self, t: float, theta: Array, dtheta: Array) -> Array:
        """U [N m], shape (len(macro),), from the measured joint angles [rad] and rates [rad/s]."""
        qr, dqr, ddqr = self.reference(t)
        acc = ddqr + self._kp * (qr - theta) + self._kd * (dqr - dtheta)
        tau = pin.rnea(self._model, self._data, theta, dtheta, acc)
        return tau[self.macro]
