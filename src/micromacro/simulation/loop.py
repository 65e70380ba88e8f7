"""Closed-loop simulation: the actual robot (plant) under the controller built on the nominal one.

    M_a(q) q'' + h_a(q, q') = B tau,  tau = [U; C] = controller(t, q, q', delta, delta')   (1)

integrated with scipy's ``solve_ivp``. The closed loop is stiff: the macro PD acts through the rigid
model's inertia on joints whose own inertia in the flexible plant is small (an eigenvalue near
-1.4e4 1/s on the paper robot), so explicit Runge-Kutta needs ~1e5 evaluations per simulated
second. The default is Radau with our own finite-difference Jacobian: at an end-effector accuracy
of 1e-6 m on fig6a's compensated motion it needs the fewest right-hand-side evaluations of RK23,
RK45, DOP853, LSODA, Radau and BDF (``python benchmarks/run.py``; BDF is within 10 %), and, being
A-stable, it lets the settled arm come to rest: BDF's higher orders are not stable near the
imaginary axis, and on lightly damped closed loops (a fig6a variant: poles -0.25 +- 6.8i 1/s)
its large rest-phase steps sustain a 1e-5 rad/s oscillation that never decays.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..control.controller import ConstraintController
from ..control.paths import PATH_PYTHON, Path, compiled_path, kinematics
from ..exceptions import (
    BudgetExceeded,
    ControlError,
    MicromacroError,
    PathError,
    SimulationError,
    SingularPartition,
    StateError,
)
from ..model.projection import csc
from ..model.robot import FlexibleRobot
from . import kernels

Array = NDArray[np.float64]
_JAC_STEP = 1e-7  # relative finite-difference step of the closed-loop Jacobian
DIVERGENCE_LIMIT = 1e4  # [rad/s, m/s] a coordinate rate beyond this is a diverged integration


_F64 = np.dtype(np.float64)
_log = logging.getLogger("micromacro")
_warmed = False  # the kernels have run once in this process (compiled, or loaded from numba's cache)


def _warm_up(loop: ClosedLoop) -> None:
    """One evaluation of the first loop a process builds, so that numba's compilation (seconds,
    on the first run after installation only) happens here, announced on the ``micromacro``
    logger when it takes longer than half a second."""
    global _warmed
    _warmed = True
    timer = threading.Timer(
        0.5, _log.info, ("compiling the closed loop's kernels (numba: once, then cached on disk) ...",)
    )
    timer.daemon = True
    timer.start()
    try:
        x = np.concatenate([loop.controller.reference.configuration(0.0), np.zeros(loop.n)])
        loop._rhs(0.0, x, diagnose=False)
    except MicromacroError:
        pass  # a state the loop cannot evaluate: the compilation has happened all the same
    finally:
        timer.cancel()


_WORLD = pin.Convention.WORLD
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def loop_constants(
    plant: FlexibleRobot,
    controller: ConstraintController,
    projections: tuple[Array, Array] | None = None,
) -> tuple[Array, NDArray[np.int64]]:
    """The closed loop's constants packed for :mod:`micromacro.simulation.kernels`: (cf, ci).

    ``projections``: (P of the plant, P of the nominal model), each mapping the modal coordinates
    to the engine's segment joints (default: the robots' own, in Pinocchio's joint order)."""
    nom, law = controller.nominal, controller.macro_law
    pp, pn = projections or (plant.projection, nom.projection)
    if law.pieces is None:
        raise ControlError("the macro law's reference has no spline: build it with solve_reference")
    if plant.actuation_matrix.shape != nom.actuation_matrix.shape:
        raise ControlError(
            f"the plant's actuation matrix B has shape {plant.actuation_matrix.shape}, the controller's model "
            f"{nom.actuation_matrix.shape}: they must drive the same coordinates with the same actuators"
        )
    if len(law.macro) != len(controller.u_idx):
        raise ControlError(
            f"{len(controller.u_idx)} U actuators but {len(law.macro)} macro joints: the macro law drives one "
            "actuator per macro joint (the actuators must be the rigid joints)"
        )
    n, m, p = plant.nq, plant.actuation_matrix.shape[1], controller.p
    lay = kernels.Layout()
    csc_p, csc_n = csc(pp), csc(pn)
    kind, params = compiled_path(controller.path)
    lay.ci[: kernels.PATH_KIND + 1] = [
        n,
        m,
        p,
        nom.n_rigid,
        pp.shape[0],
        pn.shape[0],
        len(csc_p[1]),
        len(csc_n[1]),
        int(controller._simple),
        len(law.knots),
        kind,
    ]
    lay.cf[kernels.KP], lay.cf[kernels.KV] = controller.gains.kp, controller.gains.kv
    lay.cf[kernels.REACH2] = (controller.config.reach_ratio * controller.micro_reach) ** 2
    lay.cf[kernels.MOBILITY_MIN] = controller.config.singularity_ratio * controller.mobility0
    lay.cf[kernels.DIVERGENCE] = DIVERGENCE_LIMIT
    for (ptr, rows, val), slots in ((csc_p, kernels.PTR_PLANT), (csc_n, kernels.PTR_NOM)):
        lay.int_array(slots, ptr)
        lay.int_array(slots + 1, rows)
        lay.float_array(slots + 2, val)
    for slot, robot in ((kernels.KD_PLANT, plant), (kernels.KD_NOM, nom)):  # K q + D q' = [K D] [q; q']
        lay.float_array(slot, np.hstack([robot.stiffness_matrix, robot.damping_matrix]))
    lay.float_array(kernels.B_MAT, plant.actuation_matrix)
    lay.float_array(kernels.B12_B22INV, controller.B12_B22inv)
    lay.float_array(kernels.BBAR, controller.Bbar)
    lay.float_array(kernels.B21, controller.B21)
    lay.float_array(kernels.B22INV, controller.B22_inv)
    lay.float_array(kernels.G_TERM, controller.G)
    lay.float_array(kernels.KNOTS, law.knots)
    lay.float_array(kernels.PIECES, law.pieces)
    lay.float_array(kernels.REST_FF, law.rest_feedforward)
    lay.float_array(kernels.MACRO_KP, law.joint_kp)
    lay.float_array(kernels.MACRO_KD, law.joint_kd)
    for slot, idx in (
        (kernels.AX, controller.ax),
        (kernels.R1, controller.r1),
        (kernels.R2, controller.r2),
        (kernels.U_IDX, controller.u_idx),
        (kernels.C_IDX, controller.c_idx),
        (kernels.MACRO, law.macro),
    ):
        lay.int_array(slot, idx)
    lay.float_array(kernels.PATH, params)
    return lay.pack()


