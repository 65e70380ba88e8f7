"""The plant under a controller of the protocol: compose (:mod:`.system`), integrate, collect.

The integration is the compiled DOP853 (:mod:`.explicit`: scipy's algorithm with its algebra
compiled; the plant is not stiff under most controllers), scipy's other ``solve_ivp`` methods, or the
compiled Radau with the composition's closed-form Jacobian; ``"auto"`` chooses
by the spectral radius of df/dx at the start (:mod:`.methods`). The result is a
:class:`~micromacro.results.result.SimulationResult` whose ``U`` holds every actuator's torque
(``C``, ``delta`` and the macro-tip arrays have no columns), with the recorded frames.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.integrate._ivp.ivp import OdeResult

from ..control.prescribed import PrescribedMotion
from ..control.protocol import TorqueController
from ..exceptions import BudgetExceeded, ParameterError, SimulationError, StateError
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult, torque_record
from ..results.schema import describe_robot
from ..version import __version__
from . import explicit
from .collect import record_frames
from .holds import PlantSide
from .loop import Array, state_message
from .methods import IMPLICIT, choose, solver, spectral_radius
from .plant import Plant
from .sampled import integrate_sampled_plant
from .states import check_state, output_times
from .system import ControlledSystem, PrescribedSystem

_log = logging.getLogger("micromacro")


def compose(plant: FlexibleRobot, controller: TorqueController) -> ControlledSystem | PrescribedSystem:
    """The system x' = f(t, x) of ``plant`` under ``controller`` (:class:`ControlError` for a
    controller built for another robot)."""
    model = Plant(plant)
    if isinstance(controller, PrescribedMotion):
        return PrescribedSystem(model, controller)
    return ControlledSystem(model, controller)


def _reduce(system: ControlledSystem | PrescribedSystem, plant: FlexibleRobot, t0: float, x0: Array) -> Array:
    """The integrated state of the plant's state ``x0`` (2 n,): x0 itself, or its free
    coordinates (a prescribed joint's start must agree with its motion at t0)."""
    if not isinstance(system, PrescribedSystem):
        return x0
    n = plant.nq
    full = system.full_state(t0, np.concatenate([x0[system.free], x0[n + system.free]]))
    off = [
        plant.coordinate_names[i]
        for i in system.fixed
        if not (np.isclose(full[i], x0[i], rtol=0, atol=1e-9) and np.isclose(full[n + i], x0[n + i], rtol=0, atol=1e-9))
    ]
    if off:
        raise StateError(
            f"x0 disagrees with the prescribed motion of {', '.join(off)} at t0 = {t0:g} s (q, q' = "
            f"{[float(full[plant.coordinate_names.index(j)]) for j in off]}, ...): start the motion where x0 is, or "
            "give those coordinates their motion's values",
            name="x0",
        )
    return np.concatenate([x0[system.free], x0[n + system.free]])


def simulate_plant(
    plant: FlexibleRobot,
    controller: TorqueController,
    *,
    t0: float,
    t_final: float,
    x0: Array | None,
    method: str,
    rtol: float,
    atol: float | tuple[float, float],
    output_dt: float,
    max_evaluations: int | None,
    frames: list[str],
    rate_hz: float | None = None,
    delay_s: float = 0.0,
) -> SimulationResult:
    """``simulate`` for a controller of the protocol (the arguments checked there); with
    ``rate_hz`` [Hz] the sampled-data controller (:func:`simulate_sampled`)."""
    if rate_hz is not None:
        return simulate_sampled(
            plant, controller, rate_hz=rate_hz, delay_s=delay_s, t0=t0, t_final=t_final, x0=x0, rtol=rtol,
            atol=atol, output_dt=output_dt, max_evaluations=max_evaluations, frames=frames, method=method,
        )  # fmt: skip
    system = compose(plant, controller)
    n = plant.nq
    if x0 is None:  # at rest at the neutral configuration (the prescribed joints at their motion at t0)
        y0 = np.zeros(system.size)
    else:
        y0 = _reduce(system, plant, t0, check_state(x0, plant))
    half = system.size // 2
    atol_vec = np.concatenate([np.full(half, atol[0]), np.full(half, atol[1])]) if isinstance(atol, tuple) else atol
    duration = t_final - t0
    system.budget = max_evaluations if max_evaluations is not None else 5000 * duration + 20000
    t_eval = output_times(t0, t_final, output_dt)
    chosen: dict[str, object] = {}
    if method == "auto":
        rho = spectral_radius(np.linalg.eigvals(system.jacobian(t0, y0))) if system.size else 0.0
        method = choose(rho)
        chosen = {"chosen_by": "auto", "spectral_radius_1_per_s": rho}
        _log.info("method='auto' chose %s: the spectral radius of df/dx at the start is %.3g 1/s", method, rho)
        system.evaluations = 0
    wall = time.perf_counter()
    try:
        if system.size == 0:  # nothing to integrate (every coordinate prescribed)
            sol = OdeResult(t=t_eval, y=np.zeros((0, t_eval.size)), nfev=0, njev=0, nlu=0, status=0, message="")
        elif method == "DOP853":  # the compiled DOP853 (scipy's algorithm and steps)
            into = system.into if isinstance(system, ControlledSystem) else None
            sol = explicit.integrate(system, t0, y0, t_final, t_eval, rtol=rtol, atol=atol_vec, fun_into=into)
        else:
            kind = solver(method)
            jac = {"jac": system.jacobian} if method in IMPLICIT else {}
            if not isinstance(kind, str) and hasattr(kind, "integrate"):  # the compiled Radau: its own driver
                sol = kind(system, t0, y0, t_final, rtol=rtol, atol=atol_vec, **jac).integrate(t_eval)
            else:
                sol = solve_ivp(system, (t0, t_final), y0, method=kind, t_eval=t_eval, rtol=rtol, atol=atol_vec, **jac)
    except BudgetExceeded as stop:
        hint = (
            "a tight tolerance for this problem: raise max_evaluations or rtol"
            if method in IMPLICIT
            else "a stall, or an explicit method on a stiff problem: use method='Radau'"
        )
        what = (
            f"the integration exceeded its budget of {system.budget:.0f} right-hand-side evaluations with {method} "
            f"({hint})"
        )
        xs = system.full_state(float(stop.time or t0), np.asarray(stop.state))
        raise SimulationError(
            state_message(what, float(stop.time or t0), xs, plant), time=stop.time, state=xs
        ) from None
    except SimulationError as e:  # from an evaluation (the systems give it its time and state)
        if e.time is None or e.state is None:
            raise
        x_fail = np.asarray(e.state)
        x_fail = x_fail if x_fail.size == 2 * n else system.full_state(float(e.time), x_fail)
        raise type(e)(state_message(str(e), float(e.time), x_fail, plant), time=e.time, state=x_fail) from None
    if sol.status != 0:
        tl = float(sol.t[-1]) if sol.t.size else t0
        xl = system.full_state(tl, sol.y[:, -1] if sol.y.size else y0)
        raise SimulationError(state_message(f"{method} failed ({sol.message})", tl, xl, plant), time=tl, state=xl)
    wall = time.perf_counter() - wall
    evaluations = system.evaluations
    x, tau = system.samples(sol.t, sol.y)
    return _result(plant, controller, sol.t, x, tau, frames, output_dt, t0, t_final, wall, {
        "method": method,
        "rtol": rtol,
        "atol": list(atol) if isinstance(atol, tuple) else atol,
        "nfev": int(sol.nfev),
        "njev": int(sol.njev),
        "nlu": int(sol.nlu),
        "rhs_evaluations": evaluations,
        "jacobian": system.jacobian_kind if method in IMPLICIT else None,
        **chosen,
    })  # fmt: skip


def simulate_sampled(
    plant: FlexibleRobot,
    controller: TorqueController,
    *,
    rate_hz: float,
    delay_s: float,
    t0: float,
    t_final: float,
    x0: Array | None,
    rtol: float,
    atol: float | tuple[float, float],
    output_dt: float,
    max_evaluations: int | None,
    frames: list[str],
    method: str,
) -> SimulationResult:
    """A controller of the protocol as a sampled-data controller at ``rate_hz`` [Hz] with the
    delay ``delay_s`` [s] on the plant (:func:`~micromacro.simulation.sampled.integrate_sampled_plant`);
    ``method`` is not used (the holds' method follows the plant's stiffness over one hold)."""
    if isinstance(controller, PrescribedMotion):
        raise ParameterError(
            "a prescribed motion is not a sampled-data controller: run it continuous (no rate_hz)", name="rate_hz"
        )
    model = Plant(plant)
    controller.check_plant(plant)
    x = np.zeros(2 * plant.nq) if x0 is None else check_state(x0, plant)
    n = plant.nq
    atol_vec = np.concatenate([np.full(n, atol[0]), np.full(n, atol[1])]) if isinstance(atol, tuple) else atol
    atol_vec = np.ascontiguousarray(np.broadcast_to(np.asarray(atol_vec, dtype=np.float64), (2 * n,)))
    duration = t_final - t0
    budget = max_evaluations if max_evaluations is not None else (5000 + 60 * rate_hz) * duration + 20000
    side = PlantSide(model, controller, budget)
    t_eval = output_times(t0, t_final, output_dt)
    wall = time.perf_counter()
    try:
        sol, tau = integrate_sampled_plant(side, x, t_eval, rate_hz, delay_s, rtol=rtol, atol=atol_vec)
    except BudgetExceeded as stop:
        what = f"the sampled run exceeded its budget of {budget:.0f} plant evaluations (raise max_evaluations)"
        raise SimulationError(
            state_message(what, float(stop.time or t0), np.asarray(stop.state), plant), time=stop.time, state=stop.state
        ) from None
    except SimulationError as e:
        if e.time is None or e.state is None:
            raise
        raise type(e)(state_message(str(e), float(e.time), np.asarray(e.state), plant), time=e.time,
                      state=e.state) from None  # fmt: skip
    wall = time.perf_counter() - wall
    result = _result(plant, controller, sol.t, sol.y.T, tau, frames, output_dt, t0, t_final, wall, {
        "method": sol.holds.get("method"),
        "rtol": rtol,
        "atol": list(atol) if isinstance(atol, tuple) else atol,
        "nfev": int(sol.nfev),
        "njev": int(sol.njev),
        "nlu": int(sol.nlu),
        "rhs_evaluations": side.evaluations,
        "holds": sol.holds,
    })  # fmt: skip
    result.metadata["control_rate_hz"] = rate_hz
    result.metadata["delay_s"] = delay_s
    return result


def _result(
    plant: FlexibleRobot,
    controller: TorqueController,
    t: Array,
    x: Array,
    tau: Array,
    frames: list[str],
    output_dt: float,
    t0: float,
    t_final: float,
    wall: float,
    integrator: dict[str, object],
) -> SimulationResult:
    """The run's :class:`SimulationResult`: U = every actuator's torque, the end-effector and the
    recorded frames; the constraint controller's arrays without columns (their per-sample
    diagnostics NaN)."""
    n, N = plant.nq, len(t)
    q, v = x[:, :n], x[:, n:]
    pos, vel = record_frames(plant, q, v, list(dict.fromkeys([plant.end_effector_frame, *frames])))
    empty, nan = np.zeros((N, 0)), np.full(N, np.nan)
    limits = np.full(tau.shape[1], np.inf)
    meta: dict[str, object] = {
        "micromacro_version": __version__,
        "coordinates": plant.coordinate_names,
        "plant": describe_robot(plant),
        "controller": controller.describe(),
        "controller_kind": controller.kind,
        "end_effector_frame": plant.end_effector_frame,
        "actuators": plant.actuator_names,
        "integrator": integrator,
        "wall_s": wall,
        "t_final": t_final,
        "torque": torque_record(t, tau, limits, output_dt, t_final - t0, plant.actuator_names),
    }
    return SimulationResult(
        t=np.asarray(t, dtype=float),
        q=q,
        v=v,
        U=tau,
        C=empty,
        delta=empty,
        ddelta=empty,
        ee=pos[plant.end_effector_frame],
        desired=empty.copy(),
        macro_tip=empty.copy(),
        macro_tip_rigid=empty.copy(),
        reference_macro_tip=empty.copy(),
        mtilde_sigma_min=nan,
        mtilde_cond=nan.copy(),
        reach_fraction=nan.copy(),
        metadata=meta,
        frames={k: pos[k] for k in frames},
        frame_velocities={k: vel[k] for k in frames},
    )
