"""Prescribed joint motion: chosen joints driven along given q(t), q'(t), q''(t) exactly.

The prescribed joints leave the integrated state: the simulation
(:class:`micromacro.simulation.system.PrescribedSystem`) integrates the other coordinates of eq. (1)
with the prescribed ones inserted from their motion,

    M_ff q_f'' = (B tau_o)_f - h_f - M_fp a_p                                       (1, free rows)

and reports the torque that realises the motion from the prescribed rows,

    (B tau)_p = M_pf q_f'' + M_pp a_p + h_p                                         (1, prescribed rows)

(each prescribed joint must be driven by its own actuator; the other actuators apply no torque).
A motion is a callable ``t -> (q, v, a)`` [rad, rad/s, rad/s^2] (floats), a table (times [s],
positions [rad]) splined with zero end velocities (:mod:`micromacro.control.trajectory`), or one
of the profiles here (:class:`SpinUp`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot
from .pd import collocated_joints
from .protocol import ControllerData, TorqueController
from .trajectory import Spline, evaluate, spline

Array = NDArray[np.float64]
Motion = Callable[[float], tuple[float, float, float]]


class SpinUp:
    """The spin-up maneuver of Kane, Ryan and Banerjee (1987): the hub's rate rises smoothly from
    0 to ``rate`` over ``ramp_time`` and stays there,

        theta(t) = (W/T) [t^2/2 + (T/(2 pi))^2 (cos(2 pi t/T) - 1)]   (0 <= t <= T)
        theta(t) = W t - W T/2                                          (t > T)

    with W = ``rate`` [rad/s] and T = ``ramp_time`` [s]; at rest (theta = 0) before t = 0."""

    def __init__(self, rate: float, ramp_time: float) -> None:
        if not (math.isfinite(rate) and math.isfinite(ramp_time) and ramp_time > 0):
            raise ControlError(
                f"the spin-up needs a finite rate [rad/s] and a ramp_time > 0 [s], got {rate!r}, {ramp_time!r}"
            )
        self.rate, self.ramp_time = float(rate), float(ramp_time)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(theta [rad], theta' [rad/s], theta'' [rad/s^2]) at t [s]."""
        w, T = self.rate, self.ramp_time
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t <= T:
            c = 2.0 * math.pi / T
            theta = (w / T) * (t * t / 2.0 + (math.cos(c * t) - 1.0) / (c * c))
            return theta, (w / T) * (t - math.sin(c * t) / c), (w / T) * (1.0 - math.cos(c * t))
        return w * t - w * T / 2.0, w, 0.0

    def __repr__(self) -> str:
        return f"SpinUp(rate={self.rate:g}, ramp_time={self.ramp_time:g})"


class _Table:
    """A table motion: the spline's q, q', q'' at t."""

    def __init__(self, s: Spline) -> None:
        self.s = s
        self._q, self._v, self._a = np.zeros(1), np.zeros(1), np.zeros(1)

    def __call__(self, t: float) -> tuple[float, float, float]:
        evaluate(self.s, t, self._q, self._v, self._a)
        return float(self._q[0]), float(self._v[0]), float(self._a[0])


class PrescribedMotion(TorqueController):
    """Joints driven along prescribed motions (a hub spun up, a joint trajectory played back);
    the torque that realises each is reported, the other actuators apply none.

    Args:
        robot: the robot.
        motions: rigid joint -> its motion: a callable ``t -> (q, v, a)`` [rad, rad/s, rad/s^2],
            a (times [s], positions [rad]) table, or a profile such as :class:`SpinUp`.

    Raises:
        ControlError: a name that is not a rigid joint of the robot (the joints listed), a joint
            without its own actuator, a malformed table.
    """

    kind = "prescribed"

    def __init__(self, robot: FlexibleRobot, motions: Mapping[str, object]) -> None:
        super().__init__(robot)
        if not isinstance(motions, Mapping) or not motions:
            raise ControlError(
                "PrescribedMotion needs {joint: motion} for at least one joint; the rigid joints are "
                f"{', '.join(robot.rigid_joints)}"
            )
        joints = robot.rigid_joints
        actuated = collocated_joints(robot) if self.m else np.zeros(0, dtype=np.int64)
        self.joints: list[str] = []
        self.index: list[int] = []  # the prescribed coordinates
        self.actuator: list[int] = []  # the actuator of each
        self.motions: list[Motion] = []
        for name, motion in motions.items():
            if name not in joints:
                what = "a flexible link's mode" if name in robot.coordinate_names else "not a joint of the robot"
                raise ControlError(
                    f"prescribed joint {name!r} is {what}; the rigid joints are {', '.join(joints) or 'none'}",
                    setting="motions",
                )
            i = robot.coordinate_names.index(name)
            drivers = np.flatnonzero(actuated == i)
            if drivers.size != 1:
                raise ControlError(
                    f"prescribed joint {name!r} has no actuator of its own (B drives it with {drivers.size}): the "
                    "torque that realises its motion is reported per actuator",
                    setting="motions",
                )
            self.joints.append(name)
            self.index.append(i)
            self.actuator.append(int(drivers[0]))
            self.motions.append(self._motion(name, motion))

    @staticmethod
    def _motion(name: str, motion: object) -> Motion:
        if callable(motion):
            return motion
        if isinstance(motion, tuple | list) and len(motion) == 2:
            return _Table(spline(motion[0], motion[1], f"the motion of {name!r}"))
        raise ControlError(
            f"the motion of {name!r} must be a callable t -> (q, v, a) or a (times, positions) table, got "
            f"{type(motion).__name__}",
            setting="motions",
        )

    def evaluate(self, t: float, q: Array, v: Array, a: Array) -> None:
        """The prescribed positions [rad], rates [rad/s] and accelerations [rad/s^2] at ``t`` [s]
        into the (k,) arrays (:class:`ControlError` naming the joint and time when a motion
        raises or is not finite)."""
        for k, (name, motion) in enumerate(zip(self.joints, self.motions, strict=True)):
            try:
                qk, vk, ak = motion(t)
                q[k], v[k], a[k] = qk, vk, ak
            except Exception as e:
                raise ControlError(
                    f"the prescribed motion of {name!r} at t = {t:.6g} s must return (q, v, a) as three numbers; "
                    f"it raised {type(e).__name__}: {e}"
                ) from None
            if not (math.isfinite(q[k]) and math.isfinite(v[k]) and math.isfinite(a[k])):
                raise ControlError(f"the prescribed motion of {name!r} is not finite at t = {t:.6g} s")

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        """The other actuators' torques (zero); the prescribed joints' come from the plant
        (:class:`~micromacro.simulation.system.PrescribedSystem`)."""
        return data.tau

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        return data.dtau

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "joints": list(self.joints), "motions": [repr(m) for m in self.motions]}
