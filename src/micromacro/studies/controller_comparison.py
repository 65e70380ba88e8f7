"""Which controller for this arm: the paper's method and the baselines on the same plant, path and
rest-to-rest task, at one control rate (docs/controllers.md, "Comparison"; issue 26, item 3).

:func:`compare_controllers` builds a case once (:func:`setup`: the plant, the controller's model,
the paper's controller with the case's gravity compensation and the baselines' common task), then
runs each controller named in ``kinds`` as a sampled-data controller at ``rate_hz`` with
``delay_samples`` control periods of delay (zero-order hold), from its own rest state at the start
over the path's motion and ``settle`` seconds after it, and reads the run (:func:`metrics`):

- the path error |p_ee - p_d(t)| [m] on the paper controller's constrained axes at the start (at
  rest: what the controller's rest state leaves), its peak over the run and its final value,
- the peak macro-tip deviation [m]: the plant's macro tip (the first micro joint) from where it
  would be with the links straight at the same joint angles (the library's ``macro_deviation``),
- the peak distance [m] of the macro tip from the reference's macro tip: the nominal arm's at the
  task's reference configuration [theta_r(t); e_r(t)] (:class:`~micromacro.control.task.JointTask`:
  the rigid reference's joint angles and, under gravity, the nominal's static sag there; without
  gravity the rigid reference's macro tip),
- the settle time [s]: from the end of the path's motion until the path error stays below
  ``tolerance`` [m],
- the peak torque [N m] of the macro and of the micro actuators,
- the spectral radius of the sampled loop at ``rate_hz`` and its lowest stable rate [Hz] with the
  given delay (:func:`stability`), from the loop linearised at the rest state at the start,
- the status: a :class:`~micromacro.results.status.Status` string (``ok``, ``diverged``,
  ``out-of-reach``, ``singular``, ``error``: "failed" is ``error``), with the time [s] it happened.

:func:`table` writes the rows as a Markdown table, :func:`plot` their path errors and macro-tip
distances against time as a PNG (both :mod:`micromacro.studies.controller_report`, re-exported
here). ``micromacro compare --controllers ...`` is the command.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import SupportsFloat, SupportsIndex

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import root

from ..control.baselines import BASELINES, build_baseline
from ..control.controller import ConstraintController
from ..control.paths import sample
from ..control.protocol import TorqueController
from ..control.task import JointTask, joint_task
from ..exceptions import Diverged, MicromacroError, OutOfReach, ParameterError, SimulationError, SingularPartition
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult
from ..results.status import Status
from ..simulation.collect import record_frames
from ..simulation.integrate import simulate
from ..simulation.plant import Plant
from . import rates
from .comparison import SETTLE_TOLERANCE  # [m] the band a settled path error stays in
from .compensation import compensate
from .controller_report import COLUMNS, NOT_JSON, Trace, json_rows, plot, status_cell, table
from .scenarios import CHECKS, SAMPLED_PARAMETERS, SENSOR_PARAMETERS, Scenario

Array = NDArray[np.float64]

PAPER = "paper"  # the paper's ConstraintController among the controllers' names
CONTROLLERS = (PAPER, *BASELINES)  # paper, pd, computed-torque, damping, shaped, composite, lqr
PLANTS = ("case", "converged")  # the case's own plant, or it with the converged structure
DEFAULT_RATE_HZ = 1000.0  # [Hz] the control rate
DEFAULT_DELAY_SAMPLES = 1  # [control periods] from the sample to the torque's application
DEFAULT_SETTLE = 2.0  # [s] simulated after the path's motion
OUTPUT_DT = 1e-3  # [s] spacing of the output samples the metrics are read from
REST_BEFORE = 1.0  # [s] the baselines' rest state is their equilibrium this long before the motion
_REST_TOLERANCE = 1e-9  # the rest residual |B tau - h| relative to the gravity torques (at least 1 N m)


@dataclass(frozen=True)
class Setup:
    """One case ready to compare on (:func:`setup`).

    Attributes:
        case: the case's name.
        plant_kind: "case" or "converged" (:data:`PLANTS`).
        plant: the actual robot every controller runs on.
        nominal: the controllers' model of the robot.
        paper: the paper's controller, continuous, with the G of the case's compensation.
        task: the baselines' joint task (:func:`~micromacro.control.task.joint_task` of ``paper``).
        baselines: kind -> baseline controller (the LQR designed at ``rate_hz``), read on ``plant``
            (:func:`~micromacro.control.baselines.build_baseline` on the paper controller's
            :func:`~micromacro.control.task.joint_task`).
        compensation: the case's procedure ("none", "delta_st", "delta_st+delta_ss").
        rate_hz: the control rate [Hz]; delay_samples: the delay [control periods].
        settle: [s] simulated after the path's motion.
        tolerance: [m] the settle band of the path error.
        output_dt: [s] spacing of the output samples.
        values: the scenario parameters set (:meth:`~micromacro.studies.scenarios.Scenario.with_values`).
        error: why the paper's controller has no G (its compensation failed), or None.
        unbuilt: kind -> why that baseline could not be built (its design has no solution here).
    """

    case: str
    plant_kind: str
    plant: FlexibleRobot
    nominal: FlexibleRobot
    paper: ConstraintController
    task: JointTask
    baselines: dict[str, TorqueController]
    compensation: str
    rate_hz: float
    delay_samples: int
    settle: float
    tolerance: float
    output_dt: float
    values: Mapping[str, float]
    error: MicromacroError | None = None
    unbuilt: Mapping[str, MicromacroError] = field(default_factory=dict)

    @property
    def delay_s(self) -> float:
        """The delay [s]: ``delay_samples`` control periods."""
        return self.delay_samples / self.rate_hz

    @property
    def motion_time(self) -> float:
        """The end of the path's motion [s]."""
        return float(self.paper.path.motion_time)

    @property
    def t_final(self) -> float:
        """The end of every run [s]: the motion and the settle."""
        return self.motion_time + self.settle


