"""The sampled-data loop: the law at the samples, the plant alone under the held torques between them
(zero-order hold, delays), each hold one integration of eq. (1) (:meth:`ClosedLoop.plant_rhs`)."""

from __future__ import annotations

import math

import numpy as np
import scipy.integrate

from ..control.config import delay_split
from ..exceptions import ParameterError, SimulationError
from .holds import CarriedHolds, LoopSide, PlantSide, choose_hold_method
from .loop import Array, ClosedLoop, state_message
from .methods import IMPLICIT, solver
from .sensors import Sensors


def loop_torques(loop: ClosedLoop, t: float, x: Array) -> Array:
    """tau = [U; C] [N m] (m,) in actuator order that the loop's law computes at (t [s], x), as
    applied (after the torque limits): one evaluation of the closed loop without its reach test
    (a sampling too slow for the loop swings the arm off the path before its rates grow: the
    run is then reported as diverged, not as a path out of reach)."""
    loop.evaluate(t, x, diagnose=False)
    return loop.applied_torques()


class _HeldJacobian:
    """The plant's Jacobian at a held torque for one hold interval's solve_ivp: its first call
    (the solver's start) returns the previous interval's last Jacobian when there is one,
    every later call (Newton's failures) a fresh one (:meth:`ClosedLoop.plant_structured_jacobian`)."""

    def __init__(self, loop: ClosedLoop, tau: Array, previous: Array | None) -> None:
        self.loop, self.tau, self.last = loop, tau, previous
        self.calls = 0

    def __call__(self, t: float, x: Array) -> Array:
        self.calls += 1
        if self.calls > 1 or self.last is None:
            self.last = self.loop.plant_structured_jacobian(t, np.ascontiguousarray(x, dtype=np.float64), self.tau)
        return self.last


class _Sampled:
    """What :func:`integrate_sampled` returns in place of solve_ivp's result (t, y, status, ...)."""

    def __init__(self, t: Array, y: Array, nfev: int, njev: int, nlu: int) -> None:
        self.t, self.y, self.nfev, self.njev, self.nlu = t, y, nfev, njev, nlu
        self.holds: dict[str, object] = {}  # the scheme between the samples, for the metadata
        self.status, self.message = 0, "sampled-data integration reached the end"


HOLDS = ("carried", "restart")  # the schemes between samples: one integrator state, or one solve_ivp per hold


