"""The plant alone, eq. (1): accelerations from the state and the actuator torques, and their derivatives.

    M(q) q'' + h(q, q') = B tau,   h = P^T rnea(P q, P q', 0) + K q + D q'              (1)

In the Model/Data style of Pinocchio and Crocoddyl: :class:`PlantModel` is the frozen, compiled
description of the plant (the projection P by columns, [K D], B, the divergence limit), built once
from a :class:`~micromacro.model.robot.FlexibleRobot`; :class:`PlantData` holds the buffers of
one evaluation (Pinocchio's ``Data``, the segment-joint states, M's Cholesky factor, x', the
derivatives); :class:`Plant` pairs them with the Pinocchio model:

    plant = Plant(robot);  data = plant.create_data()
    xdot = plant.calc(data, x, tau)            # [q'; q''] (2 n,)
    fx, fu = plant.calc_diff(data, x, tau)     # d x'/d x (2 n, 2 n), d x'/d tau (2 n, m)

The compiled work is :func:`lift_state` before Pinocchio's passes and :func:`accelerations` after
them (one call each); :func:`derivatives` and :func:`torque_derivatives` turn Pinocchio's RNEA
derivatives into df/dx and df/dtau. The closed loop (:mod:`micromacro.simulation.kernels`) calls the
same functions on the same :class:`PlantModel`: eq. (1) is written here once. One ``PlantData``
per thread.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import Diverged, SimulationError, StateError
from ..jit import entry_point as _entry_point
from ..jit import njit
from ..model import projection as proj
from ..model.passes import WORLD
from ..model.projection import Csc, csc, lift
from ..model.robot import FlexibleRobot

Array = NDArray[np.float64]

DIVERGENCE_LIMIT = 1e4  # [rad/s, m/s] a coordinate rate beyond this is a diverged integration

# status codes of the compiled functions
OK = 0
DIVERGED = 1  # non-finite state or a rate beyond the divergence limit
BAD_SHAPE = 2  # x is not of length 2 n, or tau not of length m
NOT_PD = 4  # the plant's mass matrix is not positive definite
NON_FINITE = 5  # a non-finite right-hand side from a finite state (non-finite torques)


class PlantModel(NamedTuple):
    """The plant's constants of eq. (1), as the compiled functions read them (built by
    :func:`plant_model`; read-only arrays). Shapes: n coordinates, nv segment joints, m actuators.

    Attributes:
        n: coordinates.
        projection: P (nv, n) by columns (:func:`micromacro.model.projection.csc`), q_full = P q.
        kd: [K D] (n, 2 n) [N m/rad, N/m; N m s/rad, N s/m]: K q + D q' = [K D] [q; q'].
        b: the actuation matrix B (n, m).
        divergence: [rad/s, m/s] a rate beyond it is a diverged state.
    """

    n: int
    projection: Csc
    kd: Array
    b: Array
    divergence: float


def plant_model(
    robot: FlexibleRobot, divergence: float = DIVERGENCE_LIMIT, projection: Array | None = None
) -> PlantModel:
    """The :class:`PlantModel` of ``robot``: its K, D and B, and its P (default: the robot's own,
    in Pinocchio's joint order; an engine with another joint order gives its own, shape (nv, n))."""
    p = csc(np.asarray(robot.projection if projection is None else projection, dtype=np.float64))
    kd = np.ascontiguousarray(np.hstack([robot.stiffness_matrix, robot.damping_matrix]), dtype=np.float64)
    b = np.ascontiguousarray(robot.actuation_matrix, dtype=np.float64)
    for a in (kd, b):
        a.setflags(write=False)
    return PlantModel(robot.nq, p, kd, b, float(divergence))


# ----------------------------------------------------------------------------- compiled work
@njit(inline=True)
def check_state(model: PlantModel, x: Array) -> int:
    """OK, BAD_SHAPE or DIVERGED (x not finite, or a rate beyond ``model.divergence``)."""
    n = model.n
    if x.shape[0] != 2 * n:
        return BAD_SHAPE
    for i in range(2 * n):
        xi = x[i]
        if not math.isfinite(xi) or (i >= n and abs(xi) > model.divergence):
            return DIVERGED
    return OK


@njit(inline=True)
def lift_state(model: PlantModel, x: Array, q_full: Array, v_full: Array) -> int:
    """q_full = P q, v_full = P q' [rad, rad/s] (the segment joints) from x = [q; q']; returns
    :func:`check_state`'s status (nothing written unless OK)."""
    status = check_state(model, x)
    if status != OK:
        return status
    n, p = model.n, model.projection
    lift(x[:n], p.ptr, p.row, p.val, q_full)
    lift(x[n:], p.ptr, p.row, p.val, v_full)
    return OK


@njit(inline=True)
def cholesky(a: Array) -> bool:
    """a (n, n) symmetric positive definite -> its Cholesky factor L in the lower triangle, in
    place. False when a is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    return True


@njit(inline=True)
def cholesky_solve(l: Array, b: Array) -> bool:
    """b <- a^-1 b in place (b (n,)) from the Cholesky factor L of a in the lower triangle of ``l``
    (as :func:`cholesky` leaves it). False (b partly written) when a pivot is not positive."""
    n = l.shape[0]
    for i in range(n):  # L y = b
        if not l[i, i] > 0.0:
            return False
        s = b[i]
        for k in range(i):
            s -= l[i, k] * b[k]
        b[i] = s / l[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = b[i]
        for k in range(i + 1, n):
            s -= l[k, i] * b[k]
        b[i] = s / l[i, i]
    return True


@njit(inline=True)
def modal_terms(model: PlantModel, x: Array, m_full: Array, h_full: Array, m: Array, h: Array, tmp: Array) -> None:
    """M = P^T M_full P (n, n) and h = P^T h_full + K q + D q' (n,) of eq. (1) into ``m``, ``h``
    (:func:`micromacro.model.projection.modal_terms`; ``tmp`` (n, nv) workspace)."""
    proj.modal_terms(model.projection, model.kd, x, m_full, h_full, m, h, tmp)


@njit(inline=True)
def solve(model: PlantModel, x: Array, m: Array, h: Array, tau: Array, out: Array) -> int:
    """Eq. (1) solved for q'': M q'' = B tau - h, into out = [q'; q''] (2 n,), from the modal M
    (overwritten by its Cholesky factor) and h of :func:`modal_terms` at ``x`` = [q; q'] and the
    actuator torques ``tau`` (m,) [N m, N]. Returns OK, NOT_PD or NON_FINITE."""
    n, b = model.n, model.b
    for i in range(n):
        s = -h[i]
        for j in range(tau.shape[0]):
            s += b[i, j] * tau[j]
        out[n + i] = s
        out[i] = x[n + i]
    if not cholesky(m) or not cholesky_solve(m, out[n:]):
        return NOT_PD
    for i in range(2 * n):
        if not math.isfinite(out[i]):
            return NON_FINITE
    return OK


@njit
def accelerations(
    model: PlantModel, x: Array, tau: Array, m_full: Array, h_full: Array, m: Array, h: Array, tmp: Array, out: Array
) -> int:
    """Eq. (1) solved for q'' into out = [q'; q''] (2 n,), M's Cholesky factor left in ``m``:
    :func:`modal_terms`, then :func:`solve`. The one solve of the plant alone and of the closed
    loop (:func:`micromacro.simulation.kernels.closed_loop`).

    Args:
        x: [q; q'] (2 n,) [rad, m; rad/s, m/s]; tau: actuator torques (m,) [N m, N].
        m_full, h_full: Pinocchio's CRBA (nv, nv) and rnea(P q, P q', 0) (nv,) at the state.
        m, h, tmp: workspaces (n, n), (n,), (n, nv).
    Returns OK, BAD_SHAPE (tau), NOT_PD or NON_FINITE."""
    if tau.shape[0] != model.b.shape[1]:
        return BAD_SHAPE
    modal_terms(model, x, m_full, h_full, m, h, tmp)
    return solve(model, x, m, h, tau, out)


@njit
def partitioned_accelerations(
    m: Array, h: Array, b_tau: Array, free: NDArray[np.int64], fixed: NDArray[np.int64], a_fixed: Array, out: Array
) -> bool:
    """Eq. (1) with the accelerations ``a_fixed`` of the coordinates ``fixed`` given: the free
    coordinates' accelerations M_ff a_f = (B tau)_f - h_f - M_fp a_p into ``out`` (len(free),)
    (``m`` (n, n) and ``h`` (n,) of :func:`modal_terms`, ``b_tau`` = B tau (n,)). False when
    M_ff is not positive definite."""
    nf = free.shape[0]
    mff = np.empty((nf, nf))
    for i in range(nf):
        s = b_tau[free[i]] - h[free[i]]
        for k in range(fixed.shape[0]):
            s -= m[free[i], fixed[k]] * a_fixed[k]
        out[i] = s
        for j in range(nf):
            mff[i, j] = m[free[i], free[j]]
    if not cholesky(mff):
        return False
    cholesky_solve(mff, out)
    return True


@njit
def derivatives(model: PlantModel, chol: Array, dq_full: Array, dv_full: Array, dtau: Array, fx: Array) -> bool:
    """df/dx (2 n, 2 n) of x' = [q'; q''(x, tau(x))] into ``fx``: M dq'' = B dtau - d(M q'' + h)
    at fixed q'' (eq. 1 differentiated), from Pinocchio's RNEA derivatives at the plant's own
    acceleration P q'' (``dq_full``, ``dv_full`` (nv, nv)) carried along P
    (:func:`micromacro.model.projection.residual_derivative`), K q + D q' moving with x, the
    torques' derivatives ``dtau`` (m, 2 n) (zeros: torques held) and M's Cholesky factor
    ``chol`` (:func:`accelerations`'). False when a pivot of ``chol`` is not positive."""
    n, p, b = model.n, model.projection, model.b
    dp = proj.residual_derivative(dq_full, dv_full, p, p, model.kd)
    col = np.empty(n)
    for c in range(2 * n):
        for i in range(n):
            s = -dp[i, c]
            for j in range(dtau.shape[0]):
                s += b[i, j] * dtau[j, c]
            col[i] = s
        if not cholesky_solve(chol, col):
            return False
        for i in range(n):
            fx[i, c] = 1.0 if c == n + i else 0.0  # d q' / d x
            fx[n + i, c] = col[i]
    return True


@njit
def torque_derivatives(model: PlantModel, chol: Array, fu: Array) -> None:
    """df/dtau (2 n, m) of x' = [q'; q''] into ``fu``: [0; M^-1 B] (eq. 1), from M's Cholesky
    factor ``chol`` (:func:`accelerations`')."""
    n, b = model.n, model.b
    col = np.empty(n)
    for c in range(b.shape[1]):
        for a in range(n):
            col[a] = b[a, c]
        cholesky_solve(chol, col)
        for i in range(n):
            fu[i, c] = 0.0
            fu[n + i, c] = col[i]


# ----------------------------------------------------------------------------- the model/data pair
_F64 = np.dtype(np.float64)


_PLAIN = 0x1 | 0x100 | 0x400  # numpy's C_CONTIGUOUS | ALIGNED | WRITEABLE flag bits


def _plain_vector(a: object) -> bool:
    """A writable, aligned, C-contiguous float64 vector: the argument types the kept entry points take."""
    return type(a) is np.ndarray and a.ndim == 1 and a.dtype == _F64 and a.flags.num & _PLAIN == _PLAIN


class PlantData:
    """The buffers of one plant evaluation (one per thread): Pinocchio's ``Data``, the
    segment-joint states ``q_full``, ``v_full`` (nv,), M's Cholesky factor ``m`` (n, n), the
    right-hand side ``xdot`` (2 n,) and the derivatives ``fx`` (2 n, 2 n), ``fu`` (2 n, m) of the
    last :meth:`Plant.calc` / :meth:`Plant.calc_diff`."""

    def __init__(self, plant: Plant) -> None:
        n, nv, m = plant.model.n, plant.nv, plant.m
        self.pinocchio = plant.pinocchio.createData()
        self.q_full, self.v_full, self.a_full = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self.m, self.h, self.tmp = np.zeros((n, n)), np.zeros(n), np.zeros((n, nv))
        self.xdot = np.zeros(2 * n)
        self.fx, self.fu = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, m))
        self.held = np.zeros((m, 2 * n))  # d tau / d x of fx: the torques held
        self.evaluations = 0  # calls of calc (calc_diff's own evaluation included)


class Plant:
    """Eq. (1) of ``robot`` as a compiled model: :attr:`model` (:class:`PlantModel`) and the
    Pinocchio model of its segment chain, with :class:`PlantData` buffers from :meth:`create_data`.

    Args:
        robot: the robot (its P, K, D, B, gravity and segment model).
        divergence: [rad/s, m/s] a rate beyond it is a diverged state (:class:`Diverged`).
    """

    def __init__(self, robot: FlexibleRobot, divergence: float = DIVERGENCE_LIMIT) -> None:
        self.robot = robot
        self.model = plant_model(robot, divergence)
        self.pinocchio = robot.model
        self.nv = int(robot.model.nv)
        self.n = robot.nq
        self.m = int(robot.actuation_matrix.shape[1])
        # lift_state and accelerations without numba's type dispatch, for the argument types of the
        # first calc (Pinocchio's arrays, the data's buffers, plain float64 vectors x and tau)
        self._lift: Callable[..., int] | None = None
        self._accelerations: Callable[..., int] | None = None

    def create_data(self) -> PlantData:
        """New buffers for :meth:`calc` and :meth:`calc_diff`."""
        return PlantData(self)

    def calc(self, data: PlantData, x: Array, tau: Array, out: Array | None = None) -> Array:
        """x' = [q'; q''] [rad/s, m/s; rad/s^2, m/s^2] (2 n,) at the state ``x`` = [q; q'] (2 n,)
        under the actuator torques ``tau`` [N m, N] (m,): eq. (1). Returns ``data.xdot`` (a view:
        copy it before the next call), or ``out`` (a float64 vector of 2 n) filled in its place.

        Raises:
            StateError: ``x`` or ``tau`` of the wrong size.
            Diverged: a non-finite state or a rate beyond the divergence limit.
            SimulationError: M not positive definite, or non-finite accelerations (non-finite torques).
        """
        xdot = data.xdot
        if out is not None:
            if not _plain_vector(out) or out.shape != xdot.shape:
                raise StateError(f"out must be a writable float64 vector of {xdot.size} values")
            xdot = out
        if self._accelerations is not None and _plain_vector(x) and _plain_vector(tau):
            return self.calc_plain(data, x, tau, xdot)
        try:
            x = np.ascontiguousarray(x, dtype=np.float64)
            tau = np.ascontiguousarray(tau, dtype=np.float64)
        except (TypeError, ValueError):
            raise StateError(
                f"the state x [rad, m; rad/s, m/s] ({2 * self.n},) and the torques [N m] ({self.m},) must be "
                "arrays of numbers"
            ) from None
        model = self.model
        status, m_full, h_full = self._passes(lift_state, data, x)
        if status == OK:
            args = (model, x, tau, m_full, h_full, data.m, data.h, data.tmp, xdot)
            status = accelerations(*args)
            if self._accelerations is None and _plain_vector(x) and _plain_vector(tau):
                self._lift = _entry_point(lift_state, (model, x, data.q_full, data.v_full))
                self._accelerations = _entry_point(accelerations, args) if self._lift is not None else None
        data.evaluations += 1
        if status != OK:
            self._failed(status, x, tau)
        return xdot

    def calc_plain(self, data: PlantData, x: Array, tau: Array, out: Array) -> Array:
        """:meth:`calc` into ``out`` for callers whose ``x``, ``tau`` and ``out`` are plain float64
        vectors of the right sizes (an integrator's own stage arrays, a controller's torque
        buffer): without the argument checks once :meth:`calc` has bound the entry points."""
        acc = self._accelerations
        if acc is None:
            return self.calc(data, x, tau, out)
        status, m_full, h_full = self._passes(self._lift, data, x)
        if status == OK:
            status = acc(self.model, x, tau, m_full, h_full, data.m, data.h, data.tmp, out)
        data.evaluations += 1
        if status != OK:
            self._failed(status, x, tau)
        return out

    def terms(self, data: PlantData, x: Array) -> tuple[Array, Array]:
        """(M (n, n), h (n,)) of eq. (1) at ``x`` = [q; q'] (views of ``data``: copy them before
        the next call); :class:`StateError` / :class:`Diverged` as :meth:`calc`."""
        status, m_full, h_full = self._passes(lift_state, data, x)
        if status != OK:
            self._failed(status, x, np.zeros(self.m))
        modal_terms(self.model, x, m_full, h_full, data.m, data.h, data.tmp)
        data.evaluations += 1
        return data.m, data.h

    def _passes(self, lift: Any, data: PlantData, x: Array) -> tuple[int, Array | None, Array | None]:
        """The segment-joint state of ``x`` (``lift``: :func:`lift_state` or its entry point), then
        Pinocchio's CRBA and RNEA there: (status, M_full, h_full), the arrays None unless OK."""
        status = lift(self.model, x, data.q_full, data.v_full)
        if status != OK:
            return status, None, None
        pd = data.pinocchio
        m_full = pin.crba(self.pinocchio, pd, data.q_full, WORLD)
        return status, m_full, pin.nonLinearEffects(self.pinocchio, pd, data.q_full, data.v_full)

    def calc_diff(self, data: PlantData, x: Array, tau: Array, *, evaluated: bool = False) -> tuple[Array, Array]:
        """(df/dx (2 n, 2 n), df/dtau (2 n, m)) of :meth:`calc` at (x, tau), in closed form from
        Pinocchio's RNEA derivatives (exact up to rounding). ``evaluated``: :meth:`calc` was just
        called on ``data`` at this (x, tau) (its factor and x' are reused); otherwise it is called
        first. Returns views of ``data.fx``, ``data.fu``."""
        if not evaluated:
            self.calc(data, x, tau)
        model, p = self.model, self.model.projection
        lift(data.xdot[model.n :], p.ptr, p.row, p.val, data.a_full)
        dq, dv, _ = pin.computeRNEADerivatives(self.pinocchio, data.pinocchio, data.q_full, data.v_full, data.a_full)
        derivatives(model, data.m, dq, dv, data.held, data.fx)
        torque_derivatives(model, data.m, data.fu)
        return data.fx, data.fu

    def _failed(self, status: int, x: Array, tau: Array) -> None:
        n, m = self.n, self.m
        if status == BAD_SHAPE:
            if np.shape(x) != (2 * n,):
                raise StateError(f"the state x = [q; q'] must have shape ({2 * n},), got {np.shape(x)}")
            raise StateError(
                f"the torques must have shape ({m},) (one per actuator: {', '.join(self.robot.actuator_names)}), "
                f"got {np.shape(tau)}"
            )
        if status == DIVERGED:
            raise Diverged(
                f"diverged: a non-finite state or a rate above {self.model.divergence:g} rad/s", state=np.array(x)
            )
        if status == NOT_PD:
            raise SimulationError(
                "the plant's mass matrix is not positive definite: a body without mass or inertia, or a "
                "flexible link with too few segments for its modes",
                state=np.array(x),
            )
        bad = [
            name
            for name, value in zip(self.robot.actuator_names, np.asarray(tau), strict=False)
            if not math.isfinite(value)
        ]
        raise SimulationError(
            "non-finite accelerations from a finite state"
            + (f": the torques of {', '.join(bad)} are not finite" if bad else ""),
            state=np.array(x),
        )
