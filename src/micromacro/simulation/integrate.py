"""``simulate``: the plant under a controller, integrated (compose, integrate, collect).

The paper's :class:`~micromacro.control.controller.ConstraintController` runs as its compiled closed
loop (:class:`~micromacro.simulation.loop.ClosedLoop`; the rest state before t = 0, the sampled-data
loop of :mod:`.sampled`, the result of :mod:`.collect`); any other controller of the protocol
(:mod:`micromacro.control.protocol`) runs on the compiled plant (:mod:`.plant`) composed with it
(:mod:`.system`, :mod:`.open_run`). The methods and ``"auto"``: :mod:`.methods`."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import TypedDict

import numpy as np
from scipy.integrate import solve_ivp

from ..control.controller import ConstraintController
from ..control.protocol import TorqueController
from ..control.zero import ZeroTorque
from ..exceptions import (
    BudgetExceeded,
    ControlError,
    OutOfReach,
    ParameterError,
    SimulationError,
)
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult, torque_record
from ..threads import one_blas_thread
from ..validate import is_number
from . import explicit
from .collect import collect, record_frames
from .equilibrium import augmented_equilibrium, closed_loop_equilibrium
from .loop import Array, ClosedLoop, state_message
from .methods import DEFAULT_METHOD, IMPLICIT, METHODS, Eigenvalues, choose, solver, spectral_radius
from .sampled import HOLDS, integrate_sampled, loop_torques
from .sensors import Sensors, describe
from .states import check_state, output_times

_log = logging.getLogger("micromacro")

JACOBIANS = ("structured", "differences")  # ClosedLoop.structured_jacobian, ClosedLoop.jacobian


MAX_HOLDS = 5_000_000  # control samples of one sampled run by default (some 80 us each at high rates: ~7 min)
MAX_SAMPLES = 10_000_000  # output samples of one run (several hundred bytes of result arrays each: GB at the limit)
PRESETTLE = 30.0  # [s] settling before t = 0 when the rest state's solve needs a better start


class _RunArguments(TypedDict):
    """The checked arguments :func:`simulate` passes on to both runs (times [s], tolerances)."""

    t0: float
    t_final: float
    x0: Array | None
    method: str
    rtol: float
    atol: float | tuple[float, float]
    output_dt: float
    max_evaluations: int | None
    frames: list[str]


def _number(value: object, name: str, unit: str) -> float:
    if is_number(value) and math.isfinite(value):
        return float(value)
    raise ParameterError(f"{name} must be a finite number {unit}, got {value!r}", name=name, value=value)


def _tolerance(value: object, name: str) -> None:
    if not (is_number(value) and value > 0):
        raise ParameterError(f"{name} must be a number > 0, got {value!r}", name=name, value=value)
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}", name=name, value=value)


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


def poles_of(loop: ClosedLoop, t: float, x: Array, *, central: bool = True) -> Eigenvalues:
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
) -> Eigenvalues:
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


def pole_summary(poles: Eigenvalues) -> dict[str, float | int]:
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
    controller: ConstraintController | TorqueController | None = None,
    *,
    t_final: float | None = None,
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
    frames: Sequence[str] | None = None,
    holds: str = "carried",
    max_holds: int | None = None,
    rate_hz: float | None = None,
    delay_s: float = 0.0,
) -> SimulationResult:
    """Integrate the plant under the controller from ``t0`` to ``t_final`` [s].

    Args:
        plant: the actual robot.
        controller: the paper's :class:`~micromacro.control.controller.ConstraintController`
            (built on the nominal robot; its path is the run's path), any controller of the
            protocol (:mod:`micromacro.control.protocol`: :class:`~micromacro.control.zero.ZeroTorque`,
            :class:`~micromacro.control.open_loop.OpenLoopTorques`, :class:`~micromacro.control.pd.JointPD`,
            :class:`~micromacro.control.prescribed.PrescribedMotion`,
            :class:`~micromacro.control.function.TorqueFunction`, your own), or ``None``: zero
            torque (the free response).
        t_final: end time [s] (default with the constraint controller: the path's motion time +
            10 s; required otherwise).
        x0: initial state [q; q'], shape (2 n,) (default with the constraint controller
            :func:`initial_state`, the rest under it; otherwise the robot at rest at its neutral
            configuration, the prescribed joints at their motion's start).
        method: ``"auto"`` (default: the spectral radius of df/dx at the start decides,
            :func:`micromacro.simulation.methods.choose`; ``metadata["integrator"]`` says which
            it chose and why), "Radau" (:class:`~micromacro.simulation.radau.CompiledRadau`,
            scipy's Radau IIA with its own work compiled), "scipy-Radau" (scipy's, the
            reference), or another ``solve_ivp`` method (BDF, LSODA, RK45, RK23, DOP853).
        rtol, atol: integrator tolerances; ``atol`` is one value or (positions [rad, m],
            rates [rad/s, m/s]). The rates' tolerance must stay well below the rest tolerance of
            :func:`micromacro.studies.compensation.run_to_rest` (1e-6): the integrated rates of the
            settled arm hover at a few times their atol (measured: ~5e-5 with 1e-5 and ~8e-6
            with 1e-6 on fig5a / fig6a variants, long after the true motion has decayed).
        output_dt: spacing [s] of the output samples.
        max_evaluations: budget of right-hand-side evaluations (default 5000 per simulated
            second + 20000); exceeding it raises :class:`SimulationError`.
        min_step: a step below this [s] counts as a stalled integration.
        sampled: with the constraint controller's ``rate_hz`` set, integrate the sampled-data
            loop (:func:`~micromacro.simulation.sampled.integrate_sampled`); ``False``: the
            continuous law all the same (the rest state's settling before t = 0).
        jacobian: the implicit methods' Jacobian of the constraint controller's continuous loop:
            ``"structured"`` (:meth:`ClosedLoop.structured_jacobian`: the law and eq. (1)
            differentiated in closed form from Pinocchio's RNEA derivatives, exact up to
            rounding, about two evaluations' cost) or ``"differences"`` (:meth:`ClosedLoop.jacobian`:
            forward differences of whole evaluations, 2 n + 1 of them, first-order accurate); the
            integration's results agree to the integrator's tolerance. Other controllers: the
            plant's closed-form derivatives and the controller's (chain rule).
        frames: names of frames of the plant whose world position [m] and velocity [m/s] are
            recorded at the output times (``result.frames``, ``result.frame_velocities``).
        holds: the sampled-data loop between its samples: ``"carried"`` (one integrator state
            for the whole run, the method chosen by the plant's stiffness over one hold,
            :mod:`~micromacro.simulation.holds`) or ``"restart"`` (one solve_ivp of ``method``
            per hold: the reference scheme, slower).
        max_holds: the sampled run's budget of control samples (default :data:`MAX_HOLDS`): a
            run that needs more is refused before it starts.
        rate_hz, delay_s: a controller of the protocol run as a sampled-data controller: its
            torque computed at t_k = t0 + k / rate_hz [Hz] from the state there, applied
            ``delay_s`` [s] later and held (zero-order hold). Default: the controller's own
            ``rate_hz`` attribute when it has one (a controller designed for a rate), else
            continuous. The constraint controller's rate is its config's (``rate_hz``, ``delay_s``).

    Raises:
        ParameterError: t_final not after t0, more than :data:`MAX_SAMPLES` output samples, an
            unknown method or a tolerance not > 0 (before any work).
        StateError: ``x0`` of the wrong shape or not finite (names the coordinates).
        ControlError: a controller for another robot, or not a controller.
        FrameNotFound: a recorded frame that the plant does not have (the frames listed).
        SimulationError: failed, diverged, stalled or over budget (says when and in which state).
        OutOfReach: the micro arm left its reach or neared singularity.
        SingularPartition: Mtilde became singular (the micro arm cannot move the end-effector).
    """
    if controller is None:
        controller = ZeroTorque(plant)
    if not isinstance(controller, ConstraintController | TorqueController):
        raise ControlError(
            f"controller must be a ConstraintController or a controller of micromacro.control (ZeroTorque, "
            f"OpenLoopTorques, JointPD, PrescribedMotion, TorqueFunction, ...), got {type(controller).__name__}"
        )
    t0 = _number(t0, "t0", "[s]")
    if t_final is None:
        if not isinstance(controller, ConstraintController):
            raise ParameterError(f"t_final [s] is required with a {type(controller).__name__}", name="t_final")
        t_final = float(controller.path.motion_time + 10.0)
    else:
        t_final = float(_number(t_final, "t_final", "[s]"))
    if not t_final > t0:
        raise ParameterError(f"t_final must be > t0 = {t0:g} s, got {t_final:g} s", name="t_final", value=t_final)
    output_dt = _number(output_dt, "output_dt", "[s]")
    if not output_dt > 0:
        raise ParameterError(f"output_dt must be > 0 [s], got {output_dt:g}", name="output_dt", value=output_dt)
    duration = t_final - t0
    samples = max(1, round(duration / output_dt)) + 1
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
            f"method must be one of {', '.join(METHODS)} (auto: chosen by the problem's stiffness; Radau: the "
            f"compiled Radau IIA; the others scipy's solve_ivp), got {method!r}",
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
    frame_names = [] if frames is None else [str(f) for f in frames]
    for name in frame_names:
        plant.frame_id(name)  # FrameNotFound listing the frames
    common = _RunArguments(
        t0=t0,
        t_final=t_final,
        x0=x0,
        method=method,
        rtol=rtol,
        atol=atol,
        output_dt=output_dt,
        max_evaluations=max_evaluations,
        frames=frame_names,
    )
    if not isinstance(controller, ConstraintController):
        from .open_run import simulate_plant

        rate = rate_hz if rate_hz is not None else getattr(controller, "rate_hz", None)
        if rate is not None:
            rate = _number(rate, "rate_hz", "[Hz]")
            if not rate > 0:
                raise ParameterError(f"rate_hz must be > 0 [Hz], got {rate:g}", name="rate_hz", value=rate)
            delay_s = _number(delay_s, "delay_s", "[s]")
            if not delay_s >= 0:
                raise ParameterError(f"delay_s must be >= 0 [s], got {delay_s:g}", name="delay_s", value=delay_s)
            check_holds(rate, t_final - t0, max_holds)
        elif delay_s != 0.0:
            raise ParameterError(
                f"delay_s = {delay_s:g} s needs rate_hz (a delay of the sampled-data controller)", name="delay_s"
            )
        return simulate_plant(plant, controller, rate_hz=rate, delay_s=delay_s, **common)
    if rate_hz is not None or delay_s != 0.0:
        raise ParameterError(
            "the constraint controller's rate and delay are its config's: ControllerConfig.replace(rate_hz=..., "
            "delay_s=...) ([controller] rate_hz, delay_s in a scenario), not simulate's rate_hz / delay_s",
            name="rate_hz",
        )
    if holds not in HOLDS:
        raise ParameterError(f"holds must be one of {', '.join(HOLDS)}, got {holds!r}", name="holds", value=holds)
    return _simulate_closed_loop(
        plant,
        controller,
        sampled=sampled,
        jacobian=jacobian,
        holds=holds,
        max_holds=max_holds,
        **common,
    )


def _simulate_closed_loop(
    plant: FlexibleRobot,
    controller: ConstraintController,
    *,
    t0: float,
    t_final: float,
    x0: Array | None,
    method: str,
    rtol: float,
    atol: float | tuple[float, float],
    output_dt: float,
    max_evaluations: int | None,
    sampled: bool,
    jacobian: str,
    frames: list[str],
    holds: str = "carried",
    max_holds: int | None = None,
) -> SimulationResult:
    """The constraint controller's run: its compiled closed loop integrated (continuous, or the
    sampled-data loop), the result collected (:func:`~micromacro.simulation.collect.collect`)."""
    path = controller.path
    duration = t_final - t0
    if x0 is not None:
        x0 = check_state(x0, plant, extra=_extra_size(controller))
    rate = controller.config.rate_hz if sampled else None
    if rate is not None and controller.config.delay_s > path.motion_time:
        raise ParameterError(
            f"controller setting delay_s = {controller.config.delay_s:g} s is longer than the motion "
            f"({path.motion_time:g} s)",
            name="delay_s",
            value=controller.config.delay_s,
        )
    if rate is not None:
        check_holds(rate, duration, max_holds)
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
    t_eval = output_times(t0, t_final, output_dt)
    poles = None
    chosen: dict[str, object] = {}
    if method == "auto":  # the loop linearised at the start: its fastest pole decides (methods.choose)
        poles = poles_of(loop, t0, x0)
        rho = spectral_radius(poles)
        method = choose(rho)
        chosen = {"chosen_by": "auto", "spectral_radius_1_per_s": rho}
        _log.info("method='auto' chose %s: the closed loop's spectral radius at the start is %.3g 1/s", method, rho)
        loop.evaluations = 0  # the integration's own from here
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
                loop, x0, t_eval, rate, delay, tau_rest, method=method, rtol=rtol, atol=atol_vec, sensors=sensors,
                holds=holds,
            )  # fmt: skip
        else:
            kind = solver(method)
            jac = {"jac": loop.structured_jacobian if jacobian == "structured" else loop.jacobian}
            if method == "DOP853":  # the compiled DOP853 (scipy's algorithm and steps)
                sol = explicit.integrate(loop, t0, x0, t_final, t_eval, rtol=rtol, atol=atol_vec, first_step=1e-4)
            elif not isinstance(kind, str) and hasattr(kind, "integrate"):  # the compiled Radau: its own driver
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
            state_message(
                what, t0 if stop.time is None else stop.time, np.asarray(stop.state, dtype=np.float64), plant
            ),
            time=stop.time,
            state=stop.state,
        ) from None
    wall = time.perf_counter() - wall
    if sol.status != 0:
        tl = float(sol.t[-1]) if sol.t.size else t0
        xl = sol.y[:, -1] if sol.y.size else x0
        raise SimulationError(state_message(f"{method} failed ({sol.message})", tl, xl, plant), time=tl, state=xl)
    result = collect(loop, sol.t, sol.y.T, held)
    if frames:
        result.frames, result.frame_velocities = record_frames(plant, result.q, result.v, frames)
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
                **chosen,
                **({"holds": sol.holds} if getattr(sol, "holds", None) else {}),
            },
            "wall_s": wall,
            "t_final": t_final,
            "controller_kind": "constraint",
            "actuator_order": [int(i) for i in (*controller.u_idx, *controller.c_idx)],  # U's, then C's actuators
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
    poles = poles_of(loop, t0, x0) if poles is None else poles
    result.metadata["closed_loop_poles"] = {"t_s": t0, **pole_summary(poles)}
    return result


def check_holds(rate_hz: float, duration: float, max_holds: int | None = None) -> int:
    """The control samples a sampled run of ``duration`` [s] at ``rate_hz`` [Hz] needs; a
    one-line :class:`ParameterError` naming rate_hz when they exceed ``max_holds`` (default
    :data:`MAX_HOLDS`)."""
    budget = MAX_HOLDS if max_holds is None else int(max_holds)
    needed = math.ceil(duration * rate_hz - 1e-9)
    if needed > budget:
        raise ParameterError(
            f"controller setting rate_hz = {rate_hz:g} Hz over {duration:g} s is {needed:.3g} control samples, more "
            f"than the budget of {budget:.3g} (max_holds): lower rate_hz (<= {budget / duration:.3g} Hz), shorten "
            "the run, or raise max_holds",
            name="rate_hz",
            value=rate_hz,
        )
    return needed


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
