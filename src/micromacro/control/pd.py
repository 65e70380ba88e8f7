"""The joint PD: the rigid-arm baseline, each actuator a PD on its own joint.

    tau_j = kp_j (r_j(t) - q_j) + kd_j (r_j'(t) - q_j')   [N m]

with r(t) a setpoint or a joint trajectory (a cubic spline, :mod:`micromacro.control.trajectory`).
Collocated: actuator j drives and measures the coordinate its column of B acts on (the rigid joint
of the same name with the default B = [I; 0]); the flexibility is ignored.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.robot import FlexibleRobot
from .protocol import ControllerData, TorqueController, per_actuator
from .trajectory import Spline, evaluate, spline

Array = NDArray[np.float64]


class PDModel(NamedTuple):
    """The joint PD's constants: ``joint`` (m,) the coordinate of each actuator, ``kp`` (m,)
    [N m/rad], ``kd`` (m,) [N m s/rad], ``reference`` the spline of r(t) (m joints)."""

    joint: NDArray[np.int64]
    kp: Array
    kd: Array
    reference: Spline


@njit
def pd_torques(model: PDModel, t: float, x: Array, tau: Array, r: Array, dr: Array, ddr: Array) -> None:
    """tau = kp (r(t) - q) + kd (r'(t) - q') on each actuator's joint into ``tau`` (m,)."""
    n = x.shape[0] // 2
    evaluate(model.reference, t, r, dr, ddr)
    for j in range(tau.shape[0]):
        c = model.joint[j]
        tau[j] = model.kp[j] * (r[j] - x[c]) + model.kd[j] * (dr[j] - x[n + c])


def collocated_joints(robot: FlexibleRobot) -> NDArray[np.int64]:
    """The coordinate each actuator drives: the one nonzero entry of its column of B
    (:class:`ControlError` when a column drives several coordinates: no collocated joint)."""
    b = np.asarray(robot.actuation_matrix)
    out = []
    for j, name in enumerate(robot.actuator_names):
        nz = np.flatnonzero(b[:, j])
        if nz.size != 1:
            raise ControlError(
                f"actuator {name!r} drives {nz.size} coordinates (column {j} of B): a joint controller needs "
                "each actuator on one coordinate"
            )
        out.append(int(nz[0]))
    return np.array(out, dtype=np.int64)


class JointPD(TorqueController):
    """PD control of each actuated joint to a setpoint or along a joint trajectory.

    Args:
        robot: the robot (its actuators and the coordinates they drive).
        kp: stiffness [N m/rad, N/m]: one number, m numbers or {actuator: number} (>= 0).
        kd: damping [N m s/rad, N s/m], the same forms (>= 0).
        setpoint: r [rad, m] (m,) held (default: zeros), or {actuator: value} (others 0).
        trajectory: instead of ``setpoint``, (times (K,) [s], positions (K, m) [rad, m]): r(t)
            the cubic spline through them with zero end velocities, r' its derivative; held at
            its ends outside them.
    """

    kind = "pd"

    def __init__(
        self,
        robot: FlexibleRobot,
        kp: object,
        kd: object,
        *,
        setpoint: object = None,
        trajectory: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> None:
        super().__init__(robot)
        if setpoint is not None and trajectory is not None:
            raise ControlError("give the joint PD a setpoint or a trajectory, not both", setting="setpoint")
        joint = collocated_joints(robot)
        kp_a, kd_a = per_actuator(kp, self, "kp"), per_actuator(kd, self, "kd")
        if trajectory is not None:
            times, positions = trajectory
            ref = spline(times, positions, "the joint PD's trajectory")
            if ref.pieces.shape[1] != self.m:
                raise ControlError(
                    f"the joint PD's trajectory has {ref.pieces.shape[1]} columns; it needs {self.m}, one per "
                    f"actuator ({', '.join(self.actuator_names)})",
                    setting="trajectory",
                )
        else:
            r = np.zeros(self.m) if setpoint is None else per_actuator(setpoint, self, "setpoint", minimum=None)
            ref = spline([0.0], r[None, :], "setpoint")
        self.setpoint = None if trajectory is not None else ref.first.copy()
        self.model = PDModel(joint, kp_a, kd_a, ref)

    def create_data(self) -> ControllerData:
        data = ControllerData(self.m, self.n)
        data.work = (np.zeros(self.m), np.zeros(self.m), np.zeros(self.m))
        return data

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        pd_torques(self.model, t, x, data.tau, *data.work)
        return data.tau

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        """d tau / d x: -kp on each actuator's joint angle, -kd on its rate."""
        self.calc(data, t, x)
        d = data.dtau
        d[:] = 0.0
        for j, c in enumerate(self.model.joint):
            d[j, c] = -self.model.kp[j]
            d[j, self.n + c] = -self.model.kd[j]
        return d

    def describe(self) -> dict[str, object]:
        ref = self.model.reference
        out: dict[str, object] = {"kind": self.kind, "kp": self.model.kp.tolist(), "kd": self.model.kd.tolist()}
        if self.setpoint is not None:
            out["setpoint"] = self.setpoint.tolist()
        else:
            out["trajectory_knots"] = ref.knots.tolist()
        return out
