"""Rigid computed torque on every rigid joint: the flexibility ignored.

    tau = [ M_r(theta) (q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')) + h_r(theta, theta') ]_joints

with M_r, h_r the rigid version of the controller's nominal robot (:meth:`FlexibleRobot.rigid`:
Pinocchio's rigid model of the same URDF, gravity as the nominal model has it), theta the measured
joint angles, Kp, Kd diagonal (:class:`~micromacro.control.task.JointGains`, default: the paper's
macro PD on the macro joints, its error gains (14) on the micro joints) and q_r(t) the task's
reference (:mod:`micromacro.control.task`). The law of the paper's macro torques U
(:mod:`micromacro.control.macro`) applied to every rigid joint with per-joint gains. On a rigid
arm whose model is exact the joint error e = q_r - theta obeys

    e'' + Kd e' + Kp e = 0                                                        (CT)

exactly (the inverse-dynamics, or computed-torque, method: Luh, Walker and Paul, "Resolved-
acceleration control of mechanical manipulators", IEEE Trans. Automatic Control 25(3), 1980;
Siciliano, Sciavicco, Villani and Oriolo, "Robotics: Modelling, Planning and Control", Springer
2009, sec. 8.5.2). ``tests/test_baselines.py`` checks (CT) on the rigid arm against its
closed-form solution.

The reference part may be shaped (:mod:`micromacro.control.shaping`): q_r(t) on the shaped joints
replaced by sum_i A_i q_r(t - t_i) (with its derivatives), the impulses (A_i, t_i) of an input
shaper. The compiled work is :func:`reference_at` and :func:`acceleration` (the spline pieces and
the PD); the RNEA is Pinocchio's, called from Python as the macro law does; :func:`torque_derivative`
is d tau / d x from Pinocchio's RNEA derivatives.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.robot import FlexibleRobot
from .pd import collocated_joints
from .protocol import ControllerData
from .task import Bound, JointGains, JointTask, TaskController, joint_gains
from .trajectory import Spline, evaluate

Array = NDArray[np.float64]


class ComputedTorqueModel(NamedTuple):
    """The computed torque's constants as the compiled functions read them (read-only arrays).

    Attributes:
        joints: q_r(t), the task's spline of the rigid joints (nr columns) [rad].
        shaped: (nr,) 1 on the joints whose reference is shaped, 0 elsewhere.
        amplitudes: the shaper's impulse amplitudes A_i (k,) [-], summing to 1 ([1.0]: unshaped).
        delays: their times t_i (k,) [s], ascending from 0.
        kp: (nr,) [1/s^2]; kd: (nr,) [1/s].
        joint: the rigid joint each actuator drives (m,).
    """

    joints: Spline
    shaped: NDArray[np.int64]
    amplitudes: Array
    delays: Array
    kp: Array
    kd: Array
    joint: NDArray[np.int64]


@njit
def reference_at(model: ComputedTorqueModel, t: float, q: Array, v: Array, a: Array, w: Array) -> None:
    """q_r, q_r', q_r'' [rad, rad/s, rad/s^2] at ``t`` [s] into the (nr,) arrays: the spline, and
    on the shaped joints sum_i A_i of it at t - t_i (``w`` (3, nr) workspace)."""
    evaluate(model.joints, t, q, v, a)
    amp, delay, shaped = model.amplitudes, model.delays, model.shaped
    if amp.shape[0] == 1 and delay[0] == 0.0:
        return
    nr = q.shape[0]
    for j in range(nr):
        if shaped[j]:
            q[j] = 0.0
            v[j] = 0.0
            a[j] = 0.0
    for i in range(amp.shape[0]):
        evaluate(model.joints, t - delay[i], w[0], w[1], w[2])
        for j in range(nr):
            if shaped[j]:
                q[j] += amp[i] * w[0, j]
                v[j] += amp[i] * w[1, j]
                a[j] += amp[i] * w[2, j]


@njit
def acceleration(
    model: ComputedTorqueModel, t: float, x: Array, theta: Array, dtheta: Array, out: Array, w: Array
) -> None:
    """q_r'' + Kp (q_r - theta) + Kd (q_r' - theta') [rad/s^2] into ``out`` (nr,), and the measured
    theta, theta' (the first nr coordinates of x = [q; q'] (2 n,)) into ``theta``, ``dtheta``
    (``w`` (6, nr) workspace)."""
    n = x.shape[0] // 2
    nr = out.shape[0]
    reference_at(model, t, w[3], w[4], w[5], w[:3])
    kp, kd = model.kp, model.kd
    for j in range(nr):
        theta[j] = x[j]
        dtheta[j] = x[n + j]
        out[j] = w[5, j] + kp[j] * (w[3, j] - theta[j]) + kd[j] * (w[4, j] - dtheta[j])


@njit
def actuator_torques(model: ComputedTorqueModel, tau_rigid: Array, tau: Array) -> None:
    """tau_j = tau_rigid[joint_j] [N m] (the rigid RNEA's row of each actuator's joint) into ``tau`` (m,)."""
    for j in range(tau.shape[0]):
        tau[j] = tau_rigid[model.joint[j]]


@njit
def torque_derivative(model: ComputedTorqueModel, dtau_dq: Array, dtau_dv: Array, m_upper: Array, dtau: Array) -> None:
    """d tau / d x (m, 2 n) into ``dtau`` of tau = S rnea_r(theta, theta', acc(theta, theta')):
    the rigid RNEA's derivatives ``dtau_dq``, ``dtau_dv`` (nr, nr) at acc held, and d rnea / d acc
    = M_r (``m_upper``: its upper triangle, as Pinocchio fills it) times d acc / d theta = -Kp,
    d acc / d theta' = -Kd; zero on the elastic coordinates."""
    n = dtau.shape[1] // 2
    nr = model.kp.shape[0]
    dtau[:, :] = 0.0
    for i in range(dtau.shape[0]):
        r = model.joint[i]
        for k in range(nr):
            mrk = m_upper[r, k] if r <= k else m_upper[k, r]
            dtau[i, k] = dtau_dq[r, k] - model.kp[k] * mrk
            dtau[i, n + k] = dtau_dv[r, k] - model.kd[k] * mrk


