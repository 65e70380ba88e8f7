"""Integrating the closed loop: the rest state before t = 0, ``simulate`` and the result's diagnostics."""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin
import scipy.integrate
from scipy.integrate import solve_ivp

from .. import __version__
from ..control import law
from ..control.controller import ConstraintController
from ..control.paths import Path
from ..exceptions import (
    BudgetExceeded,
    OutOfReach,
    ParameterError,
    SimulationError,
    StateError,
)
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult, torque_record
from ..results.schema import describe_path, describe_robot
from ..threads import one_blas_thread
from ..validate import is_number
from .equilibrium import augmented_equilibrium, closed_loop_equilibrium
from .loop import Array, ClosedLoop, state_message
from .sensors import Sensors, describe

DEFAULT_METHOD = "Radau"
JACOBIANS = ("structured", "differences")  # ClosedLoop.structured_jacobian, ClosedLoop.jacobian
IMPLICIT = ("Radau", "BDF", "LSODA", "scipy-Radau")
METHODS = (
    "Radau",
    "BDF",
    "LSODA",
    "RK45",
    "RK23",
    "DOP853",
    "scipy-Radau",
)  # "Radau": the compiled Radau IIA; the others scipy's solve_ivp methods


def solver(method: str) -> str | type:
    """What ``solve_ivp`` gets for ``method``: "Radau" is :class:`~micromacro.simulation.radau.CompiledRadau`
    (scipy's Radau IIA algorithm with its own work compiled, the same steps and results to
    rounding), "scipy-Radau" scipy's own (the reference, and the fallback when the compiled one
    cannot be imported), any other a scipy method by name."""
    if method == "Radau":
        try:
            from .radau import CompiledRadau
        except ImportError:  # pragma: no cover - the compiled solver ships with the package
            return "Radau"
        return CompiledRadau
    return "Radau" if method == "scipy-Radau" else method


MAX_SAMPLES = 10_000_000  # output samples of one run (several hundred bytes of result arrays each: GB at the limit)
PRESETTLE = 30.0  # [s] settling before t = 0 when the rest state's solve needs a better start


def _number(value: object, name: str, unit: str) -> float:
    if is_number(value) and math.isfinite(value):  # type: ignore[arg-type]
        return float(value)  # type: ignore[arg-type]
    raise ParameterError(f"{name} must be a finite number {unit}, got {value!r}", name=name, value=value)


def _tolerance(value: object, name: str) -> None:
    if not (is_number(value) and value > 0):  # type: ignore[operator]
        raise ParameterError(f"{name} must be a number > 0, got {value!r}", name=name, value=value)
    if not math.isfinite(value):  # type: ignore[arg-type]
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}", name=name, value=value)


def check_state(x: object, plant: FlexibleRobot, name: str = "x0", extra: int = 0) -> Array:
    """``x`` = [q; q'] (and ``extra`` controller states after them: z, theta_hat) as a float
    array of shape (2 n + extra,) with every value finite.

    Raises:
        StateError: one line naming the shape expected, or the coordinates (and rates) that
            are not finite.
    """
    n = plant.nq
    what = "[q; q']" if not extra else f"[q; q'; {extra} controller states]"
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise StateError(
            f"{name} must be an array of {2 * n + extra} numbers {what}, got {x!r:.60}", name=name
        ) from None
    if a.shape != (2 * n + extra,):
        raise StateError(f"{name} must have shape ({2 * n + extra},) = {what}, got {a.shape}", name=name, value=a)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        names = plant.coordinate_names
        shown = ", ".join(
            f"{names[i]}={a[i]}" if i < n else f"{names[i - n]}'={a[i]}" if i < 2 * n else f"state {i}={a[i]}"
            for i in bad[:8]
        )
        more = f" and {bad.size - 8} more" if bad.size > 8 else ""
        raise StateError(
            f"{name} is not finite at {shown}{more}; every coordinate [rad, m] and rate [rad/s, m/s] must be finite",
            name=name,
            value=a,
        )
    return a