def check_kinds(kinds: Iterable[str]) -> list[str]:
    """The controllers' names as a list (duplicates dropped, order kept); :class:`ParameterError`
    naming an unknown one and the valid names."""
    out: list[str] = []
    for k in kinds:
        if k not in CONTROLLERS:
            raise ParameterError(
                f"unknown controller {k!r}; valid: {', '.join(CONTROLLERS)}", name="controllers", value=k
            )
        if k not in out:
            out.append(k)
    if not out:
        raise ParameterError(f"no controller to compare; valid: {', '.join(CONTROLLERS)}", name="controllers")
    return out


def scenario(
    case: str | Scenario,
    *,
    plant: str = "converged",
    nominal_modes: int | None = None,
    nominal_shape: str | None = None,
    values: Mapping[str, float] | None = None,
) -> Scenario:
    """The case (a name, a scenario file, or a :class:`Scenario`) with the parameters ``values``
    set (:meth:`Scenario.with_values`: ``armature`` [kg m^2], ``payload_mass`` [kg], ``macro_kd``
    [1/s], ...), on the plant ``plant`` ("case": its own; "converged":
    :meth:`Scenario.on_converged_plant`), with the controller's model given ``nominal_modes`` modes
    per flexible link of shape ``nominal_shape`` ("clamped-free", "clamped-mass") when set
    (``[nominal] modes``, ``shape``).

    Raises:
        ParameterError: an unknown plant, modes not an integer >= 1 or an unknown shape (naming
            the valid values), a rate, delay or sensor parameter in ``values`` (the comparison's
            own); ScenarioError: an unknown case or parameter.
    """
    if plant not in PLANTS:
        raise ParameterError(f"unknown plant {plant!r}; valid: {', '.join(PLANTS)}", name="plant", value=plant)
    sc = Scenario.load(case) if isinstance(case, str) else case
    if sc.kind != "constraint":
        raise ParameterError(
            f"{sc.name}: the comparison needs a case of the paper's controller ([controller] kind = "
            f'"constraint"), got {sc.kind!r}',
            name="case",
            value=sc.name,
        )
    if values:
        sampled = [k for k in values if k in SAMPLED_PARAMETERS or k in SENSOR_PARAMETERS]
        if sampled:
            raise ParameterError(
                f"{sampled[0]} is not a parameter of the comparison: every controller runs at rate_hz with "
                "delay_samples (--rate, --delay-samples) and reads the exact state (no sensor noise)",
                name=sampled[0],
            )
        sc = sc.with_values(dict(values))
    if plant == "converged":
        sc = sc.on_converged_plant()
    model = {
        key: CHECKS[("nominal", key)](value, f"nominal {key}")
        for key, value in (("modes", nominal_modes), ("shape", nominal_shape))
        if value is not None
    }
    if model:
        data = copy.deepcopy(sc.data)
        table = data.get("nominal")  # [nominal] as Scenario.section reads it
        data["nominal"] = {**(table if isinstance(table, Mapping) else {}), **model}
        sc = Scenario(name=sc.name, data=data, source=sc.source)
    return sc