def integrate_sampled(
    loop: ClosedLoop,
    x0: Array,
    t_eval: Array,
    rate_hz: float,
    delay: int | tuple[int, float],
    tau_rest: Array,
    *,
    method: str,
    rtol: float,
    atol: float | Array,
    sensors: Sensors | None = None,
    holds: str = "carried",
    hold_method: str | None = None,
) -> tuple[_Sampled, tuple[Array, Array]]:
    """The sampled-data loop: tau_k = [U; C] computed by the loop's law at t_k = t0 + k / rate_hz
    [s] from the state measured there, applied from t_k + D to t_{k+1} + D with the delay
    D = d / rate_hz + f [s] (``delay`` = d or (d, f), 0 <= f < 1 / rate_hz; zero-order hold):
    the hold interval [t_k, t_{k+1}) holds tau_{k-d-1} on [t_k, t_k + f) and tau_{k-d} on
    [t_k + f, t_{k+1}). Before the first computed torque is due, ``tau_rest`` [N m] (m,).
    ``sensors``: the measurement model (:mod:`.sensors`; ``None``: the true state, through the
    loop's kernel).

    ``holds``: "carried" (default): the plant between the samples on one integrator state for the
    whole run (:class:`~micromacro.simulation.holds.CarriedHolds`; ``hold_method`` "RK23",
    "DOP853" or "Radau", default chosen from the plant's eigenvalues at the start,
    :func:`~micromacro.simulation.holds.choose_hold_method`); "restart": each piece of constant
    torque one solve_ivp of ``method`` started from the previous piece's last step size (the
    reference scheme, :class:`_HoldState`).

    Returns:
        (solution with t = t_eval and y (2 n, N), (U, C) applied at t_eval [N m]).
    """
    if holds not in HOLDS:
        raise ParameterError(f"holds must be one of {', '.join(HOLDS)}, got {holds!r}", name="holds", value=holds)
    d, frac = (delay, 0.0) if isinstance(delay, int) else delay
    t0, t_final = float(t_eval[0]), float(t_eval[-1])
    period = 1.0 / rate_hz
    intervals = max(1, math.ceil((t_final - t0) * rate_hz - 1e-9))
    queue = [np.array(tau_rest, dtype=np.float64)] * (d + 1)  # tau_{k-d-1} ... tau_{k-1}
    x = np.array(x0, dtype=np.float64)
    atol_vec = np.ascontiguousarray(np.broadcast_to(np.asarray(atol, dtype=np.float64), x.shape))
    if holds == "carried":
        if hold_method is None:
            eig = np.linalg.eigvals(loop.plant_structured_jacobian(t0, x, queue[-1]))
            hold_method = choose_hold_method(period, eig)
        carried = CarriedHolds(
            LoopSide(loop), x, t_eval, method=hold_method, rtol=rtol, atol=atol_vec, first_step=min(1e-4, period)
        )
        sol = _carried(carried, sensors, queue, t0, t_final, period, intervals, frac)
        sol.nfev = loop.evaluations
        return sol, loop.controller.split_torques(carried.tau_out)
    y = np.empty((x0.size, len(t_eval)))
    tau_out = np.empty((len(t_eval), tau_rest.size))
    state = _HoldState(loop, method, rtol, atol, min(1e-4, period), y, tau_out, t_eval)
    state.tol = 1e-9 * period
    for k in range(intervals):
        tk = t0 + k * period
        tk1 = t_final if k == intervals - 1 else min(t0 + (k + 1) * period, t_final)
        # the law at the sample, from the measured state
        queue.append(loop_torques(loop, tk, x) if sensors is None else sensors.torques(k, tk, x))
        if frac > 0.0 and tk + frac < tk1:
            x = state.hold(tk, tk + frac, x, queue[0], closed_end=False)
            tk = tk + frac
        x = state.hold(tk, tk1, x, queue[1], closed_end=k == intervals - 1)
        queue.pop(0)
    sol = _Sampled(np.array(t_eval), y, state.nfev, state.njev, state.nlu)
    sol.holds = {"scheme": "restart", "method": method}
    return sol, loop.controller.split_torques(tau_out)


def integrate_sampled_plant(
    side: PlantSide,
    x0: Array,
    t_eval: Array,
    rate_hz: float,
    delay_s: float,
    *,
    rtol: float,
    atol: Array,
    hold_method: str | None = None,
) -> tuple[_Sampled, Array]:
    """A controller of the protocol at ``rate_hz`` [Hz] on the plant (``side``: both): tau_k =
    calc(t_k, x(t_k)) at t_k = t0 + k / rate_hz [s], applied from t_k + ``delay_s`` [s] and held
    (zero-order hold; before the first is due, the controller's torque at the start), the holds
    on one carried integrator state (:class:`~micromacro.simulation.holds.CarriedHolds`).

    Returns:
        (solution with t = t_eval and y (2 n, N), the applied torques at t_eval (N, m) [N m, N]).
    """
    d, frac = delay_split(rate_hz, delay_s)
    t0, t_final = float(t_eval[0]), float(t_eval[-1])
    period = 1.0 / rate_hz
    intervals = max(1, math.ceil((t_final - t0) * rate_hz - 1e-9))
    x = np.array(x0, dtype=np.float64)
    tau_start = side.law(t0, x)[0]
    if hold_method is None:
        hold_method = choose_hold_method(period, np.linalg.eigvals(side.plant_jacobian(t0, x, tau_start)))
    queue = [tau_start] * (d + 1)
    c = CarriedHolds(side, x, t_eval, method=hold_method, rtol=rtol, atol=atol, first_step=min(1e-4, period))
    sol = _carried(c, None, queue, t0, t_final, period, intervals, frac)
    sol.nfev = side.evaluations
    return sol, c.tau_out