def initial_state(plant: FlexibleRobot, controller: ConstraintController, loop: ClosedLoop | None = None) -> Array:
    """Rest at the start point under the controller ("rest before t = 0", eq. 20): the closed
    loop's static equilibrium at t = 0 (:func:`closed_loop_equilibrium`), so that the motion
    starts from where the actual robot rests, not from a state the controller would first pull
    in. Without gravity that rest state is on the path (G = 0 at constant q: docs/method.md,
    "Without gravity the rest state is on the path").

    When the nonlinear solve does not converge from its first guess (joints on the reference,
    links at the plant's own sag), the loop is first let settle from that guess with the path
    held at its start (``PRESETTLE`` seconds before t = 0) and the solve restarted from there.

    With integral action or adaptation the state is [q; q'; z; theta_hat] and the rest state has
    zero path error (:func:`~micromacro.simulation.equilibrium.augmented_equilibrium`). ``loop``:
    the closed loop of this plant and controller for the first solve (default: a new one)."""
    if controller.config.augmented:
        q, extra, _ = augmented_equilibrium(plant, controller, t=0.0)
        return np.concatenate([q, np.zeros(plant.nq), extra])
    try:
        q, _ = closed_loop_equilibrium(plant, controller, t=0.0, loop=loop)
    except OutOfReach:
        raise
    except SimulationError:
        guess = np.zeros(plant.nq)  # the reference's joints, the plant's links straight (M1)
        guess[: plant.n_rigid] = controller.reference.configuration(0.0)[: plant.n_rigid]
        if plant.coordinate_names == controller.nominal.coordinate_names:
            guess = controller.reference.configuration(0.0)
        if plant.gravity_enabled and plant.n_elastic:
            guess = plant.static_equilibrium(guess)
        x = np.concatenate([guess, np.zeros(plant.nq)])
        settled = simulate(plant, controller, t0=-PRESETTLE, t_final=0.0, x0=x, output_dt=1.0, sampled=False)
        q, _ = closed_loop_equilibrium(plant, controller, q_guess=settled.q[-1], t=0.0)
    return np.concatenate([q, np.zeros(plant.nq)])


def poles_of(loop: ClosedLoop, t: float, x: Array, *, central: bool = True) -> Array:
    """Eigenvalues [1/s] of the loop linearised at (t [s], x), shape (2 n,), sorted by real
    part (fastest first): of :meth:`ClosedLoop.central_jacobian` (default) or of the
    integrator's forward-difference :meth:`ClosedLoop.jacobian`."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    jac = loop.central_jacobian(t, x) if central else loop.jacobian(t, x)
    w = np.linalg.eigvals(jac)
    return w[np.lexsort((w.imag, w.real))]


def closed_loop_poles(
    plant: FlexibleRobot,
    controller: ConstraintController,
    x0: Array | None = None,
    t: float = 0.0,
    *,
    central: bool = True,
) -> Array:
    """The closed loop's poles [1/s] at rest before the motion: the eigenvalues of df/dx of
    x' = f(t, x) at (t, x0), sorted by real part (the fastest, most negative, first), shape (2 n,).

    The fastest pole is the macro PD acting through the rigid model's inertia on joints whose
    own inertia in the flexible plant is small (docs/method.md); a rotor inertia on the macro
    joints (``armature``) slows it.

    Args:
        plant: the actual robot.
        controller: the controller, built on the nominal robot.
        x0: the state [q; q'] to linearise at, shape (2 n,) (default :func:`initial_state`, the
            rest state at t = 0).
        t: the time [s] of the linearisation (the path is at rest at t = 0).
        central: central differences (default) or the integrator's forward differences.
    """
    t = _number(t, "t", "[s]")
    extra = _extra_size(controller)
    x = initial_state(plant, controller) if x0 is None else check_state(x0, plant, extra=extra)
    return poles_of(ClosedLoop(plant, controller, controller.path), t, x, central=central)


def pole_summary(poles: Array) -> dict[str, float | int]:
    """The run's diagnostics of its poles [1/s]: the fastest pole's real part (the most
    negative), the slowest's (the largest) and how many have a positive real part (above a
    rounding tolerance of 1e-9 times the fastest pole's magnitude)."""
    re = np.real(poles)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(poles)))) if poles.size else 0.0
    return {
        "fastest_real_1_per_s": float(re.min()) if re.size else math.nan,
        "slowest_real_1_per_s": float(re.max()) if re.size else math.nan,
        "positive_real_count": int(np.count_nonzero(re > tol)),
    }