def setup(
    case: str | Scenario,
    kinds: Iterable[str] = CONTROLLERS,
    *,
    plant: str = "converged",
    rate_hz: float = DEFAULT_RATE_HZ,
    delay_samples: int = DEFAULT_DELAY_SAMPLES,
    settle: float = DEFAULT_SETTLE,
    tolerance: float = SETTLE_TOLERANCE,
    nominal_modes: int | None = None,
    nominal_shape: str | None = None,
    values: Mapping[str, float] | None = None,
    output_dt: float = OUTPUT_DT,
) -> Setup:
    """Build the case for :func:`compare_controllers` (its arguments): the plant and model of
    :func:`scenario`, the paper's controller with the G of the case's compensation procedure (run
    with the continuous law, as the rate study does; a procedure that fails is kept in
    ``error``), and the baselines of ``kinds`` (one that cannot be built is kept in ``unbuilt``).

    Raises:
        ParameterError: an unknown controller, a rate not > 0, a delay not a whole number >= 0, a
            settle or tolerance not > 0 (before any work); the errors of :func:`scenario`.
    """
    names = check_kinds(kinds)
    rate_hz = _positive(rate_hz, "rate_hz", "[Hz]")
    if isinstance(delay_samples, bool) or not isinstance(delay_samples, int | np.integer) or delay_samples < 0:
        raise ParameterError(
            f"delay_samples must be a whole number >= 0 [control periods], got {delay_samples!r}",
            name="delay_samples",
            value=delay_samples,
        )
    settle = _positive(settle, "settle", "[s]")
    tolerance = _positive(tolerance, "tolerance", "[m]")
    output_dt = _positive(output_dt, "output_dt", "[s]")
    sc = scenario(case, plant=plant, nominal_modes=nominal_modes, nominal_shape=nominal_shape, values=values)
    robot, nominal, paper = sc.build()
    procedure = str(sc.data.get("compensation", "none"))
    error: MicromacroError | None = None
    if procedure in ("delta_st", "delta_st+delta_ss") and PAPER in names:
        try:
            comp = compensate(robot, paper, stages=1 if procedure == "delta_st" else 2)
            gain = comp.G1 if procedure == "delta_st" else comp.G2
            if gain is None:  # compensate(stages=2) always estimates G2
                raise RuntimeError(f"{sc.name}: the compensation of {procedure} gave no G")
            paper = paper.with_G(gain)
        except MicromacroError as e:
            error = e
    task = joint_task(paper)
    baselines: dict[str, TorqueController] = {}
    unbuilt: dict[str, MicromacroError] = {}
    for kind in (k for k in names if k != PAPER):
        try:
            baselines[kind] = build_baseline(kind, nominal, task, plant=robot, rate_hz=rate_hz)
        except MicromacroError as e:  # its design has no solution here (a damping ratio out of reach, ...)
            unbuilt[kind] = e
    return Setup(
        case=sc.name, plant_kind=plant, plant=robot, nominal=nominal, paper=paper, task=task, baselines=baselines,
        compensation=procedure, rate_hz=rate_hz, delay_samples=int(delay_samples), settle=settle,
        tolerance=tolerance, output_dt=output_dt, values=dict(values or {}), error=error, unbuilt=unbuilt,
    )  # fmt: skip