def _carried(
    c: CarriedHolds,
    sensors: Sensors | None,
    queue: list[Array],
    t0: float,
    t_final: float,
    period: float,
    intervals: int,
    frac: float,
) -> _Sampled:
    """:func:`integrate_sampled`'s "carried" scheme: the law at each sample (with ideal sensors
    evaluated as the last stage of the hold before it), the pieces of constant torque on one
    integrator state."""
    if sensors is None:
        tau_k, f = c.law(t0, c.x)
        c.start(t0, tau_k, f)
    else:
        tau_k = sensors.torques(0, t0, c.x)
        c.start(t0, tau_k, None)
    for k in range(intervals):
        tk = t0 + k * period
        last = k == intervals - 1
        tk1 = t_final if last else min(t0 + (k + 1) * period, t_final)
        queue.append(tau_k)
        if frac > 0.0 and tk + frac < tk1:
            c.switch(queue[0])
            c.hold(tk + frac, closed_end=False)
        c.switch(queue[1])
        queue.pop(0)
        fast = sensors is None and not last
        at_end = c.hold(tk1, closed_end=last, law_at_end=tk1 if fast else None)
        if not last:
            if at_end is not None:
                tau_k = at_end[0]
            else:
                tau_k = sensors.torques(k + 1, tk1, c.x) if sensors is not None else c.law(tk1, c.x)[0]
    sol = _Sampled(np.array(c.t_eval), c.y, 0, c.njev, c.nlu)
    sol.holds = {
        "scheme": "carried",
        "method": c.method,
        "steps": c.steps,
        "rejected_steps": c.rejected,
        "law_evaluations": c.laws,
        **({"switched": [{"t_s": t, "to": to} for t, to in c.switches]} if c.switches else {}),
    }
    return sol


class _HoldState:
    """The sampled loop's integration between samples: one solve_ivp per piece of constant torque,
    writing the output samples (state and applied torque) that fall in it."""

    def __init__(
        self,
        loop: ClosedLoop,
        method: str,
        rtol: float,
        atol: float | Array,
        step: float,
        y: Array,
        tau_out: Array,
        t_eval: Array,
    ) -> None:
        self.loop, self.method, self.rtol, self.atol, self.step = loop, method, rtol, atol, step
        self.y, self.tau_out, self.t_eval = y, tau_out, t_eval
        self.jac_last: Array | None = None
        self.nfev = self.njev = self.nlu = 0
        self.i = 0  # the next output index to write
        self.tol = 1e-9 * step  # [s] an output time this close below a piece's end belongs to the next

    def hold(self, ta: float, tb: float, x: Array, tau: Array, *, closed_end: bool) -> Array:
        """Integrate from ``ta`` to ``tb`` [s] under ``tau`` [N m] from ``x``; fill the outputs in
        [ta, tb) ([ta, tb] when ``closed_end``, the run's last piece); return x(tb)."""
        loop, method, t_eval, y = self.loop, self.method, self.t_eval, self.y
        n_out = len(t_eval)
        last = self.i
        while last < n_out and (t_eval[last] < tb - self.tol or closed_end):
            last += 1
        jac = _HeldJacobian(loop, tau, self.jac_last) if method in IMPLICIT else None
        kind = solver(method)
        solver_class = getattr(scipy.integrate, kind) if isinstance(kind, str) else kind
        ode = solver_class(
            lambda t, xi, tau=tau: loop.plant_rhs(t, xi, tau),
            ta,
            x,
            tb,
            rtol=self.rtol,
            atol=self.atol,
            first_step=min(self.step, tb - ta),
            **({"jac": jac} if jac is not None else {}),
        )
        i = self.i
        while i < last and t_eval[i] <= ta:  # at the piece's start itself: the state there
            y[:, i] = x
            i += 1
        while ode.status == "running":
            message = ode.step()
            if ode.status == "failed":
                raise SimulationError(
                    state_message(f"{method} failed ({message}) holding from {ta:g} s", ode.t, ode.y, loop.plant),
                    time=float(ode.t),
                    state=np.array(ode.y),
                )
            if i < last and t_eval[i] <= ode.t:
                dense = ode.dense_output()
                while i < last and t_eval[i] <= ode.t:
                    y[:, i] = dense(t_eval[i])
                    i += 1
        if i < last:  # rounding at the piece's end: the state at its end
            y[:, i:last] = ode.y[:, None]
        self.tau_out[self.i : last] = tau
        self.nfev, self.njev, self.nlu = self.nfev + ode.nfev, self.njev + ode.njev, self.nlu + ode.nlu
        if jac is not None:
            self.jac_last = jac.last
        self.step = float(getattr(ode, "h_abs", None) or ode.step_size or self.step)  # its next step
        self.i = last
        return np.array(ode.y, dtype=np.float64)