@one_blas_thread
def simulate(
    plant: FlexibleRobot,
    controller: ConstraintController,
    path: Path | None = None,
    t_final: float | None = None,
    *,
    x0: Array | None = None,
    t0: float = 0.0,
    method: str = DEFAULT_METHOD,
    rtol: float = 1e-6,
    atol: float | tuple[float, float] = (1e-9, 1e-7),
    output_dt: float = 0.01,
    max_evaluations: int | None = None,
    min_step: float = 1e-12,
    sampled: bool = True,
    jacobian: str = "structured",
) -> SimulationResult:
    """Integrate the closed loop from ``t0`` to ``t_final`` [s].

    Args:
        plant: the actual robot.
        controller: the controller, built on the nominal robot.
        path: the desired path (default: the controller's).
        t_final: end time [s] (default: the path's motion time + 10 s).
        x0: initial state [q; q'], shape (2 n,) (default :func:`initial_state`).
        method: "Radau" (default: :class:`~micromacro.simulation.radau.CompiledRadau`, scipy's
            Radau IIA with its own work compiled), "scipy-Radau" (scipy's, the reference), or
            another ``solve_ivp`` method (BDF, LSODA, RK45, RK23, DOP853).
        rtol, atol: integrator tolerances; ``atol`` is one value or (positions [rad, m],
            rates [rad/s, m/s]). The rates' tolerance must stay well below the rest tolerance of
            :func:`micromacro.studies.compensation.run_to_rest` (1e-6): the integrated rates of the
            settled arm hover at a few times their atol (measured: ~5e-5 with 1e-5 and ~8e-6
            with 1e-6 on fig5a / fig6a variants, long after the true motion has decayed).
        output_dt: spacing [s] of the output samples.
        max_evaluations: budget of right-hand-side evaluations (default 5000 per simulated
            second + 20000); exceeding it raises :class:`SimulationError`.
        min_step: a step below this [s] counts as a stalled integration.
        sampled: with the controller's ``rate_hz`` set, integrate the sampled-data loop
            (:func:`integrate_sampled`); ``False``: the continuous law all the same (the rest
            state's settling before t = 0).
        jacobian: the implicit methods' Jacobian of the continuous loop: ``"structured"``
            (:meth:`ClosedLoop.structured_jacobian`: the law and eq. (1) differentiated in closed
            form from Pinocchio's RNEA derivatives, exact up to rounding, about two evaluations'
            cost) or ``"differences"`` (:meth:`ClosedLoop.jacobian`: forward differences of whole
            evaluations, 2 n + 1 of them, first-order accurate); the integration's results agree
            to the integrator's tolerance.

    Raises:
        ParameterError: t_final not after t0, more than :data:`MAX_SAMPLES` output samples, an
            unknown method or a tolerance not > 0 (before any work).
        StateError: ``x0`` of the wrong shape or not finite (names the coordinates).
        SimulationError: failed, diverged, stalled or over budget (says when and in which state).
        OutOfReach: the micro arm left its reach or neared singularity.
        SingularPartition: Mtilde became singular (the micro arm cannot move the end-effector).
    """
    path = path or controller.path
    t0 = _number(t0, "t0", "[s]")
    t_final = float(path.motion_time + 10.0 if t_final is None else _number(t_final, "t_final", "[s]"))
    if not t_final > t0:
        raise ParameterError(f"t_final must be > t0 = {t0:g} s, got {t_final:g} s", name="t_final", value=t_final)
    output_dt = _number(output_dt, "output_dt", "[s]")
    if not output_dt > 0:
        raise ParameterError(f"output_dt must be > 0 [s], got {output_dt:g}", name="output_dt", value=output_dt)
    duration = t_final - t0
    samples = round(duration / output_dt) + 1
    if samples > MAX_SAMPLES:
        raise ParameterError(
            f"t_final = {t_final:g} s from t0 = {t0:g} s at output_dt = {output_dt:g} s is {samples:.3g} output "
            "samples, "
            f"more than the limit of {MAX_SAMPLES:.0e}: shorten t_final or raise output_dt "
            f"(>= {duration / (MAX_SAMPLES - 1):.3g} s)",
            name="t_final",
            value=t_final,
        )
    if method not in METHODS:
        raise ParameterError(
            f"method must be one of {', '.join(METHODS)} (Radau: the compiled Radau IIA; the others scipy's "
            f"solve_ivp), got {method!r}",
            name="method",
            value=method,
        )
    if jacobian not in JACOBIANS:
        raise ParameterError(
            f"jacobian must be one of {', '.join(JACOBIANS)}, got {jacobian!r}", name="jacobian", value=jacobian
        )
    _tolerance(rtol, "rtol")
    for value in atol if isinstance(atol, tuple) else (atol,):
        _tolerance(value, "atol")
    if x0 is not None:
        x0 = check_state(x0, plant, extra=_extra_size(controller))
    if path is not controller.path:
        controller = ConstraintController(controller.nominal, path, controller.config)
    rate = controller.config.rate_hz if sampled else None
    if rate is not None and controller.config.delay_s > path.motion_time:
        raise ParameterError(
            f"controller setting delay_s = {controller.config.delay_s:g} s is longer than the motion "
            f"({path.motion_time:g} s)",
            name="delay_s",
            value=controller.config.delay_s,
        )
    loop = ClosedLoop(plant, controller, path)
    rest = x0 is None  # x0 is the rest state at t = 0
    if x0 is None:
        x0 = initial_state(plant, controller, loop=None if loop.size != 2 * loop.n else loop)
        loop.evaluations = 0  # the integration's own from here (the rest solve may have counted some)
    per_sample = 0.0 if rate is None else 60.0 * rate  # [1/s] a hold interval's own solver start and steps
    loop.budget = max_evaluations if max_evaluations is not None else (5000 + per_sample) * duration + 20000
    atol_vec = (
        np.concatenate([np.full(plant.nq, atol[0]), np.full(plant.nq, atol[1])]) if isinstance(atol, tuple) else atol
    )
    if loop.size != 2 * plant.nq and isinstance(atol, tuple):  # z [m s], theta_hat [kg, kg m]: positions' atol
        atol_vec = np.concatenate([atol_vec, np.full(loop.size - 2 * plant.nq, atol[0])])
    t_eval = np.linspace(t0, t_final, round(duration / output_dt) + 1)
    wall = time.perf_counter()
    held: tuple[Array, Array] | None = None
    try:
        if rate is not None:
            delay = controller.config.delay_split
            # before the first computed torque is due: the law's torque at the rest state at t = 0
            tau_rest = loop_torques(loop, 0.0, x0 if rest or delay == (0, 0.0) else initial_state(plant, controller))
            sensor_cfg = controller.config.sensors
            sensors = None if sensor_cfg is None or sensor_cfg.ideal else Sensors(sensor_cfg, plant, controller, rate)
            sol, held = integrate_sampled(
                loop, x0, t_eval, rate, delay, tau_rest, method=method, rtol=rtol, atol=atol_vec, sensors=sensors
            )
        else:
            kind = solver(method)
            jac = {"jac": loop.structured_jacobian if jacobian == "structured" else loop.jacobian}
            if not isinstance(kind, str) and hasattr(kind, "integrate"):  # the compiled Radau: its own driver
                ode = kind(loop, t0, x0, t_final, rtol=rtol, atol=atol_vec, first_step=1e-4, **jac)
                sol = ode.integrate(t_eval)  # solve_ivp's result with t_eval, to the bit
            else:
                sol = solve_ivp(
                    loop,
                    (t0, t_final),
                    x0,
                    method=kind,
                    t_eval=t_eval,
                    rtol=rtol,
                    atol=atol_vec,
                    first_step=1e-4,  # scipy's first-step probe of the explicit methods leaves the reach
                    **(jac if method in IMPLICIT else {}),
                )
    except BudgetExceeded as stop:
        what = (
            f"the integration exceeded its budget of {loop.budget:.0f} right-hand-side evaluations with {method} "
            "(a stall, or a non-stiff method on this stiff loop: use BDF or Radau)"
        )
        raise SimulationError(
            state_message(what, stop.time, stop.state, plant), time=stop.time, state=stop.state
        ) from None
    wall = time.perf_counter() - wall
    if sol.status != 0:
        tl = float(sol.t[-1]) if sol.t.size else t0
        xl = sol.y[:, -1] if sol.y.size else x0
        raise SimulationError(state_message(f"{method} failed ({sol.message})", tl, xl, plant), time=tl, state=xl)
    result = _collect(loop, sol.t, sol.y.T, held)
    result.metadata.update(
        {
            "control_rate_hz": rate,
            "delay_s": None if rate is None else controller.config.delay_s,
            # the measurement model of a sampled run (None: ideal sensors); absent when continuous
            **({} if rate is None else {"sensors": describe(controller.config.sensors)}),
            "integrator": {
                "method": method,
                "rtol": rtol,
                "atol": list(atol) if isinstance(atol, tuple) else atol,
                "nfev": int(sol.nfev),
                "njev": int(sol.njev),
                "nlu": int(sol.nlu),
                "rhs_evaluations": loop.evaluations,
                "jacobian": jacobian if method in IMPLICIT else None,
            },
            "wall_s": wall,
            "t_final": t_final,
            "torque": torque_record(
                result.t,
                controller.actuator_torques_series(result.U, result.C),
                controller.torque_limits,
                output_dt,
                path.motion_time,
                controller.nominal.actuator_names,
            ),
        }
    )
    # the loop linearised at the run's start (the rest state before the motion by default); after
    # the integration's own statistics, so that rhs_evaluations counts the integration only
    result.metadata["closed_loop_poles"] = {"t_s": t0, **pole_summary(poles_of(loop, t0, x0))}
    return result