def _positive(value: object, name: str, unit: str) -> float:
    try:
        v = float(value) if isinstance(value, SupportsFloat | SupportsIndex | str) else math.nan
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a finite number > 0 {unit}, got {value!r}", name=name, value=value)
    return v


def sampled_paper(s: Setup) -> ConstraintController:
    """The paper's controller at the setup's rate and delay (its config's ``rate_hz``, ``delay_s``)."""
    cfg = s.paper.config.replace(rate_hz=s.rate_hz, delay_s=s.delay_s)
    return ConstraintController(s.nominal, s.paper.path, cfg, reference=s.paper.reference)


def rest_state(plant: FlexibleRobot, controller: TorqueController, t: float, q_guess: Array) -> Array:
    """The rest state x = [q; 0] (2 n,) of ``plant`` under ``controller`` at the time ``t`` [s]:
    the n equations B tau(t, [q; 0]) - h(q, 0) = M(q) q''(q) = 0, solved from ``q_guess`` [rad, m]
    (n,) by scipy's ``root`` (hybr) with the Jacobian M dq''/dq of the plant's closed-form
    derivatives (:meth:`Plant.calc_diff <micromacro.simulation.plant.Plant.calc_diff>`) and the
    controller's ``calc_diff`` (the term dM/dq q'' vanishes at rest), as
    :func:`~micromacro.simulation.equilibrium.closed_loop_equilibrium` solves the paper's.

    Raises:
        SimulationError: no rest state (the torque balance left, relative to the gravity torques).
    """
    model, n = Plant(plant), plant.nq
    pdata, cdata = model.create_data(), controller.create_data()
    zero = np.zeros(n)

    def state(q: Array) -> Array:
        return np.concatenate([np.asarray(q, dtype=np.float64), zero])

    def residual(q: Array) -> Array:  # B tau - h [N m, N]
        x = state(q)
        return plant.mass_matrix(q) @ model.calc(pdata, x, np.array(controller.calc(cdata, t, x)))[n:]

    def jacobian(q: Array) -> Array:
        x = state(q)
        dtau = np.array(controller.calc_diff(cdata, t, x))
        fx, fu = model.calc_diff(pdata, x, np.array(controller.calc(cdata, t, x)))
        return plant.mass_matrix(q) @ (fx + fu @ dtau)[n:, :n]

    q0 = np.array(q_guess, dtype=np.float64)
    scale = max(1.0, float(np.abs(plant.gravity_vector(q0)).max()))  # [N m]
    best, worst = q0, math.inf
    for jac in (jacobian, None):  # hybr's own difference Jacobian when the closed form stalls
        try:
            sol = root(residual, q0, jac=jac, method="hybr", options={"xtol": 1e-13})
            left = float(np.abs(residual(sol.x)).max())
        except SimulationError:  # a trial state the plant cannot evaluate
            continue
        if left < worst:
            best, worst = sol.x, left
        if worst <= _REST_TOLERANCE * scale:
            return state(best)
    raise SimulationError(
        f"no rest state of the {controller.kind} controller before the motion (t = {t:g} s): the torque balance "
        f"|B tau - h| is {worst:.3g} N m at best (gravity {scale:.3g} N m)",
        time=t,
    )


def start_state(s: Setup, controller: TorqueController) -> Array:
    """A baseline's rest state on the plant before the motion (:func:`rest_state` at
    ``REST_BEFORE`` seconds before it, where every reference is at rest at its start), from the
    reference's joint angles and the plant's static sag there."""
    t_rest = float(s.paper.reference.times[0]) - REST_BEFORE
    nr = s.plant.n_rigid
    q = np.zeros(s.plant.nq)
    q[:nr] = s.paper.reference.configuration(t_rest)[:nr]
    if s.plant.gravity_enabled and s.plant.n_elastic:
        q = s.plant.static_equilibrium(q)
    return rest_state(s.plant, controller, t_rest, q)


