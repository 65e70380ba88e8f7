"""Macro torques U: computed torque of the rigid nominal robot along the rigid reference.

    U = S_U [ M_r(theta) (q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')) + h_r(theta, theta') ]

with M_r, h_r the rigid version of the nominal robot (Pinocchio's rigid model of the same URDF,
gravity as the nominal model has it), theta the measured joint angles, and the PD acting on the
macro joint errors only (Kp, Kd are zero on the micro joints). The bracket is one RNEA call; its
reference part q_r'' + Kp q_r + Kd q_r' is a single cubic spline in t (the reference's splines,
combined once), so that U costs one spline piece and one RNEA per evaluation. The law's constants
are one frozen :class:`MacroModel` (built by :class:`MacroComputedTorque`); the joint-space
acceleration is one compiled function, :func:`macro_acceleration`, which
:class:`MacroComputedTorque` and the closed loop's kernel both call, and
:func:`macro_torque_derivative` its derivative for the closed loop's Jacobian.
"""

from __future__ import annotations

from typing import NamedTuple, TypeVar

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..jit import njit
from ..model.robot import FlexibleRobot
from .config import MacroGains
from .reference import RigidReference
from .trajectory import interval

__all__ = ["MacroComputedTorque", "MacroGains", "MacroModel", "feedforward", "macro_acceleration"]

Array = NDArray[np.float64]


class MacroModel(NamedTuple):
    """The macro law's constants as the compiled functions read them (built by
    :class:`MacroComputedTorque`, read-only). Shapes: nr rigid joints, n_knots the reference's grid.

    Attributes:
        knots: the reference's grid (n_knots,) [s], ascending.
        pieces: q_r'' + Kp q_r + Kd q_r' as one spline, (n_knots - 1, nr, 4): on
            [knots[i], knots[i + 1]) the coefficients of dt^3, dt^2, dt, 1 (dt = t - knots[i] [s]).
        rest: its value at rest before and after the grid, (2, nr) [rad/s^2] (Kp q_r(t0), Kp q_r(t1)).
        kp: Kp per rigid joint (nr,) [1/s^2], zero on the micro joints.
        kd: Kd per rigid joint (nr,) [1/s].
        macro: the macro joints (indices among the rigid joints), one U actuator each (m - p,).
    """

    knots: Array
    pieces: Array
    rest: Array
    kp: Array
    kd: Array
    macro: NDArray[np.int64]


@njit(inline=True)
def feedforward(model: MacroModel, t: float, out: Array) -> None:
    """q_r''(t) + Kp q_r(t) + Kd q_r'(t) [rad/s^2] into ``out`` (nr,) at time ``t`` [s]: the spline
    piece of ``t`` (:class:`MacroModel`), its value at rest outside the grid."""
    knots, pieces, rest = model.knots, model.pieces, model.rest
    n_knots, nr = knots.shape[0], out.shape[0]
    if t <= knots[0] or t >= knots[n_knots - 1]:  # at rest outside the grid
        r = 0 if t <= knots[0] else 1
        for i in range(nr):
            out[i] = rest[r, i]
        return
    lo = interval(knots, t)  # the piece: knots[lo] <= t < knots[lo + 1]
    dt = t - knots[lo]
    for i in range(nr):
        c = pieces[lo, i]
        out[i] = ((c[0] * dt + c[1]) * dt + c[2]) * dt + c[3]


@njit(inline=True)
def macro_acceleration(model: MacroModel, t: float, theta: Array, dtheta: Array, out: Array) -> None:
    """q_r'' + Kp (q_r - theta) + Kd (q_r' - theta') [rad/s^2] into ``out`` (nr,): the macro law's
    joint-space acceleration at time ``t`` [s] from the measured angles ``theta`` [rad] and rates
    ``dtheta`` [rad/s] (nr,); the spline as in :func:`feedforward`."""
    feedforward(model, t, out)
    kp, kd = model.kp, model.kd
    for i in range(out.shape[0]):
        out[i] -= kp[i] * theta[i] + kd[i] * dtheta[i]


@njit(inline=True)
def macro_torques(model: MacroModel, tau_rigid: Array, u: Array) -> None:
    """U = S_U rnea_rigid(theta, theta', acc) [N m] into ``u`` (m - p,): the macro joints' entries
    of the rigid model's RNEA ``tau_rigid`` (nr,) at the acceleration of :func:`macro_acceleration`."""
    macro = model.macro
    for i in range(u.shape[0]):
        u[i] = tau_rigid[macro[i]]


@njit
def macro_torque_derivative(model: MacroModel, dtau_dq: Array, dtau_dv: Array, m_rigid: Array, du: Array) -> None:
    """dU/dx (m - p, 2 n) into ``du`` of U = S_U rnea_rigid(theta, theta', acc(theta, theta')),
    theta the first nr coordinates of x = [q; q']: the rigid model's RNEA derivatives ``dtau_dq``,
    ``dtau_dv`` (nr, nr) at acc held, and its mass matrix ``m_rigid`` (upper triangle, d rnea / d acc)
    times d acc / d theta = -Kp, d acc / d theta' = -Kd. ``du`` zero elsewhere."""
    n = du.shape[1] // 2
    kp, kd, macro = model.kp, model.kd, model.macro
    du[:, :] = 0.0
    for k in range(min(kp.shape[0], n)):
        for i in range(du.shape[0]):
            j = macro[i]
            mjk = m_rigid[j, k] if j <= k else m_rigid[k, j]  # M's upper triangle
            du[i, k] = dtau_dq[j, k] - kp[k] * mjk
            du[i, n + k] = dtau_dv[j, k] - kd[k] * mjk