def _extra_size(controller: ConstraintController) -> int:
    """How many controller states follow [q; q'] in the loop's state: z (p) with integral action,
    theta_hat with adaptation."""
    cfg = controller.config
    if not cfg.augmented:
        return 0
    nz = controller.p if cfg.integral_gain is not None else 0
    if cfg.adaptive_parameters is None:
        return nz
    return nz + ("payload_mass" in cfg.adaptive_parameters) + 3 * ("payload_com" in cfg.adaptive_parameters)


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
        self.status, self.message = 0, "sampled-data integration reached the end"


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
) -> tuple[_Sampled, tuple[Array, Array]]:
    """The sampled-data loop: tau_k = [U; C] computed by the loop's law at t_k = t0 + k / rate_hz
    [s] from the state measured there, applied from t_k + D to t_{k+1} + D with the delay
    D = d / rate_hz + f [s] (``delay`` = d or (d, f), 0 <= f < 1 / rate_hz; zero-order hold):
    the hold interval [t_k, t_{k+1}) holds tau_{k-d-1} on [t_k, t_k + f) and tau_{k-d} on
    [t_k + f, t_{k+1}), each piece one solve_ivp of the plant alone (:meth:`ClosedLoop.plant_rhs`)
    started from the previous piece's last step size. Before the first computed torque is due,
    ``tau_rest`` [N m] (m,). ``sensors``: the measurement model (:mod:`.sensors`; ``None``: the
    true state, through the loop's kernel).

    Returns:
        (solution with t = t_eval and y (2 n, N), (U, C) applied at t_eval [N m]).
    """
    d, frac = (delay, 0.0) if isinstance(delay, int) else delay
    t0, t_final = float(t_eval[0]), float(t_eval[-1])
    period = 1.0 / rate_hz
    intervals = max(1, math.ceil((t_final - t0) * rate_hz - 1e-9))
    n_out = len(t_eval)
    y = np.empty((x0.size, n_out))
    tau_out = np.empty((n_out, tau_rest.size))
    queue = [np.array(tau_rest, dtype=np.float64)] * (d + 1)  # tau_{k-d-1} ... tau_{k-1}
    x = np.array(x0, dtype=np.float64)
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
    return _Sampled(np.array(t_eval), y, state.nfev, state.njev, state.nlu), loop.controller.split_torques(tau_out)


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