def computed_torque_model(
    nominal: FlexibleRobot,
    task: JointTask,
    gains: JointGains | None,
    shaped: Sequence[int] = (),
    amplitudes: ArrayLike = (1.0,),
    delays: ArrayLike = (0.0,),
) -> ComputedTorqueModel:
    """The :class:`ComputedTorqueModel` of ``task`` on ``nominal`` (``gains`` default: the task's;
    ``shaped``: the rigid joints, indices, whose reference is shaped by the impulses
    (``amplitudes`` [-], ``delays`` [s]))."""
    nr = nominal.n_rigid
    g = task.gains if gains is None else gains
    g = joint_gains(g.kp, g.kd, nr)
    mask = np.zeros(nr, dtype=np.int64)
    mask[list(shaped)] = 1
    joint = collocated_joints(nominal)
    if np.any(joint >= nr):
        bad = [nominal.actuator_names[j] for j in np.flatnonzero(joint >= nr)]
        raise ControlError(
            f"actuator(s) {', '.join(bad)} drive an elastic coordinate: computed torque needs each actuator on a "
            f"rigid joint ({', '.join(nominal.rigid_joints)})",
            setting="plant",
        )
    arrays = (  # a tuple: each item keeps its dtype for the model's fields
        mask,
        np.array(amplitudes, dtype=np.float64),
        np.array(delays, dtype=np.float64),
        np.array(g.kp, dtype=np.float64),
        np.array(g.kd, dtype=np.float64),
        np.array(joint, dtype=np.int64),
    )
    for a in arrays:
        a.setflags(write=False)
    return ComputedTorqueModel(task.joints, *arrays)


class ComputedTorqueData(ControllerData):
    """:class:`ControllerData` (m actuators, n the plant's coordinates) with the rigid model's
    Pinocchio ``Data`` and the law's buffers (``n_nominal`` the nominal model's coordinates)."""

    def __init__(self, m: int, n: int, rigid: FlexibleRobot, n_nominal: int) -> None:
        super().__init__(m, n)
        nr = rigid.n_rigid
        self.pinocchio = rigid.model.createData()
        self.theta, self.dtheta, self.acc = np.zeros(nr), np.zeros(nr), np.zeros(nr)
        self.rows = np.zeros((6, nr))  # the law's work rows
        self.dnom = np.zeros((m, 2 * n_nominal))  # d tau / d x_nom before the coordinate map


class RigidComputedTorque(TaskController):
    """Rigid computed torque on every rigid joint along the task (module docstring, (CT)).

    Args:
        nominal: the controller's model; its rigid version (:meth:`FlexibleRobot.rigid`) is the law's.
        task: the joint task (:func:`micromacro.control.task.joint_task`).
        gains: Kp [1/s^2], Kd [1/s] per rigid joint (default ``task.gains``).
        plant: the robot whose state is read (default ``nominal``; :class:`~micromacro.control.task.TaskController`).

    Attributes:
        rigid: the rigid robot the RNEA runs on.
        model: the compiled constants (:class:`ComputedTorqueModel`).
    """

    model: ComputedTorqueModel

    kind = "computed-torque"

    def __init__(
        self,
        nominal: FlexibleRobot,
        task: JointTask,
        gains: JointGains | None = None,
        *,
        plant: FlexibleRobot | None = None,
    ) -> None:
        super().__init__(nominal, task, plant)
        self.rigid = nominal.rigid()
        self.model = self._model(gains)
        self._pin = self.rigid.model
        self._acceleration, self._torques = Bound(acceleration), Bound(actuator_torques)
        self._derivative = Bound(torque_derivative)

    def _model(self, gains: JointGains | None) -> ComputedTorqueModel:
        return computed_torque_model(self.nominal, self.task, gains)

    def create_data(self) -> ComputedTorqueData:
        return ComputedTorqueData(self.m, self.n, self.rigid, self.nominal.nq)

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """The commanded reference (q_r, q_r', q_r'') [rad, rad/s, rad/s^2] at ``t`` [s], each
        (n_rigid,) (shaped on the shaped joints: :func:`reference_at`)."""
        nr = self.nominal.n_rigid
        q, v, a, w = np.zeros(nr), np.zeros(nr), np.zeros(nr), np.zeros((3, nr))
        reference_at(self.model, float(t), q, v, a, w)
        return q, v, a

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        d = cast(ComputedTorqueData, data)  # made by create_data
        xn = self.nominal_state(x)
        self._acceleration(self.model, float(t), xn, d.theta, d.dtheta, d.acc, d.rows)
        self._torques(self.model, pin.rnea(self._pin, d.pinocchio, d.theta, d.dtheta, d.acc), d.tau)
        return d.tau

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        """d tau / d x in closed form (:func:`torque_derivative`)."""
        d = cast(ComputedTorqueData, data)  # made by create_data
        self.calc(d, t, x)
        dq, dv, m_upper = pin.computeRNEADerivatives(self._pin, d.pinocchio, d.theta, d.dtheta, d.acc)
        self._derivative(self.model, dq, dv, m_upper, d.dnom)
        return self.plant_derivative(d.dnom, d.dtau)

    def describe(self) -> dict[str, object]:
        out = super().describe()
        out.update(kp_per_s2=self.model.kp.tolist(), kd_per_s=self.model.kd.tolist())
        return out