def linearised(s: Setup, kind: str) -> rates.Linearised:
    """The loop linearised at its rest state at the start: the paper's by
    :func:`micromacro.studies.rates.linearise` (at t = 0); a baseline's from the plant's closed-form
    A, B (:meth:`~micromacro.simulation.plant.Plant.calc_diff`) and K = d tau / d x of its
    ``calc_diff``, at its rest state before the motion (:func:`start_state`)."""
    if kind == PAPER:
        if s.error is not None:
            raise s.error
        return rates.linearise(s.plant, s.paper)
    if kind in s.unbuilt:
        raise s.unbuilt[kind]
    controller = s.baselines[kind]
    x0 = start_state(s, controller)
    t_rest = float(s.paper.reference.times[0]) - REST_BEFORE
    cdata = controller.create_data()
    tau0 = np.array(controller.calc(cdata, t_rest, x0))
    k = np.array(controller.calc_diff(cdata, t_rest, x0))
    model = Plant(s.plant)
    a, b = (np.array(m) for m in model.calc_diff(model.create_data(), x0, tau0))
    return rates.Linearised(a, b, k, x0, tau0)


def stability(s: Setup, kind: str) -> dict[str, object]:
    """The loop at rest at the start (:func:`linearised`): ``spectral_radius``, of the sampled loop
    at ``s.rate_hz`` with ``s.delay_samples`` of delay; ``lowest_stable_rate_hz`` [Hz] with that
    delay (:func:`micromacro.studies.rates.stability_limit`: inf when unstable up to 1 MHz, 10 when
    stable down to 10 Hz); and of the continuous loop A + B K, ``fastest_pole_1_per_s`` (the most
    negative real part [1/s]) and ``rightmost_pole_1_per_s`` ([real, |imaginary|] [1/s] of the
    pole with the largest real part). The LQR's gain is the one designed at ``s.rate_hz`` at every
    rate."""
    lin = linearised(s, kind)
    poles = np.linalg.eigvals(lin.closed)
    right = poles[int(np.argmax(poles.real))]
    return {
        "spectral_radius": rates.spectral_radius(lin, s.rate_hz, float(s.delay_samples)),
        "lowest_stable_rate_hz": rates.stability_limit(lin, float(s.delay_samples)),
        "fastest_pole_1_per_s": float(poles.real.min()),
        "rightmost_pole_1_per_s": [float(right.real), float(abs(right.imag))],
    }


def run(s: Setup, kind: str) -> SimulationResult:
    """The sampled run of the controller ``kind`` on the setup's plant from its rest state at the
    start to ``s.t_final``, the macro tip frame recorded. The paper's starts at the rest under its
    law at t = 0 (:func:`~micromacro.simulation.integrate.initial_state`), a baseline at
    :func:`start_state`. Raises as :func:`~micromacro.simulation.integrate.simulate`."""
    frames = [s.paper.macro_tip_frame]
    if kind == PAPER:
        if s.error is not None:
            raise s.error
        return simulate(s.plant, sampled_paper(s), t_final=s.t_final, output_dt=s.output_dt, frames=frames)
    if kind in s.unbuilt:
        raise s.unbuilt[kind]
    controller = s.baselines[kind]
    return simulate(
        s.plant, controller, t_final=s.t_final, x0=start_state(s, controller), output_dt=s.output_dt,
        rate_hz=s.rate_hz, delay_s=s.delay_s, frames=frames,
    )  # fmt: skip


def path_error(s: Setup, result: SimulationResult) -> Array:
    """|p_ee - p_d(t)| [m] (N,) on the paper controller's constrained axes at the result's times."""
    ax = list(s.paper.ax)
    return np.linalg.norm((result.ee - sample(s.paper.path, result.t))[:, ax], axis=1)