def _collect(loop: ClosedLoop, t: Array, x: Array, held: tuple[Array, Array] | None = None) -> SimulationResult:
    """The torques and diagnostics at the output times: one loop evaluation per sample (U, C,
    delta, delta', Mtilde as the integration saw them; ``held``: the sampled loop's (U, C) as
    applied at t) and the frames' world positions."""
    plant, ctrl, n = loop.plant, loop.controller, loop.n
    x = np.ascontiguousarray(x, dtype=float)
    N, p = len(t), ctrl.p
    out = {k: np.zeros((N, 3)) for k in ("ee", "desired", "macro_tip", "macro_tip_rigid", "reference_macro_tip")}
    U = np.zeros((N, len(ctrl.u_idx)))
    C = np.zeros((N, p))
    delta = np.zeros((N, p))
    ddelta = np.zeros((N, p))
    reach = np.zeros(N)
    tip = ctrl.macro_tip_frame
    fid_ee, fid_tip = plant.end_effector_frame_id, plant.frame_id(tip)
    plant_data = plant.model.createData()
    rigid_data = plant.model.createData()  # the plant with its links held straight
    rigid_nominal = ctrl.macro_law.rigid
    ref_data, fid_ref = rigid_nominal.model.createData(), rigid_nominal.frame_id(tip)
    straight = np.ones(n)
    straight[plant.n_rigid :] = 0.0
    nn = ctrl.nominal.nq
    mtilde = np.empty((N, nn, nn))
    ax = np.asarray(ctrl.ax, dtype=np.int64)
    q_ref = ctrl.reference.joint_angles(t)
    # the segment-joint configurations of every sample at once: P q, P (q with the links straight), P_r q_ref
    q_full = np.ascontiguousarray(x[:, :n] @ plant.projection.T)
    q_straight = np.ascontiguousarray((x[:, :n] * straight) @ plant.projection.T)
    q_reference = np.ascontiguousarray(np.asarray(q_ref, dtype=float) @ rigid_nominal.projection.T)
    mp, mr = plant.model, rigid_nominal.model
    fk, place = pin.forwardKinematics, pin.updateFramePlacement
    evaluate, tips = loop.evaluate, np.empty((N, 3))
    ee, macro_tip, desired = out["ee"], out["macro_tip"], out["desired"]
    tip_rigid, tip_ref = out["macro_tip_rigid"], out["reference_macro_tip"]
    frame = getattr(loop.engine, "plant_frame_position", None)  # the evaluation's own placements
    # the loop's diagnostics as read-only views of its buffer: each evaluation rewrites them in place
    u_v, c_v, d_v, dd_v, mt_v, des_v = loop.U, loop.C, loop.delta, loop.ddelta, loop.mtilde, loop.desired
    for i in range(N):
        evaluate(float(t[i]), x[i], diagnose=False)
        U[i], C[i], delta[i], ddelta[i], mtilde[i], desired[i] = u_v, c_v, d_v, dd_v, mt_v, des_v
        tips[i] = loop.macro_tip
        if frame is not None:
            ee[i] = frame(fid_ee)
            macro_tip[i] = frame(fid_tip)
        else:
            fk(mp, plant_data, q_full[i])
            ee[i] = place(mp, plant_data, fid_ee).translation
            macro_tip[i] = place(mp, plant_data, fid_tip).translation
    for i in range(N):  # the plant's macro tip with its links held straight
        fk(mp, rigid_data, q_straight[i])
        tip_rigid[i] = place(mp, rigid_data, fid_tip).translation
    for i in range(N):  # the reference's, on the rigid nominal model
        fk(mr, ref_data, q_reference[i])
        tip_ref[i] = place(mr, ref_data, fid_ref).translation
    law.reach_distances(desired, tips, ax, reach)  # as the loop's test
    reach /= ctrl.micro_reach
    if held is not None:
        U, C = held
    s = np.linalg.svd(mtilde, compute_uv=False)  # (N, n), descending
    smin, cond = s[:, -1], s[:, 0] / np.maximum(s[:, -1], 1e-300)
    meta = {
        "micromacro_version": __version__,
        "coordinates": plant.coordinate_names,
        "plant": describe_robot(plant),
        "nominal": describe_robot(ctrl.nominal),
        "controller": ctrl.config.to_dict(),
        "path": describe_path(loop.path),
        "macro_tip_frame": tip,
        "end_effector_frame": plant.end_effector_frame,
    }
    if loop.size != 2 * n:  # the controller's states: z [m s], theta_hat (docs/method.md)
        meta["controller_states"] = _controller_states(loop, t, x)
    return SimulationResult(
        t=t,
        q=x[:, :n],
        v=x[:, n : 2 * n],
        U=U,
        C=C,
        delta=delta,
        ddelta=ddelta,
        mtilde_sigma_min=smin,
        mtilde_cond=cond,
        reach_fraction=reach,
        metadata=meta,
        **out,
    )


def _controller_states(loop: ClosedLoop, t: Array, x: Array) -> dict[str, object]:
    """The augmented loop's states at the output times, for the result's metadata: their names,
    values (N, k) and, with adaptation, the estimated payload mass [kg] over time and at the end."""
    n2 = 2 * loop.n
    values = x[:, n2:]
    out: dict[str, object] = {"names": loop.extra_names(), "values": values.tolist()}
    est = loop.estimate
    if est is not None:
        theta = values[:, loop.n_integral :]
        mass = est.payload_mass(theta)
        out["payload_mass_kg"] = mass.tolist()
        out["payload_mass_nominal_kg"] = float(est.pi_nominal[0])
        out["payload_mass_final_kg"] = float(mass[-1]) if mass.size else math.nan
        out["estimate_final"] = dict(zip(est.names, theta[-1].tolist(), strict=True)) if len(theta) else {}
    return out
