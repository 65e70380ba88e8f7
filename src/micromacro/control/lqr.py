"""A discrete-time LQR on the nominal model linearised at the start of the task, for a controller rate.

The nominal model's eq. (1) is linearised at the task's start, the rest state x_0 = [q_r(0); 0]
(with gravity: the static sag, an equilibrium under the static torques tau_0), in closed form by
:meth:`micromacro.simulation.plant.Plant.calc_diff`:

    dx' = A dx + B dtau,   A = df/dx (2 n, 2 n),  B = df/dtau (2 n, m)

and discretised for the controller's sample period T = 1 / rate_hz [s] with a zero-order hold on
the torques (the input held over a sample, as the sampled-data loop holds it):

    Ad = exp(A T),  Bd = int_0^T exp(A s) ds B,   both from one exponential:
    exp([[A, B], [0, 0]] T) = [[Ad, Bd], [0, I]]                    (Van Loan, IEEE TAC 23(3), 1978)

The gain minimises sum_k dx_k^T Q dx_k + dtau_k^T R dtau_k over the discrete steps (Franklin,
Powell and Workman, "Digital Control of Dynamic Systems", 3rd ed., 1998, sec. 9.3): with P the
stabilising solution of the discrete algebraic Riccati equation

    P = Ad^T P Ad - Ad^T P Bd (R + Bd^T P Bd)^-1 Bd^T P Ad + Q,     K = (R + Bd^T P Bd)^-1 Bd^T P Ad

(scipy.linalg.solve_discrete_are). Q and R follow Bryson's rule: Q = diag(1 / s_x^2), R =
diag(1 / s_tau^2) from the largest acceptable deviations s_x (joint angles, modal amplitudes and
their rates) and torques s_tau. The law tracks the task:

    tau = tau_r(t) - K (x - x_r(t)),  x_r = [q_r; e_r; q_r'; e_r']

with tau_r the nominal model's feedforward along the task (:func:`micromacro.control.task.inverse_dynamics`).
The design rate is the attribute ``rate_hz``; the sampled execution at that rate (zero-order hold)
is the simulation's. Evaluated continuously, as ``calc`` is, the law is the gain's continuous
counterpart and need not be stable: the gain is for the sampled loop.

Why scipy and not python-control: ``solve_discrete_are`` is the same generalised-Schur (Laub)
method that python-control's ``dlqr`` calls through slycot or scipy, scipy is already a
dependency, and the zero-order hold is one matrix exponential; python-control would add a
dependency for two lines. ``tests/test_baselines.py`` checks the gain's closed-loop poles against
an independently iterated Riccati recursion and the discretisation against a quadrature of
exp(A s) B.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.robot import FlexibleRobot
from ..simulation.plant import Plant
from .protocol import ControllerData
from .task import Bound, JointTask, TaskController, check_task, inverse_dynamics
from .trajectory import Spline, evaluate

Array = NDArray[np.float64]

DEFAULT_SCALES = (0.01, 0.01, 0.1, 0.1)  # Bryson's s_x: [rad] joints, [m] modes, [rad/s], [m/s] their rates
DEFAULT_TORQUE_SCALE = 100.0  # [N m] Bryson's s_tau


def linearise(nominal: FlexibleRobot, x0: Array, tau0: Array) -> tuple[Array, Array]:
    """(A (2 n, 2 n), B (2 n, m)) of eq. (1) at the state ``x0`` and torques ``tau0``
    (:meth:`Plant.calc_diff`, closed form)."""
    plant = Plant(nominal)
    fx, fu = plant.calc_diff(plant.create_data(), np.array(x0, dtype=np.float64), np.array(tau0, dtype=np.float64))
    return fx.copy(), fu.copy()


def zero_order_hold(a: Array, b: Array, period: float) -> tuple[Array, Array]:
    """(Ad, Bd) of x' = A x + B u with u held over ``period`` [s] (Van Loan's exponential)."""
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a * period, b * period
    e = scipy.linalg.expm(big)
    return e[:n, :n].copy(), e[:n, n:].copy()


def dlqr(ad: Array, bd: Array, q: Array, r: Array) -> tuple[Array, Array]:
    """(K (m, 2 n), P (2 n, 2 n)): the discrete LQR gain and the DARE's stabilising solution
    (module docstring). :class:`ControlError` when the Riccati solver fails (an unstabilisable
    pair) or the gain does not stabilise (Ad, Bd)."""
    try:
        p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise ControlError(
            f"the discrete Riccati equation has no stabilising solution ({e}): the linearised plant is not "
            "stabilisable at this rate, or Q, R are not positive",
            setting="lqr",
        ) from None
    k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    rho = float(np.max(np.abs(np.linalg.eigvals(ad - bd @ k))))
    if not rho < 1.0:
        raise ControlError(f"the LQR gain leaves a closed-loop pole at |z| = {rho:.6g} >= 1", setting="lqr")
    return np.asarray(k, dtype=np.float64), np.asarray(p, dtype=np.float64)  # float64 already: no copy


class LQRModel(NamedTuple):
    """The law's constants (read-only): the task's ``joints``, ``elastic`` and ``feedforward``
    splines, and ``gain`` K (m, 2 n) [N m/rad, N m/m; N m s/rad, N m s/m]."""

    joints: Spline
    elastic: Spline
    feedforward: Spline
    gain: Array


@njit
def lqr_torques(model: LQRModel, t: float, x: Array, tau: Array, xr: Array, w: Array) -> None:
    """tau = tau_r(t) - K (x - x_r(t)) into ``tau`` (m,) at ``t`` [s], x = [q; q'] (2 n,) of the
    nominal model (``xr`` (2 n,), ``w`` (3, max(n, m)) workspaces)."""
    n = x.shape[0] // 2
    nr = model.joints.first.shape[0]
    m = tau.shape[0]
    evaluate(model.joints, t, xr[:nr], xr[n : n + nr], w[0, :nr])
    if n > nr:
        evaluate(model.elastic, t, xr[nr:n], xr[n + nr :], w[0, : n - nr])
    evaluate(model.feedforward, t, tau, w[1, :m], w[2, :m])
    k = model.gain
    for j in range(m):
        s = 0.0
        for c in range(2 * n):
            s += k[j, c] * (x[c] - xr[c])
        tau[j] -= s


class DiscreteLQR(TaskController):
    """The discrete-time LQR for the rate ``rate_hz`` (module docstring).

    Args:
        nominal: the controller's model (linearised at the task's start).
        task: the joint task.
        rate_hz: the controller's sample rate [Hz] the gain is designed for (> 0).
        state_scale: Bryson's s_x: four numbers (joint angles [rad], modal amplitudes [m], joint
            rates [rad/s], modal rates [m/s]) or 2 n numbers, > 0.
        torque_scale: Bryson's s_tau [N m]: one number or m, > 0.
        plant: the robot whose state is read (default ``nominal``).

    Attributes:
        rate_hz: the design rate [Hz]; period: 1 / rate_hz [s].
        a, b: the continuous linearisation; ad, bd: its zero-order-hold discretisation.
        q_weight, r_weight: Q (2 n, 2 n), R (m, m).
        gain: K (m, 2 n); riccati: P; poles: the eigenvalues of Ad - Bd K (2 n,), abs(z) < 1.
        x0, tau0: the linearisation's state and torques.
    """

    model: LQRModel

    kind = "lqr"

    def __init__(
        self,
        nominal: FlexibleRobot,
        task: JointTask,
        rate_hz: float,
        *,
        state_scale: ArrayLike = DEFAULT_SCALES,
        torque_scale: ArrayLike = DEFAULT_TORQUE_SCALE,
        plant: FlexibleRobot | None = None,
    ) -> None:
        super().__init__(nominal, task, plant)
        check_task(nominal, task)
        if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ControlError(f"rate_hz must be a finite number > 0 [Hz], got {rate_hz!r}", setting="rate_hz")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        n, nr, m = nominal.nq, nominal.n_rigid, self.m
        sx = np.asarray(state_scale, dtype=float).ravel()
        if sx.size == 4:
            sx = np.concatenate(
                [np.full(nr, sx[0]), np.full(n - nr, sx[1]), np.full(nr, sx[2]), np.full(n - nr, sx[3])]
            )
        if sx.size != 2 * n or not (np.all(np.isfinite(sx)) and np.all(sx > 0)):
            raise ControlError(
                f"state_scale must be 4 or {2 * n} finite numbers > 0 (joint angles [rad], modes [m], their rates), "
                f"got {np.asarray(state_scale).tolist()!r:.80}",
                setting="state_scale",
            )
        st = np.broadcast_to(np.asarray(torque_scale, dtype=float), (m,)) if np.size(torque_scale) in (1, m) else None
        if st is None or not (np.all(np.isfinite(st)) and np.all(st > 0)):
            raise ControlError(
                f"torque_scale must be one or {m} finite numbers > 0 [N m], got {torque_scale!r:.80}",
                setting="torque_scale",
            )
        self.q_weight, self.r_weight = np.diag(1.0 / sx**2), np.diag(1.0 / st**2)
        feedforward = inverse_dynamics(nominal, task)
        self.x0, self.tau0 = task.start(), np.array(feedforward.first)
        self.a, self.b = linearise(nominal, self.x0, self.tau0)
        self.ad, self.bd = zero_order_hold(self.a, self.b, self.period)
        self.gain, self.riccati = dlqr(self.ad, self.bd, self.q_weight, self.r_weight)
        self.poles = np.linalg.eigvals(self.ad - self.bd @ self.gain)
        self.gain.setflags(write=False)
        self.model = LQRModel(task.joints, task.elastic, feedforward, self.gain)
        self._torques = Bound(lqr_torques)
        self._derivative = -np.array(self.gain)

    def create_data(self) -> ControllerData:
        data = ControllerData(self.m, self.n)
        n = self.nominal.nq
        data.work = (np.zeros(2 * n), np.zeros((3, max(n, self.m))))
        return data

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        return self.linear_calc(self._torques, data, t, x)

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        """d tau / d x = -K (constant)."""
        return self.linear_calc_diff(self._torques, self._derivative, data, t, x)

    def describe(self) -> dict[str, object]:
        out = super().describe()
        out.update(
            rate_hz=self.rate_hz,
            state_scale=(1.0 / np.sqrt(np.diag(self.q_weight))).tolist(),
            torque_scale=(1.0 / np.sqrt(np.diag(self.r_weight))).tolist(),
            spectral_radius=float(np.max(np.abs(self.poles))),
        )
        return out