def macro_tip_distances(s: Setup, result: SimulationResult) -> tuple[Array, Array]:
    """(the macro tip's distance from its straight-link position, from the reference's macro tip)
    [m], each (N,): the recorded macro tip frame against the plant's frame with the elastic
    coordinates zero, and against the nominal arm's at the task's reference configuration
    [theta_r(t); e_r(t)] (its planned sag)."""
    tip = s.paper.macro_tip_frame
    actual = result.frames[tip]
    straight = np.array(result.q, dtype=np.float64)
    straight[:, s.plant.n_rigid :] = 0.0
    rigid_tip = record_frames(s.plant, straight, np.zeros_like(straight), [tip])[0][tip]
    q_ref = np.array([s.task.state(float(t))[0] for t in result.t])
    ref_tip = record_frames(s.nominal, q_ref, np.zeros_like(q_ref), [tip])[0][tip]
    return np.linalg.norm(actual - rigid_tip, axis=1), np.linalg.norm(actual - ref_tip, axis=1)


def settle_time(t: Array, error: Array, motion_time: float, tolerance: float) -> float | None:
    """The time [s] from the end of the motion ``motion_time`` [s] after which ``error`` [m]
    stays below ``tolerance`` [m]: 0 when it does from the end of the motion on, None when the
    run ends above it."""
    after = t >= motion_time
    above = np.flatnonzero(after & (error >= tolerance))
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    return None if last == len(t) - 1 else max(0.0, float(t[last + 1]) - motion_time)


def metrics(s: Setup, result: SimulationResult) -> dict[str, object]:
    """The row's values of one run (module docstring): ``start_error_m``, ``peak_error_m``, ``final_error_m``,
    ``settle_time_s``, ``peak_macro_deviation_m``, ``peak_macro_tip_from_reference_m``,
    ``peak_torque`` (per actuator [N m, N]), ``peak_macro_torque_nm``, ``peak_micro_torque_nm``."""
    err = path_error(s, result)
    deviation, from_reference = macro_tip_distances(s, result)
    peak = np.abs(result.tau).max(axis=0)
    return {
        "start_error_m": float(err[0]),
        "peak_error_m": float(err.max()),
        "final_error_m": float(err[-1]),
        "settle_time_s": settle_time(result.t, err, s.motion_time, s.tolerance),
        "peak_macro_deviation_m": float(deviation.max()),
        "peak_macro_tip_from_reference_m": float(from_reference.max()),
        "peak_torque": peak.tolist(),
        "peak_macro_torque_nm": float(peak[s.paper.u_idx].max()),
        "peak_micro_torque_nm": float(peak[s.paper.c_idx].max()),
    }


def status_of(error: MicromacroError) -> Status:
    """The run's status of an error (as :func:`micromacro.studies.scenarios.run` maps them)."""
    if isinstance(error, OutOfReach):
        return Status.OUT_OF_REACH
    if isinstance(error, SingularPartition):
        return Status.SINGULAR
    if isinstance(error, Diverged):
        return Status.DIVERGED
    return Status.ERROR


def row(s: Setup, kind: str) -> dict[str, object]:
    """One controller's row: the case, the plant, the controller's model, the controller, the
    status with its message and time [s] (of a failure), :func:`metrics` (None where the run
    failed), the spectral radius, the lowest stable rate [Hz] and the continuous loop's fastest
    and rightmost poles at rest (:func:`stability`; None, with ``stability_message``, when there is
    no controller or no rest state to linearise at), the rate [Hz], the delay
    [control periods], the motion and the settle [s] and the wall time [s]; ``result`` the run and
    ``trace`` its :class:`Trace` (None when it failed; not JSON values: :func:`json_rows`)."""
    start = time.perf_counter()
    out: dict[str, object] = {
        "case": s.case,
        "plant": s.plant_kind,
        "nominal": model_name(s.nominal),
        "values": dict(s.values),
        "controller": kind,
        "class": (ConstraintController if kind == PAPER else BASELINES[kind]).__name__,
        "rate_hz": s.rate_hz,
        "delay_samples": s.delay_samples,
        "motion_time_s": s.motion_time,
        "settle_s": s.settle,
        "tolerance_m": s.tolerance,
        "status": str(Status.OK),
        "message": "",
        "time_s": None,
        **dict.fromkeys(key for key, _, _ in COLUMNS),
        "peak_torque": None,
        "fastest_pole_1_per_s": None,
        "rightmost_pole_1_per_s": None,
        "result": None,
        "trace": None,
    }
    try:
        result = run(s, kind)
    except MicromacroError as e:
        out.update(status=str(status_of(e)), message=str(e), time_s=getattr(e, "time", None))
        if kind == PAPER and e is s.error:
            out["message"] = f"in the compensation procedure ({s.compensation}): {e}"
        elif e is s.unbuilt.get(kind):
            out["message"] = f"the {kind} baseline cannot be built: {e}"
    else:
        out.update(metrics(s, result))
        out["result"] = result
        out["trace"] = Trace(result.t, path_error(s, result), macro_tip_distances(s, result)[1])
    try:
        out.update(stability(s, kind))
    except MicromacroError as e:  # no controller, or no rest state at the start to linearise at
        out["stability_message"] = str(e)
    out["wall_s"] = time.perf_counter() - start
    return out


