"""The plant under a torque controller: their composition x' = f(t, x) and its Jacobian.

    x' = F(x, tau),  tau = c(t, x)      ->      df/dx = F_x + F_tau c_x            (chain rule)

:class:`ControlledSystem` composes a :class:`~micromacro.simulation.plant.Plant` with any
:class:`~micromacro.control.protocol.TorqueController` (zero torque, open-loop torques, a joint PD,
a Python callable); :class:`PrescribedSystem` composes it with a
:class:`~micromacro.control.prescribed.PrescribedMotion`, whose prescribed joints leave the
integrated state. Both count their evaluations against a budget, as the closed loop does.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..control.prescribed import PrescribedMotion
from ..control.protocol import TorqueController
from ..exceptions import BudgetExceeded, SimulationError
from .loop import forward_jacobian
from .plant import Plant, partitioned_accelerations

Array = NDArray[np.float64]


def at_time(e: SimulationError, t: float, x: Array) -> SimulationError:
    """``e`` with the time [s] and state of the evaluation it came from (a plant's error carries
    neither); ``e`` itself when it has them."""
    return e if e.time is not None else type(e)(str(e), time=t, state=np.array(x))


class ControlledSystem:
    """x' = F(x, c(t, x)) of ``plant`` under ``controller``; the integrated state is x = [q; q'].

    Args:
        plant: the compiled plant model (:class:`~micromacro.simulation.plant.Plant`).
        controller: a torque controller built for the plant's robot (checked).
    """

    def __init__(self, plant: Plant, controller: TorqueController) -> None:
        controller.check_plant(plant.robot)
        self.plant, self.controller = plant, controller
        self.plant_data, self.controller_data = plant.create_data(), controller.create_data()
        self.n = plant.n
        self.size = 2 * plant.n
        # the Jacobian's kind (metadata): the plant's closed form and the controller's own derivative
        self.jacobian_kind = (
            "closed-form"
            if type(controller).calc_diff is not TorqueController.calc_diff
            else ("closed-form plant, controller by differences")
        )
        self.evaluations = 0
        self.budget = math.inf
        self._bound = (controller.calc, self.controller_data, plant.calc, self.plant_data)
        self._plain = plant.calc_plain  # the integrator's stages: plain vectors (explicit.integrate)

    def _count(self, t: float, y: Array) -> None:
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=np.array(y))

    def __call__(self, t: float, x: Array) -> Array:
        """x' [rad/s, m/s; rad/s^2, m/s^2] (2 n,) at ``t`` [s] and ``x`` = [q; q'] (counted)."""
        self._count(t, x)
        calc, cdata, plant_calc, pdata = self._bound
        try:
            return plant_calc(pdata, x, calc(cdata, t, x)).copy()
        except SimulationError as e:
            raise at_time(e, t, x) from None

    def into(self, t: float, x: Array, out: Array) -> None:
        """:meth:`__call__` written into ``out`` (2 n,) for an integrator's plain float64 vectors
        ``x`` and ``out`` (:meth:`~micromacro.simulation.plant.Plant.calc_plain`; counted)."""
        self._count(t, x)
        calc, cdata, _, pdata = self._bound
        try:
            self._plain(pdata, x, calc(cdata, t, x), out)
        except SimulationError as e:
            raise at_time(e, t, x) from None

    def jacobian(self, t: float, x: Array) -> Array:
        """df/dx (2 n, 2 n) = F_x + F_tau dtau/dx: the plant's closed-form derivatives
        (:meth:`~micromacro.simulation.plant.Plant.calc_diff`) and the controller's
        :meth:`~micromacro.control.protocol.TorqueController.calc_diff` (one evaluation, counted)."""
        self._count(t, x)
        x = np.ascontiguousarray(x, dtype=np.float64)
        dtau = self.controller.calc_diff(self.controller_data, t, x)
        tau = self.controller_data.tau
        fx, fu = self.plant.calc_diff(self.plant_data, x, tau)
        return fx + fu @ dtau

    def full_state(self, t: float, y: Array) -> Array:
        """The plant's state [q; q'] (2 n,) of the integrated state ``y`` (itself here)."""
        return np.asarray(y, dtype=np.float64)

    def samples(self, t: Array, y: Array) -> tuple[Array, Array]:
        """The plant's states (N, 2 n) and the actuator torques [N m, N] (N, m) at the times ``t``
        (N,) [s] of the integrated states ``y`` (2 n, N)."""
        x = np.ascontiguousarray(np.asarray(y, dtype=np.float64).T)
        calc, cdata = self.controller.calc, self.controller_data
        tau = np.empty((len(t), self.controller.m))
        for i in range(len(t)):
            tau[i] = calc(cdata, float(t[i]), x[i])
        return x, tau


class PrescribedSystem:
    """The plant with the joints of a :class:`~micromacro.control.prescribed.PrescribedMotion`
    driven along their motions: the integrated state y = [q_f; q_f'] holds the other (free)
    coordinates; the prescribed ones are inserted from their motion at each t, so that the
    realised motion is the prescribed one to rounding."""

    def __init__(self, plant: Plant, controller: PrescribedMotion) -> None:
        controller.check_plant(plant.robot)
        self.plant, self.controller = plant, controller
        self.plant_data, self.controller_data = plant.create_data(), controller.create_data()
        n = self.n = plant.n
        self.fixed = np.array(controller.index, dtype=np.int64)
        self.free = np.array([i for i in range(n) if i not in set(controller.index)], dtype=np.int64)
        self.size = 2 * self.free.size
        self.jacobian_kind = "differences"  # forward differences of the reduced system (jacobian)
        self.evaluations = 0
        self.budget = math.inf
        k = self.fixed.size
        self._q, self._v, self._a = np.zeros(k), np.zeros(k), np.zeros(k)
        self._x = np.zeros(2 * n)
        self._af = np.zeros(self.free.size)
        self._b = np.ascontiguousarray(plant.robot.actuation_matrix, dtype=np.float64)

    def full_state(self, t: float, y: Array) -> Array:
        """[q; q'] (2 n,) of the plant: the free coordinates of ``y``, the prescribed ones from
        their motion at ``t`` [s] (a new array)."""
        x = np.empty(2 * self.n)
        self._fill(t, np.asarray(y, dtype=np.float64), x)
        return x

    def _fill(self, t: float, y: Array, x: Array) -> None:
        n, nf = self.n, self.free.size
        self.controller.evaluate(t, self._q, self._v, self._a)
        x[self.free] = y[:nf]
        x[n + self.free] = y[nf:]
        x[self.fixed] = self._q
        x[n + self.fixed] = self._v

    def _accelerations(self, t: float, y: Array) -> tuple[Array, Array, Array]:
        """(x, M, h) at (t, y), the free accelerations left in ``self._af``."""
        x = self._x
        self._fill(t, y, x)
        m, h = self.plant.terms(self.plant_data, x)
        tau = self.controller.calc(self.controller_data, t, x)
        b_tau = self._b @ tau
        if not partitioned_accelerations(m, h, b_tau, self.free, self.fixed, self._a, self._af):
            raise SimulationError(
                "the free coordinates' mass matrix is not positive definite", time=t, state=np.array(x)
            )
        return x, m, h

    def __call__(self, t: float, y: Array) -> Array:
        """y' = [q_f'; q_f''] at ``t`` [s] (counted)."""
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=np.array(y))
        y = np.ascontiguousarray(y, dtype=np.float64)
        try:
            self._accelerations(t, y)
        except SimulationError as e:
            raise at_time(e, t, self._x) from None
        nf = self.free.size
        out = np.empty(2 * nf)
        out[:nf] = y[nf:]
        out[nf:] = self._af
        if not np.all(np.isfinite(out)):
            raise SimulationError("non-finite accelerations from a finite state", time=t, state=np.array(self._x))
        return out

    def jacobian(self, t: float, y: Array) -> Array:
        """dy'/dy by forward differences (relative step 1e-7 max(1, |y_i|),
        :func:`~micromacro.simulation.loop.forward_jacobian`)."""
        return forward_jacobian(self, t, np.ascontiguousarray(y, dtype=np.float64))

    def samples(self, t: Array, y: Array) -> tuple[Array, Array]:
        """The plant's states (N, 2 n) and the actuator torques [N m, N] (N, m) at the times ``t``
        (N,) [s] of the integrated states ``y`` (size, N)."""
        x = np.array([self.full_state(float(ti), yi) for ti, yi in zip(t, y.T, strict=True)]).reshape(-1, 2 * self.n)
        tau = np.array([self.torques(float(ti), yi) for ti, yi in zip(t, y.T, strict=True)])
        return x, tau.reshape(len(t), self.controller.m)

    def torques(self, t: float, x_or_y: Array) -> Array:
        """The actuator torques [N m, N] (m,) at ``t`` [s] and the integrated state ``y``: the
        prescribed joints' from their rows of eq. (1), (B tau)_p = M_pf q_f'' + M_pp a_p + h_p."""
        y = np.ascontiguousarray(x_or_y, dtype=np.float64)
        _, m, h = self._accelerations(t, y)
        tau = np.array(self.controller_data.tau)
        qdd = np.empty(self.n)
        qdd[self.free] = self._af
        qdd[self.fixed] = self._a
        rows = m[self.fixed] @ qdd + h[self.fixed] - (self._b @ tau)[self.fixed]
        for k, (row, act) in enumerate(zip(self.fixed, self.controller.actuator, strict=True)):
            tau[act] += rows[k] / self._b[row, act]
        return tau