class MacroComputedTorque:
    """The macro law. ``rigid`` is the rigid version of the controller's nominal robot.

    Attributes:
        rigid: that robot; its Pinocchio model is the one the law's RNEA runs on.
        reference: the rigid reference q_r(t).
        macro: the macro joints (indices among the rigid joints), one U actuator each.
        gains: the PD gains.
        model: the law's constants for the compiled functions (:class:`MacroModel`; ``None`` when
            the reference has no cubic spline).
    """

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
        self._rigid_model = rigid.model
        self._rigid_data = rigid.model.createData()
        m = self.macro
        consecutive = bool(m) and m == list(range(m[0], m[0] + len(m)))
        self._macro = slice(m[0], m[0] + len(m)) if consecutive else np.array(m, dtype=np.intp)
        self._knots, self._pieces = self._feedforward_pieces()
        self._rest = np.zeros((2, n))  # Kp q_r at rest before and after the grid
        if self._knots.size:
            self._rest[0], self._rest[1] = self._at_rest(self._knots[0] - 1.0), self._at_rest(self._knots[-1] + 1.0)
        self._views = {k: _read_only(a) for k, a in (("kp", self._kp), ("kd", self._kd), ("knots", self._knots))}
        self._views["rest"] = _read_only(self._rest)
        self.model: MacroModel | None = None  # the compiled law's constants (None: no spline)
        if self._pieces is not None:
            self.model = MacroModel(
                self._views["knots"],
                _read_only(self._pieces),
                self._views["rest"],
                self._views["kp"],
                self._views["kd"],
                _read_only(np.array(self.macro, dtype=np.int64)),
            )

    # ------------------------------------------------------------------ read-only views
    @property
    def joint_kp(self) -> Array:
        """Kp per rigid joint [1/s^2], shape (nr,): the gain on the macro joints, zero elsewhere."""
        return self._views["kp"]

    @property
    def joint_kd(self) -> Array:
        """Kd per rigid joint [1/s], shape (nr,)."""
        return self._views["kd"]

    @property
    def knots(self) -> Array:
        """The reference's grid [s], shape (n_knots,) (empty when it has no spline)."""
        return self._views["knots"]

    @property
    def pieces(self) -> Array | None:
        """q_r'' + Kp q_r + Kd q_r' on each grid interval, shape (n_knots - 1, nr, 4): coefficients
        of dt^3, dt^2, dt, 1 (``None`` when the reference has no cubic spline)."""
        return None if self._pieces is None else _read_only(self._pieces)

    @property
    def rest_feedforward(self) -> Array:
        """Kp q_r [rad/s^2] at rest before and after the grid, shape (2, nr)."""
        return self._views["rest"]

    # ------------------------------------------------------------------ the law
    def _feedforward_pieces(self) -> tuple[Array, Array | None]:
        """q_r'' + Kp q_r + Kd q_r' on each grid interval as (n, 4) coefficients of (dt^3, dt^2, dt, 1),
        from the reference's cubic spline q_r = c0 dt^3 + c1 dt^2 + c2 dt + c3 (None: no spline)."""
        spline = getattr(self.reference, "spline", None)
        c = getattr(spline, "c", None)
        if spline is None or c is None or c.ndim != 3 or c.shape[0] != 4:
            return np.zeros(0), None
        kp, kd = self._kp[:, None], self._kd[:, None]
        c0, c1, c2, c3 = (np.asarray(ci).T for ci in c)  # each (n, N - 1)
        pieces = np.stack([kp * c0, kp * c1 + 3 * kd * c0, kp * c2 + 2 * kd * c1 + 6 * c0, kp * c3 + kd * c2 + 2 * c1])
        knots = np.array(spline.x, dtype=np.float64)
        return knots, np.ascontiguousarray(pieces.transpose(2, 1, 0))  # (N - 1, n, 4)

    def _at_rest(self, t: float) -> Array:
        """q_r'' + Kp q_r + Kd q_r' [rad/s^2] from the reference itself (at rest outside the grid)."""
        qr, dqr, ddqr = self.reference(t)
        return np.asarray(ddqr + self._kp * qr + self._kd * dqr, dtype=np.float64)

    def feedforward(self, t: float) -> Array:
        """q_r''(t) + Kp q_r(t) + Kd q_r'(t) [rad/s^2], shape (nr,)."""
        if self.model is None:
            return self._at_rest(t)
        out = np.empty(self._kp.shape[0])
        feedforward(self.model, float(t), out)
        return out

    def acceleration(self, t: float, theta: Array, dtheta: Array) -> Array:
        """q_r'' + Kp (q_r - theta) + Kd (q_r' - theta') [rad/s^2], shape (nr,), from the measured
        joint angles [rad] and rates [rad/s]."""
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        dtheta = np.ascontiguousarray(dtheta, dtype=np.float64)
        if self.model is None:
            return self._at_rest(t) - self._kp * theta - self._kd * dtheta
        out = np.empty(self._kp.shape[0])
        macro_acceleration(self.model, float(t), theta, dtheta, out)
        return out

    def __call__(self, t: float, theta: Array, dtheta: Array) -> Array:
        """U [N m], shape (len(macro),), from the measured joint angles [rad] and rates [rad/s]."""
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        dtheta = np.ascontiguousarray(dtheta, dtype=np.float64)
        tau = pin.rnea(self._rigid_model, self._rigid_data, theta, dtheta, self.acceleration(t, theta, dtheta))
        return tau[self._macro]


_Scalar = TypeVar("_Scalar", bound=np.generic)


def _read_only(a: NDArray[_Scalar]) -> NDArray[_Scalar]:
    """A read-only view of ``a`` (the law keeps the writable original)."""
    view = a.view()
    view.setflags(write=False)
    return view
