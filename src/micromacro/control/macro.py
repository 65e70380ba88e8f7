"""Macro torques U: computed torque of the rigid nominal robot along the rigid reference.

    U = S_U [ M_r(theta) (q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')) + h_r(theta, theta') ]

with M_r, h_r the rigid version of the nominal robot (Pinocchio's rigid model of the same URDF,
gravity as the nominal model has it), theta the measured joint angles, and the PD acting on the
macro joint errors only (Kp, Kd are zero on the micro joints). The bracket is one RNEA call; its
reference part q_r'' + Kp q_r + Kd q_r' is a single cubic spline in t (the reference's splines,
combined once), so that U costs one spline piece and one RNEA per evaluation.
"""

from __future__ import annotations

import bisect

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..model.robot import FlexibleRobot
from .config import MacroGains
from .reference import RigidReference

__all__ = ["MacroComputedTorque", "MacroGains"]

Array = NDArray[np.float64]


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
        m = self.macro
        consecutive = bool(m) and m == list(range(m[0], m[0] + len(m)))
        self._macro = slice(m[0], m[0] + len(m)) if consecutive else np.array(m, dtype=np.intp)
        self._knots, self._pieces = self._feedforward_pieces()

    def _feedforward_pieces(self) -> tuple[list[float], Array | None]:
        """q_r'' + Kp q_r + Kd q_r' on each grid interval as (n, 4) coefficients of (dt^3, dt^2, dt, 1),
        from the reference's cubic spline q_r = c0 dt^3 + c1 dt^2 + c2 dt + c3 (None: no spline)."""
        spline = getattr(self.reference, "_spline", None)
        c = getattr(spline, "c", None)
        if c is None or c.ndim != 3 or c.shape[0] != 4:
            return [], None
        kp, kd = self._kp[:, None], self._kd[:, None]
        c0, c1, c2, c3 = (np.asarray(ci).T for ci in c)  # each (n, N - 1)
        pieces = np.stack([kp * c0, kp * c1 + 3 * kd * c0, kp * c2 + 2 * kd * c1 + 6 * c0, kp * c3 + kd * c2 + 2 * c1])
        return [float(x) for x in spline.x], np.ascontiguousarray(pieces.transpose(2, 1, 0))  # (N - 1, n, 4)

    def _feedforward(self, t: float) -> Array:
        """q_r''(t) + Kp q_r(t) + Kd q_r'(t) [rad/s^2]."""
        knots = self._knots
        if self._pieces is None or not knots[0] < t < knots[-1]:
            qr, dqr, ddqr = self.reference(t)  # at rest outside the grid
            return ddqr + self._kp * qr + self._kd * dqr
        i = bisect.bisect_right(knots, t) - 1
        dt = t - knots[i]
        return self._pieces[i].dot(np.array((dt * dt * dt, dt * dt, dt, 1.0)))

    def __call__(self, t: float, theta: Array, dtheta: Array) -> Array:
        """U [N m], shape (len(macro),), from the measured joint angles [rad] and rates [rad/s]."""
        # q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')
        acc = self._feedforward(t) - self._kp * theta - self._kd * dtheta
        tau = pin.rnea(self._model, self._data, theta, dtheta, acc)
        return tau[self._macro]