def model_name(robot: FlexibleRobot) -> str:
    """The controller's model in a few words: its modes per flexible link and their shape."""
    links = robot.flexible.values()
    counts = sorted({int(link.modes) for link in links})
    shapes = sorted({str(link.shape) for link in links})
    if not counts:
        return "rigid"
    return f"{'/'.join(map(str, counts))} {'/'.join(shapes)} mode{'' if counts == [1] else 's'} per link"


def compare_controllers(
    case: str | Scenario,
    kinds: Sequence[str] = CONTROLLERS,
    *,
    plant: str = "converged",
    rate_hz: float = DEFAULT_RATE_HZ,
    delay_samples: int = DEFAULT_DELAY_SAMPLES,
    settle: float = DEFAULT_SETTLE,
    tolerance: float = SETTLE_TOLERANCE,
    nominal_modes: int | None = None,
    nominal_shape: str | None = None,
    values: Mapping[str, float] | None = None,
    output_dt: float = OUTPUT_DT,
) -> list[dict[str, object]]:
    """Each controller of ``kinds`` on the same plant, path and rest-to-rest task (module
    docstring), one :func:`row` each, in the order given.

    Args:
        case: a case name, a scenario file or a :class:`~micromacro.studies.scenarios.Scenario`
            of the paper's controller.
        kinds: names of :data:`CONTROLLERS`: "paper" (the paper's
            :class:`~micromacro.control.controller.ConstraintController`) and the baselines'
            kinds (:data:`micromacro.control.baselines.BASELINES`; "pd" is the joint PD,
            "computed-torque" the rigid computed torque).
        plant: "converged" (default: the case's plant with the converged structure) or "case".
        rate_hz: the control rate [Hz] of every controller (and the LQR's design rate).
        delay_samples: the delay from a sample to its torque [control periods].
        settle: [s] simulated after the path's motion (default 2 s).
        tolerance: the settle band of the path error [m] (default 1e-4 m).
        nominal_modes, nominal_shape: the controllers' model's modes per flexible link and their
            shape ("clamped-free", "clamped-mass"), default the case's.
        values: scenario parameters to set (:meth:`~micromacro.studies.scenarios.Scenario.with_values`,
            e.g. ``{"armature": 5.0}`` [kg m^2] of rotor inertia on every joint).
        output_dt: [s] spacing of the samples the metrics are read from (default 1 ms).

    Raises:
        ParameterError: an unknown controller or plant, or a bad number (before any run);
            ScenarioError: an unknown case. A controller that fails gives its row a status.
    """
    s = setup(
        case, kinds, plant=plant, rate_hz=rate_hz, delay_samples=delay_samples, settle=settle, tolerance=tolerance,
        nominal_modes=nominal_modes, nominal_shape=nominal_shape, values=values, output_dt=output_dt,
    )  # fmt: skip
    return [row(s, kind) for kind in check_kinds(kinds)]


__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "NOT_JSON",
    "PLANTS",
    "Setup",
    "Trace",
    "check_kinds",
    "compare_controllers",
    "json_rows",
    "linearised",
    "metrics",
    "plot",
    "rest_state",
    "row",
    "run",
    "scenario",
    "setup",
    "stability",
    "status_cell",
    "table",
]
