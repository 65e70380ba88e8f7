"""Online estimation of the gravity mismatch: G_hat(q) = Y_c(q) (theta_hat - theta_nom), docs/method.md
("Adaptive gravity compensation").

The payload is a body fixed to the last joint: its inertial parameters in that joint's frame,
pi = [m, m c_x, m c_y, m c_z] (mass [kg] and first moments [kg m], c the centre of mass [m]),
enter the joint torques of gravity linearly (Pinocchio's joint-torque regressor at q' = q'' = 0),

    g(q) = g_0(q) + Y_pi(q) pi,     Y_pi = -[J_v^T g_w,  J_w^T ((R e_k) x g_w)]_k            (A1)

with J the joint's Jacobian (world-aligned, at its origin), R its orientation and g_w the gravity
vector. In the modal coordinates Y = P^T Y_pi(P q) (eq. 1's projection). The estimated parameters
theta (a subset: the mass, the centre of mass, or both) give pi = A theta + pi_0. The controller
uses the nominal model with its gravity corrected by the estimate, h_nom + Y A (theta_hat - theta_0),
which is the G of eq. (17) mapped through the partition (eqs. 6, 10, 12):

    G_hat = Y_c (theta_hat - theta_0),  Y_c = M2 Mtilde^-1 [Y1 - B12 B22^-1 Y2; 0] - Y2          (A2)

With only the payload wrong and the arm at rest, the closed loop's error obeys
M' (delta'' + kv delta' + kp delta) = Y_c theta_tilde, theta_tilde = theta - theta_hat, and the
adaptation law (gradient, a Lyapunov design with the strictly positive real filter
(s + lambda) / (s^2 + kv s + kp), 0 < lambda < kv) is

    theta_hat' = gamma b^T (delta' + lambda delta),   b = M'^-1 Y_c                           (A3)

with the estimated mass projected onto [min_mass, inf): a falling estimate's rate is scaled down
linearly to zero across the band of 1 % of min_mass above the floor, so it approaches the floor and
never crosses it (a switching projection would let the integrator's step overshoot it). This
module holds (A1)-(A3); the closed loop calls them each evaluation.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot
from .config import ESTIMABLE
from .law import Partition, reduce_rows

Array = NDArray[np.float64]
PAYLOAD = "payload"  # the body the shipped robots carry their payload as (a link of the URDF)
PARAMETERS = ESTIMABLE  # what adaptive_parameters may name
_AXES = ("x", "y", "z")
PROJECTION_BAND = 0.01  # [-] of min_mass: within it a falling mass estimate's rate goes linearly to 0


class GravityEstimate:
    """The estimated payload parameters theta and their regressor (A1) on the nominal model.

    Args:
        nominal: the controller's model (with gravity, carrying a body named ``payload``).
        parameters: among :data:`PARAMETERS`: ``payload_mass`` (its mass [kg]) and/or
            ``payload_com`` (its first moments m c [kg m] in its joint's frame, x, y, z).
        gain: gamma of (A3), > 0; filter_rate: lambda [1/s] of (A3); min_mass: the projection's
            floor [kg], > 0.

    Attributes:
        names: the estimated state's names (``payload_mass``, ``payload_mcx`` ... [kg, kg m]).
        theta0: the nominal model's values of them, the estimate's start (k,).
        mass_index: the index of the mass in theta (None when the mass is not estimated).
    """

    def __init__(
        self, nominal: FlexibleRobot, parameters: tuple[str, ...], gain: float, filter_rate: float, min_mass: float
    ) -> None:
        where = "controller setting adaptive_parameters"
        if not parameters:
            raise ControlError(f"{where} is empty: name at least one of {', '.join(PARAMETERS)}", setting=where)
        for name in parameters:
            if name not in PARAMETERS:
                raise ControlError(
                    f"{where} names {name!r}, no estimable parameter of a link; valid: {', '.join(PARAMETERS)}",
                    setting="adaptive_parameters",
                    value=name,
                )
        if len(set(parameters)) != len(parameters):
            raise ControlError(f"{where} names a parameter twice: {list(parameters)}", setting="adaptive_parameters")
        if PAYLOAD not in nominal.link_names():
            raise ControlError(
                f"{where} = {list(parameters)} needs a link named {PAYLOAD!r} in the robot; "
                f"links: {', '.join(nominal.link_names())}",
                setting="adaptive_parameters",
            )
        if not nominal.gravity_enabled:
            raise ControlError(
                f"{where} = {list(parameters)}: the controller's model has no gravity, so the estimate has "
                "nothing to act on; set [nominal] gravity = true",
                setting="adaptive_parameters",
            )
        for value, what in ((gain, "adaptive_gain"), (filter_rate, "adaptive_filter"), (min_mass, "adaptive_min_mass")):
            if not (value > 0 and math.isfinite(value)):
                raise ControlError(
                    f"controller setting {what} must be a finite number > 0, got {value!r}", setting=what
                )
        self.nominal = nominal
        model = nominal.model
        frame = model.frames[model.getFrameId(PAYLOAD)]
        self.joint = int(frame.parentJoint)
        offset = np.array(frame.placement.translation, dtype=float)  # the payload's point in the joint frame [m]
        mass = float(nominal.link_mass(PAYLOAD))
        self.pi_nominal = np.concatenate([[mass], mass * offset])  # [kg, kg m]
        self.parameters = tuple(parameters)
        with_mass, with_com = "payload_mass" in parameters, "payload_com" in parameters
        if with_mass and with_com:
            a, pi0 = np.eye(4), np.zeros(4)
        elif with_mass:  # pi = m [1, c_nom]
            a, pi0 = np.concatenate([[1.0], offset])[:, None], np.zeros(4)
        else:  # pi = [m_nom, m c]
            a, pi0 = np.vstack([np.zeros((1, 3)), np.eye(3)]), np.array([mass, 0.0, 0.0, 0.0])
        self.A, self.pi0 = a, pi0
        self.names = (["payload_mass"] if with_mass else []) + ([f"payload_m{ax}" for ax in _AXES] if with_com else [])
        self.theta0 = np.linalg.lstsq(a, self.pi_nominal - pi0, rcond=None)[0]
        self.mass_index = 0 if with_mass else None
        self.gain, self.filter_rate, self.min_mass = float(gain), float(filter_rate), float(min_mass)
        self._data = model.createData()
        self._gravity = np.array(model.gravity.linear, dtype=float)
        self._projection = np.asarray(nominal.projection, dtype=float)

    def regressor(self, q: Array) -> Array:
        """Y A (A1) in the modal coordinates at ``q`` (n,): the generalized gravity forces [N m, N]
        per unit of each estimated parameter, shape (n, k)."""
        model, data, g = self.nominal.model, self._data, self._gravity
        qf = self._projection @ q
        pin.computeJointJacobians(model, data, qf)
        jac = pin.getJointJacobian(model, data, self.joint, pin.LOCAL_WORLD_ALIGNED)
        rot = data.oMi[self.joint].rotation
        y = np.empty((jac.shape[1], 4))
        y[:, 0] = -jac[:3].T @ g  # the mass's weight at the joint origin (A1)
        for k in range(3):
            r = rot[:, k]
            y[:, 1 + k] = -jac[3:].T @ np.array(
                [r[1] * g[2] - r[2] * g[1], r[2] * g[0] - r[0] * g[2], r[0] * g[1] - r[1] * g[0]]
            )  # the first moment's torque (R e_k) x g (A1)
        return self._projection.T @ (y @ self.A)

    def mismatch(self, q: Array, theta: Array) -> Array:
        """The estimated gravity mismatch Y A (theta - theta0) [N m, N] (n,) at ``q``: what the
        controller adds to its model's h."""
        return self.regressor(q) @ (np.asarray(theta, dtype=float) - self.theta0)

    def payload_mass(self, theta: Array) -> Array:
        """The estimated payload mass [kg] of estimates ``theta`` (..., k): the nominal mass when
        the mass is not estimated."""
        theta = np.asarray(theta, dtype=float)
        if self.mass_index is None:
            return np.full(theta.shape[:-1], float(self.pi_nominal[0]))
        return theta[..., self.mass_index].copy()


def constraint_regressor(y: Array, m_nom: Array, mtilde: Array, part: Partition) -> Array:
    """Y_c = M2 Mtilde^-1 [Y1 - B12 B22^-1 Y2; 0] - Y2 (A2) [N m per parameter unit], shape (p, k),
    from the modal regressor ``y`` (n, k), the nominal M (n, n) and Mtilde (n, n) (10)."""
    r1, r2 = part.r1, part.r2
    rhs = np.zeros((len(r1) + len(r2), y.shape[1]))  # [Ybar; 0] (10)
    reduce_rows(part, np.ascontiguousarray(y, dtype=np.float64), rhs[: len(r1)])  # Ybar = Y1 - B12 B22^-1 Y2 (6)
    return m_nom[r2] @ np.linalg.solve(mtilde, rhs) - y[r2]  # (A2)


def adaptation_rate(
    estimate: GravityEstimate,
    theta: Array,
    y_c: Array,
    m_prime: Array,
    delta: Array,
    ddelta: Array,
) -> Array:
    """theta_hat' = gamma b^T (delta' + lambda delta), b = M'^-1 Y_c (A3), with the mass
    projected onto [min_mass, inf) (:data:`PROJECTION_BAND`): shape (k,) [parameter units per s].

    Args:
        theta: the estimate (k,); y_c: (A2) (p, k); m_prime: M' (12) (p, p) [kg];
        delta, ddelta: the measured path error [m] and its rate [m/s] (p,).
    """
    b = np.linalg.solve(m_prime, y_c)
    s = ddelta + estimate.filter_rate * delta  # the filtered error (A3)
    rate = estimate.gain * (b.T @ s)
    i = estimate.mass_index
    if i is not None and rate[i] < 0.0:  # projection: the mass stays >= min_mass
        band = PROJECTION_BAND * estimate.min_mass  # [kg] a falling mass slows to zero across it
        rate[i] *= min(max((theta[i] - estimate.min_mass) / band, 0.0), 1.0)
    return rate


__all__ = ["PARAMETERS", "GravityEstimate", "adaptation_rate", "constraint_regressor"]
