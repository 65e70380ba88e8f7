"""Collocated joint PD plus strain-rate feedback: active damping of the macro arm.

    tau_j = tau_r,j(t) + kp_j (q_r,j - theta_j) + kd_j (q_r,j' - theta_j') - g_j (kappa_j' - kappa_r,j')   [N m]

on each actuator j, with tau_r the nominal model's feedforward along the task
(:func:`micromacro.control.task.inverse_dynamics`: at rest, gravity compensation of the sagged
arm), kp_j = J_j Kp_j [N m/rad] and kd_j = J_j Kd_j [N m s/rad] the task's joint gains times the
rigid arm's inertia J_j = M_r(q_r(0))_jj about the joint (each joint alone then has the task's
error dynamics), and, on the macro joints, the rate of the root curvature kappa_j [1/m] of the
flexible link the joint drives (a strain gauge at the root reads the strain (h/2) kappa): kappa =
sum_k phi_k''(0) e_k over the link's modes, kappa_r its value along the reference's static sag.
The PD is collocated, hence passive; the strain-rate term feeds the link's deformation rate back
to the joint at its root, which damps the link's vibration (Book, "Controlled motion in an
elastic world", ASME J. Dynamic Systems, Measurement, and Control 115(2B), 1993, sec. "rate
feedback"; the root-strain feedback of Luo, "Direct strain feedback control of flexible robot
arms", IEEE Trans. Automatic Control 38(11), 1993, with its rate in place of the strain; the
PD with constant gravity compensation is De Luca and Siciliano's "Regulation of flexible arms
under gravity", IEEE Trans. Robotics and Automation 9(4), 1993).

The gains g_j are designed per macro link on its single-mode model at the task's start
(:func:`single_mode_model`: the joint and the link's first mode, every other coordinate held),

    [J c; c mu] [theta''; e''] + [kd g_e; 0 d] [theta'; e'] + [kp 0; 0 k] [theta; e] = 0       (SM)

so that the least-damped oscillatory pair of (SM) has the damping ratio ``damping_ratio``
(:func:`design_rate_gain`, a bisection on the modal-rate gain g_e = g phi_1''(0) [N s/m]); when the
PD alone already damps it as much, g = 0. ``tests/test_baselines.py`` checks the designed ratio
against the roots of (SM)'s characteristic polynomial written out by hand, and on a one-link arm
against the eigenvalues of the plant's own linearisation under the controller.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.measurement import sensitivity
from ..model.robot import FlexibleRobot
from .protocol import ControllerData
from .task import Bound, JointGains, JointTask, TaskController, check_task, inverse_dynamics, joint_gains
from .trajectory import Spline, evaluate

Array = NDArray[np.float64]


class DampingModel(NamedTuple):
    """The law's constants as :func:`damping_torques` reads them (read-only arrays).

    Attributes:
        joints: q_r(t) (nr columns) [rad]; elastic: e_r(t) (ne columns) [m]; feedforward: tau_r(t)
            (m columns) [N m].
        joint: the rigid joint each actuator drives (m,).
        kp: (m,) [N m/rad]; kd: (m,) [N m s/rad].
        rate_gain: G (m, ne) [N s/m]: tau -= G (e' - e_r'), G = g_j phi_k''(0) on the modes of the
            link at the root of which actuator j sits.
    """

    joints: Spline
    elastic: Spline
    feedforward: Spline
    joint: NDArray[np.int64]
    kp: Array
    kd: Array
    rate_gain: Array


@njit
def damping_torques(model: DampingModel, t: float, x: Array, tau: Array, w: Array, we: Array) -> None:
    """The law (module docstring) into ``tau`` (m,) at ``t`` [s], x = [q; q'] (2 n,) of the
    nominal model (``w`` (3, max(nr, m)), ``we`` (3, ne) workspaces)."""
    n = x.shape[0] // 2
    nr, ne, m = model.joints.first.shape[0], model.elastic.first.shape[0], tau.shape[0]
    evaluate(model.feedforward, t, w[0, :m], w[1, :m], w[2, :m])
    for j in range(m):
        tau[j] = w[0, j]
    evaluate(model.joints, t, w[0, :nr], w[1, :nr], w[2, :nr])
    for j in range(m):
        c = model.joint[j]
        tau[j] += model.kp[j] * (w[0, c] - x[c]) + model.kd[j] * (w[1, c] - x[n + c])
    if ne:
        evaluate(model.elastic, t, we[0], we[1], we[2])
        g = model.rate_gain
        for j in range(m):
            s = 0.0
            for k in range(ne):
                s += g[j, k] * (x[n + nr + k] - we[1, k])
            tau[j] -= s


def single_mode_model(nominal: FlexibleRobot, q: Array, joint: int, mode: int) -> tuple[Array, float, float]:
    """(SM)'s constants at ``q``: the mass matrix [[J, c], [c, mu]] (2, 2) [kg m^2, kg m, kg] of
    the coordinates ``joint`` and ``mode`` (indices among nominal's), their stiffness k = K_ee
    [N/m] and damping d = D_ee [N s/m] of the mode."""
    idx = [joint, mode]
    m2 = nominal.mass_matrix(q)[np.ix_(idx, idx)]
    return m2, float(nominal.stiffness_matrix[mode, mode]), float(nominal.damping_matrix[mode, mode])


def single_mode_poles(m2: Array, k: float, d: float, kp: float, kd: float, g: float) -> Array:
    """The eigenvalues [1/s] (4,) of (SM) with the joint PD (kp [N m/rad], kd [N m s/rad]) and
    the modal-rate gain g [N s/m]: of [[0, I], [-M^-1 K, -M^-1 C]]."""
    c = np.array([[kd, g], [0.0, d]])
    kk = np.array([[kp, 0.0], [0.0, k]])
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(m2, kk), -np.linalg.solve(m2, c)]])
    return np.linalg.eigvals(a)


def least_damping(poles: Array) -> float:
    """The damping ratio -Re s / abs(s) [-] of the least-damped oscillatory pole (Im s != 0);
    1 when every pole is real; negative when an oscillatory pole is unstable; -1 for an unstable
    real pole."""
    s = np.asarray(poles)
    if np.any((s.real > 0) & (np.abs(s.imag) <= 1e-9 * np.maximum(1.0, np.abs(s)))):
        return -1.0
    osc = s[np.abs(s.imag) > 1e-9 * np.maximum(1.0, np.abs(s))]
    return 1.0 if osc.size == 0 else float(np.min(-osc.real / np.abs(osc)))


def design_rate_gain(m2: Array, k: float, d: float, kp: float, kd: float, damping_ratio: float) -> float:
    """The modal-rate gain g_e [N s/m] of (SM) whose least-damped oscillatory pair has
    ``damping_ratio`` (:func:`least_damping`): 0 when the PD alone damps it as much; else the
    gain of the smallest magnitude, bracketed along each sign in steps of 20 % from a thousandth of
    the mode's critical damping 2 sqrt(k mu), then bisected.

    Raises:
        ControlError: the ratio is not in (0, 1), or no gain of either sign reaches it before the
            loop turns unstable (the most it reaches is in the message).
    """
    if not (math.isfinite(damping_ratio) and 0.0 < damping_ratio < 1.0):
        raise ControlError(f"damping_ratio must lie in (0, 1), got {damping_ratio!r}", setting="damping_ratio")

    def zeta(g: float) -> float:
        return least_damping(single_mode_poles(m2, k, d, kp, kd, g))

    z0 = zeta(0.0)
    if z0 >= damping_ratio:
        return 0.0
    scale = 2.0 * math.sqrt(k * m2[1, 1]) * 1e-3  # [N s/m] a thousandth of the mode's critical damping
    best = z0
    for sign in (1.0, -1.0):
        lo, g = 0.0, sign * scale
        for _ in range(120):
            z = zeta(g)
            best = max(best, z)
            if z >= damping_ratio:
                hi = g
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if zeta(mid) >= damping_ratio:
                        hi = mid
                    else:
                        lo = mid
                    if abs(hi - lo) <= 1e-13 * abs(hi):
                        break
                return hi
            if z < 0.0 or z < zeta(lo) - 1e-12:  # unstable, or past the peak in this direction
                break
            lo, g = g, 1.2 * g
    raise ControlError(
        f"strain-rate feedback cannot damp the mode to {damping_ratio:g}: it reaches at most {best:.3g} "
        "before the loop turns unstable; lower damping_ratio or change the joint gains",
        setting="damping_ratio",
        value=damping_ratio,
    )


def root_joint(nominal: FlexibleRobot, link: str) -> int:
    """The rigid joint (index among the rigid joints) at the root of the flexible ``link``: the
    first rigid joint up the kinematic chain from its first segment joint."""
    model = nominal.model
    rigid = nominal.rigid_joints
    info = next(i for i in nominal.links if i.name == link)
    j = int(model.parents[model.getJointId(info.joints[0])])
    while j > 0 and model.names[j] not in rigid:
        j = int(model.parents[j])
    if j == 0:
        raise ControlError(f"flexible link {link!r} hangs on no rigid joint: no joint can damp it", setting="plant")
    return rigid.index(model.names[j])


class StrainRateDamping(TaskController):
    """Joint PD with the feedforward along the task, plus root strain-rate feedback on the macro
    joints (module docstring).

    Args:
        nominal: the controller's model (the design model, its modes' curvature).
        task: the joint task (:func:`micromacro.control.task.joint_task`).
        gains: the joint error gains Kp [1/s^2], Kd [1/s] (default ``task.gains``), scaled by the
            rigid inertia J_j at the start into [N m/rad], [N m s/rad].
        damping_ratio: the designed damping ratio of each macro link's single-mode model (SM) [-].
        rate_gains: instead of the design, the strain-rate gains g_j [N m^2 s] of the macro
            joints (one per macro joint: tau_j -= g_j kappa_j'); 0 turns it into the PD alone.
        plant: the robot whose state is read (default ``nominal``).

    Attributes:
        model: the compiled constants (:class:`DampingModel`).
        links: macro joint (index among the rigid joints) -> the flexible link at its root.
        strain_gains: the macro joints' g_j [N m^2 s]; modal_gains: g_e = g_j phi_1''(0) [N s/m];
        designed_damping: the least damping ratio of each link's (SM) with its gain [-].
    """

    model: DampingModel

    kind = "damping"

    def __init__(
        self,
        nominal: FlexibleRobot,
        task: JointTask,
        gains: JointGains | None = None,
        *,
        damping_ratio: float = 0.5,
        rate_gains: object = None,
        plant: FlexibleRobot | None = None,
    ) -> None:
        super().__init__(nominal, task, plant)
        check_task(nominal, task)
        nr, m = nominal.n_rigid, self.m
        g = task.gains if gains is None else joint_gains(gains.kp, gains.kd, nr)
        q0 = task.state(float(task.joints.knots[0]))[0]
        inertia = np.diag(nominal.rigid().mass_matrix(q0[:nr]))
        kp = np.array([inertia[c] * g.kp[c] for c in self.joint])
        kd = np.array([inertia[c] * g.kd[c] for c in self.joint])
        roots = {root_joint(nominal, info.name): info for info in nominal.links}
        self.links = {j: roots[j].name for j in task.macro if j in roots}
        given = None
        if rate_gains is not None:
            values = np.ravel(np.asarray(rate_gains, dtype=float))
            if values.size not in (1, len(self.links)) or not np.all(np.isfinite(values)):
                raise ControlError(
                    f"rate_gains must be one or {len(self.links)} finite numbers [N m^2 s] (one per macro joint "
                    f"{', '.join(nominal.rigid_joints[j] for j in self.links)}), got {values.tolist()}",
                    setting="rate_gains",
                )
            given = np.broadcast_to(values, (len(self.links),))
        self.damping_ratio = float(damping_ratio)
        gmat = np.zeros((m, nominal.n_elastic))
        strain, modal, achieved = [], [], []
        for i, (j, link) in enumerate(self.links.items()):
            info = roots[j]
            curvature = sensitivity(info, "strain", [0.0])[0]  # phi_k''(0) [1/m^2]
            s = nominal.elastic_slices[link]
            m2, k, d = single_mode_model(nominal, q0, j, s.start)
            act = int(np.flatnonzero(self.joint == j)[0])
            if given is None:
                try:
                    ge = design_rate_gain(m2, k, d, kp[act], kd[act], self.damping_ratio)
                except ControlError as e:
                    raise ControlError(f"link {link!r}: {e}", setting=e.setting, value=e.value) from None
                gj = ge / curvature[0]
            else:
                gj = float(given[i])
                ge = gj * curvature[0]
            gmat[act, s.start - nr : s.stop - nr] = gj * curvature
            strain.append(float(gj))
            modal.append(float(ge))
            achieved.append(least_damping(single_mode_poles(m2, k, d, kp[act], kd[act], ge)))
        self.strain_gains, self.modal_gains, self.designed_damping = strain, modal, achieved
        arrays = (np.array(self.joint, dtype=np.int64), kp, kd, gmat)  # a tuple: each keeps its dtype
        for a in arrays:
            a.setflags(write=False)
        self.model = DampingModel(task.joints, task.elastic, inverse_dynamics(nominal, task), *arrays)
        self._torques = Bound(damping_torques)
        self._derivative = np.zeros((m, 2 * nominal.nq))
        n = nominal.nq
        for j, c in enumerate(self.joint):
            self._derivative[j, c] = -kp[j]
            self._derivative[j, n + c] = -kd[j]
        self._derivative[:, n + nr :] -= gmat

    def create_data(self) -> ControllerData:
        data = ControllerData(self.m, self.n)
        size = max(self.nominal.n_rigid, self.m)
        data.work = (np.zeros((3, size)), np.zeros((3, self.nominal.n_elastic)))
        return data

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        return self.linear_calc(self._torques, data, t, x)

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        """d tau / d x: constant (-kp, -kd on each actuator's joint, -G on the modal rates)."""
        return self.linear_calc_diff(self._torques, self._derivative, data, t, x)

    def describe(self) -> dict[str, object]:
        out = super().describe()
        out.update(
            kp_N_m_per_rad=self.model.kp.tolist(),
            kd_N_m_s_per_rad=self.model.kd.tolist(),
            damping_ratio=self.damping_ratio,
            links={str(j): name for j, name in self.links.items()},
            strain_gains_N_m2_s=self.strain_gains,
            modal_gains_N_s_per_m=self.modal_gains,
            designed_damping=self.designed_damping,
        )
        return out