class ClosedLoop:
    """The right-hand side x' = f(t, x) of the closed loop, x = [q; q'] (shape (2 n,)).

    One evaluation: :func:`micromacro.simulation.kernels.prepare` (segment-joint states, the macro law's
    acceleration), Pinocchio's passes on the nominal model, the plant and the rigid macro model
    (each on the loop's own ``Data``), then :func:`micromacro.simulation.kernels.closed_loop` (eqs. 1,
    5-17). The readable numpy form of the same equations is
    :meth:`~micromacro.control.controller.ConstraintController.torques` with the robots' public
    ``mass_matrix`` and ``nonlinear_effects`` (:meth:`reference_rhs`).

    The loop copies its constants (gains, G, B, K, D, the path's parameters) when it is built:
    build a new loop after changing any of them. It owns its buffers and Pinocchio ``Data``:
    use one loop per thread."""

    def __init__(self, plant: FlexibleRobot, controller: ConstraintController, path: Path) -> None:
        if plant.coordinate_names != controller.nominal.coordinate_names:
            raise StateError(
                f"plant coordinates {plant.coordinate_names} differ from the controller's "
                f"{controller.nominal.coordinate_names}: the plant and the nominal model must share their structure"
            )
        if path is not controller.path:
            raise StateError("the closed loop's path must be its controller's: build the controller on this path")
        self.plant = plant
        self.controller = controller
        self.path = path
        self.n = plant.nq
        self.ax = controller.ax
        self.B = plant.actuation_matrix
        self.nominal_kinematics = controller.config.measurement == "nominal-kinematics"
        self.evaluations = 0
        self.budget = math.inf
        self._cf, self._ci = loop_constants(plant, controller)
        nom, law = controller.nominal, controller.macro_law
        # private workspaces: the robots' own Data stay free for the user's queries
        self._mp, self._dp = plant.model, plant.model.createData()
        self._mn, self._dn = nom.model, nom.model.createData()
        self._mr = law.rigid.model
        self._dr = self._mr.createData()
        self._fid_n, self._tip = nom._frame_id, controller._tip_fid
        self._fid_p = plant._frame_id
        if self.nominal_kinematics:
            self._ms, self._ds, self._fid_s = self._mn, self._dn, self._fid_n
        else:
            self._ms, self._ds, self._fid_s = self._mp, self._dp, self._fid_p
        nvp, nvn, nr, p = plant.model.nv, nom.model.nv, nom.n_rigid, controller.p
        self._work = np.zeros(kernels.work_size(nvp, nvn, nr))  # kernels.prepare's output, as views:
        w = kernels.work_views(self._work, nvp, nvn, nr)
        self._qp, self._vp, self._qn, self._vn = w["q_plant"], w["v_plant"], w["q_nom"], w["v_nom"]
        self._th, self._dth, self._acc = w["theta"], w["dtheta"], w["acc"]
        self._compiled_path = self._ci[kernels.PATH_KIND] != PATH_PYTHON
        self._path_rows = w["path"]  # the path at t, when prepare evaluates it
        self._zero_n = np.zeros(nvn)
        nu = len(controller.u_idx)
        self._aux = np.zeros(kernels.aux_size(nu, p))
        a = kernels.aux_views(self._aux, nu, p)
        self._u, self._c, self._m_prime, self._delta, self._ddelta = (
            a[k] for k in ("U", "C", "M_prime", "delta", "ddelta")
        )
        self._ws = np.zeros(kernels.workspace_size(self.n, nu + p, p, max(nvp, nvn)))
        self._mtilde = kernels.mtilde_view(self._ws, self.n)  # eq. (10), as evaluated
        self._paths: dict[float, Array] = {}
        self._bound = (  # what one evaluation reads, in one tuple (fewer attribute lookups)
            self._cf, self._ci, self._work,
            self._mn, self._dn, self._qn, self._vn, self._zero_n, self._fid_n, self._tip,
            self._mp, self._dp, self._qp, self._vp,
            self._ms, self._ds, self._fid_s,
            self._mr, self._dr, self._th, self._dth, self._acc,
        )  # fmt: skip
        if not _warmed:
            _warm_up(self)

    def measure(self, t: float, q: Array, v: Array) -> tuple[Array, Array]:
        """(delta, delta') [m, m/s] as the controller measures them."""
        robot = self.controller.nominal if self.nominal_kinematics else self.plant
        p = robot.end_effector_position(q)[self.ax]
        dp = (robot.end_effector_jacobian(q) @ v)[self.ax]
        return p - self.path.position(t)[self.ax], dp - self.path.velocity(t)[self.ax]

    def accelerations(self, t: float, q: Array, v: Array) -> tuple[Array, Array, Array, Array]:
        """(q'', tau, M', delta) at (t, q, v)."""
        x = np.concatenate([np.asarray(q, dtype=float), np.asarray(v, dtype=float)])
        qdd = self._rhs(float(t), x, diagnose=False)[self.n :]  # no reach test: solvers probe far-off states
        ctrl = self.controller
        tau = np.empty(len(ctrl.u_idx) + ctrl.p)
        tau[ctrl._u] = self._u
        tau[ctrl._c] = self._c
        return qdd, tau, self._m_prime.copy(), self._delta.copy()

    def reference_rhs(self, t: float, x: Array) -> Array:
        """The same right-hand side in numpy from the public API (eq. 1 with the controller's
        :meth:`~micromacro.control.controller.ConstraintController.torques`): slow, readable, and an
        independent check of the compiled one."""
        n = self.n
        q, v = x[:n], x[n:]
        delta, ddelta = self.measure(t, q, v)
        tau, *_ = self.controller.torques(t, q, v, delta, ddelta)
        f = self.B @ tau - self.plant.nonlinear_effects(q, v)
        return np.concatenate([v, np.linalg.solve(self.plant.mass_matrix(q), f)])

    def _path_at(self, t: float) -> Array:
        """Rows p_d, p_d', p_d'' at t, kept for the evaluations at the same t (Radau's stages,
        the Jacobian's columns)."""
        rows = self._paths.get(t)
        if rows is None:
            if len(self._paths) > 16:
                self._paths.clear()
            rows = np.array(kinematics(self.path, t), dtype=np.float64, order="C")  # a copy: the cache owns it
            if rows.shape != (3, 3):
                raise PathError(
                    f"the path's kinematics at t = {t} s has shape {rows.shape}: position, velocity and "
                    "acceleration must each be 3 values [m, m/s, m/s^2]"
                )
            self._paths[t] = rows
        return rows

    def _rhs(self, t: float, x: Array, diagnose: bool = True) -> Array:
        """One evaluation (x contiguous); leaves U, C, M', delta, delta' and Mtilde in the loop's
        buffers. ``diagnose=False``: no reach or singularity error (re-evaluating stored states).

        The hot path, written out: Pinocchio's calls sit inline between the two kernels (a method
        of their own costs 2 % of an evaluation); benchmarks/mujoco_peer.py swaps them for MuJoCo's."""
        cf, ci, work, mn, dn, qn, vn, zero, fid, tip, mp, dp, qp, vp, ms, ds, fs, mr, dr, th, dth, acc = self._bound
        status = kernels.prepare(x, t, cf, ci, work)
        if status != kernels.OK:
            self._failed(status, t, x)
        pin.forwardKinematics(mn, dn, qn, vn, zero)  # data.a: Jdot q'
        m_nom = pin.crba(mn, dn, qn, _WORLD)  # placements and joint Jacobians too
        h_nom = pin.nonLinearEffects(mn, dn, qn, vn)
        jac = pin.getFrameJacobian(mn, dn, fid, _LWA)
        bias = pin.getFrameClassicalAcceleration(mn, dn, fid, _LWA).linear
        tip_nom = pin.updateFramePlacement(mn, dn, tip).translation
        m_pl = pin.crba(mp, dp, qp, _WORLD)
        h_pl = pin.nonLinearEffects(mp, dp, qp, vp)
        p_s = pin.updateFramePlacement(ms, ds, fs).translation
        v_s = pin.getFrameVelocity(ms, ds, fs, _LWA).linear
        tau_r = pin.rnea(mr, dr, th, dth, acc)
        out = np.empty(2 * self.n)
        path = self._path_rows if self._compiled_path else self._path_at(t)
        status = kernels.closed_loop(
            x, m_nom, h_nom, jac, bias, tip_nom, m_pl, h_pl, p_s, v_s, tau_r, path, cf, ci, out, self._aux, self._ws
        )
        if status != kernels.OK and (diagnose or status < kernels.REACH):
            self._failed(status, t, x)
        return out

    def _failed(self, status: int, t: float, x: Array) -> None:
        """Raise the error a kernel status stands for (reach: after the exact check)."""
        if status == kernels.BAD_SHAPE:
            raise StateError(f"the state x = [q; q'] must have shape ({2 * self.n},), got {np.shape(x)}")
        if status == kernels.DIVERGED:
            what = f"diverged: a non-finite state or a rate above {DIVERGENCE_LIMIT:g} rad/s"
            raise SimulationError(state_message(what, t, x, self.plant), time=t, state=x.copy())
        if status == kernels.MTILDE_SINGULAR:
            raise SingularPartition(
                state_message("Mtilde (10) is singular: the micro arm cannot move the end-effector", t, x, self.plant)
                + "; choose other constraint joints or micro angles, or slow the motion"
            )
        if status == kernels.PLANT_NOT_PD:
            raise SimulationError(
                state_message("the plant's mass matrix is not positive definite", t, x, self.plant)
                + ": a body without mass or inertia, or a flexible link with too few segments for its modes",
                time=t,
                state=x.copy(),
            )
        if status == kernels.NON_FINITE:
            raise SimulationError(
                state_message("a non-finite right-hand side from a finite state", t, x, self.plant)
                + f": check the path at t (p_d = {self.path.position(t).tolist()} m) and G = "
                + f"{self.controller.G.tolist()}",
                time=t,
                state=x.copy(),
            )
        self.controller.check_reach(t, x[: self.n], self._m_prime)  # raises OutOfReach with the diagnosis

    def __call__(self, t: float, x: Array) -> Array:
        """x' [rad/s, m/s; rad/s^2, m/s^2], shape (2 n,), at time ``t`` [s] and state ``x``."""
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=x.copy())
        if type(x) is not np.ndarray or x.dtype != _F64 or not x.flags.c_contiguous:
            x = np.ascontiguousarray(x, dtype=np.float64)  # one compiled signature: float64, contiguous
        return self._rhs(float(t), x)

    def jacobian(self, t: float, x: Array) -> Array:
        """df/dx by forward differences with a fixed relative step (1e-7 max(1, |x_i|)).

        scipy's own adaptive finite differences pick steps near 1e-13 for rates close to zero,
        where rounding dominates; with that Jacobian Radau, BDF and LSODA all stall once the
        arm is at rest (measured on fig4a / fig4b). This fixed step does not."""
        f0 = self(t, x)
        jac = np.empty((x.size, x.size))
        for i in range(x.size):
            xi = x.copy()
            step = _JAC_STEP * max(1.0, abs(x[i]))
            xi[i] += step
            jac[:, i] = (self(t, xi) - f0) / step
        return jac


def state_message(what: str, t: float, x: Array, robot: FlexibleRobot) -> str:
    n = robot.nq
    parts = ", ".join(f"{name}={val:.4g}" for name, val in zip(robot.coordinate_names, x[:n], strict=True))
    return f"{what} at t = {t:.4f} s in state q = [{parts}], |q'|max = {np.abs(x[n:]).max():.3g}"
