"""Running a scenario: the paper's procedure (one maneuver, or the compensation of (18) / (19)),
the rest cross-check, the joint-limit check, and the :class:`Outcome` with its status.

A scenario of another controller kind runs the plant once (:func:`~..open_scenarios.run_open`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ...control.controller import ConstraintController
from ...exceptions import (
    Diverged,
    LimitExceeded,
    MicromacroError,
    NotAtRest,
    OutOfReach,
    SimulationError,
    SingularPartition,
)
from ...model.robot import FlexibleRobot
from ...model.urdf import parse_urdf
from ...results.result import SimulationResult
from ...results.status import Status
from ...simulation.equilibrium import augmented_equilibrium
from ..compensation import (
    DEFAULT_MAX_SETTLE,
    DEFAULT_REST_VELOCITY,
    DEFAULT_SETTLE,
    closed_loop_equilibrium,
    compensate,
    integral_term,
    run_to_rest,
)
from ..open_scenarios import run_open
from .scenario import Scenario

# maneuvers each procedure runs (the summary counts them: len(Outcome.runs)): the paper's (18)
# needs the uncompensated run first, (19) one more
MANEUVERS = {"none": 1, "delta_st": 2, "delta_st+delta_ss": 3, "integral": 1, "adaptive": 1}
LIMIT_KEYS = {"position": "positions", "velocity": "velocities"}  # a violation's kind -> its [limits] key
# the hardware keys of every case's summary (null when the feature is absent or the case failed)
HARDWARE_KEYS = ("control_rate_hz", "peak_torque", "saturated_fraction", "limit_violations")


def urdf_joint_limits(robot: FlexibleRobot) -> dict[str, tuple[float, float, float]]:
    """(lower [rad], upper [rad], velocity [rad/s]) of the URDF's ``<limit>`` of each rigid joint
    (the coordinates q[:n_rigid]); a bound the URDF does not give is -inf, +inf or +inf (a
    continuous joint has no position limits)."""
    joints = {j.get("name"): j for j in parse_urdf(robot.source_xml).getroot().findall("joint")}
    out: dict[str, tuple[float, float, float]] = {}
    for name in robot.coordinate_names[: robot.n_rigid]:
        joint = joints.get(name)
        limit = joint.find("limit") if joint is not None else None
        attrs = {} if limit is None else dict(limit.attrib)

        def get(key: str, default: float, attrs: dict[str, str] = attrs) -> float:
            return float(attrs[key]) if key in attrs else default

        positional = joint is not None and joint.get("type") != "continuous"
        lower = get("lower", -math.inf) if positional else -math.inf
        upper = get("upper", math.inf) if positional else math.inf
        velocity = get("velocity", math.inf)
        out[name] = (lower, upper, velocity if velocity > 0 else math.inf)
    return out


Violation = dict[str, object]  # {"joint", "kind", "time_s", "value", "limit", "run"}


def _time_of(v: Violation) -> float:
    t = v["time_s"]
    return float(t) if isinstance(t, int | float) else math.inf


def joint_limit_violations(
    robot: FlexibleRobot, result: SimulationResult, *, positions: bool = True, velocities: bool = True, run: str = ""
) -> list[Violation]:
    """The first output sample of ``result`` at which each rigid joint leaves its URDF position
    range or exceeds its velocity limit (:func:`urdf_joint_limits`): one entry per joint and
    kind, in time order, each {"joint", "kind" ("position" | "velocity"), "time_s", "value",
    "limit", "run"} [rad, rad/s]; checked at the output samples (every ``output_dt``)."""
    found: list[Violation] = []
    for i, (name, (lower, upper, vmax)) in enumerate(urdf_joint_limits(robot).items()):
        checks = []
        if positions:
            checks.append(("position", result.q[:, i], lower, upper))
        if velocities:
            checks.append(("velocity", np.abs(result.v[:, i]), -math.inf, vmax))
        for kind, values, lo, hi in checks:
            bad = np.flatnonzero((values < lo) | (values > hi))
            if bad.size:
                j = int(bad[0])
                value = float(result.q[j, i] if kind == "position" else result.v[j, i])
                limit = hi if values[j] > hi else lo
                found.append(
                    {
                        "joint": name,
                        "kind": kind,
                        "time_s": float(result.t[j]),
                        "value": value,
                        "limit": limit,
                        "run": run,
                    }
                )
    return sorted(found, key=_time_of)


def violation_message(v: Violation) -> str:
    """One line naming a violation's joint, kind, time, value and limit."""
    unit = "rad" if v["kind"] == "position" else "rad/s"
    run = f" ({v['run']} run)" if v.get("run") else ""
    return (
        f"joint {v['joint']!r} {v['kind']} {v['value']:.4g} {unit} beyond its URDF limit {v['limit']:.4g} {unit} "
        f"at t = {v['time_s']:.3f} s{run}"
    )


@dataclass(repr=False)
class Outcome:
    """What running a scenario gave.

    Attributes:
        case: the scenario name.
        status: a :class:`~micromacro.results.status.Status` (a string given here is
            converted; each status's meaning and cause are documented there).
        message: the error message when not ``ok``; on an ``ok`` run, the warning of a
            static-equilibrium cross-check that failed (``rest_mismatch_m`` is then NaN), else "".
        result: the final run (compensated when the case compensates).
        summary: metrics (see :meth:`SimulationResult.summary`, plus delta_st_m, delta_ss_m,
            static_final_error_m, rest_mismatch_m; peak_torque [N m] and saturated_fraction per
            actuator, the latter null without [limits]; control_rate_hz [Hz] of a sampled-data
            controller, null when continuous; limit_violations, the joints' position and velocity
            limit violations of :func:`joint_limit_violations` over every run, null when
            ``[limits] positions`` and ``velocities`` are "none"). The keys of
            :data:`HARDWARE_KEYS` are in every summary (null when absent or when the case failed).
        runs: every run of the procedure, by stage.
    """

    case: str
    status: Status
    message: str = ""
    result: SimulationResult | None = None
    summary: dict[str, object] = field(default_factory=dict)
    runs: dict[str, SimulationResult] = field(default_factory=dict)
    wall_s: float = 0.0

    def __post_init__(self) -> None:
        self.status = Status(self.status)
        for key in HARDWARE_KEYS:  # absent features (or a failed case) give nulls, not missing keys
            self.summary.setdefault(key, None)

    @property
    def expected(self) -> bool:
        """True when the case ended as it should (``ok``, or ``infeasible`` when marked so)."""
        return self.status.expected

    def __repr__(self) -> str:
        """One line: case, status, the errors, the runs by name (not their arrays)."""
        parts = [f"{self.case!r}", str(self.status)]
        for key, label in (("peak_error_m", "peak error"), ("final_error_m", "final error")):
            v = self.summary.get(key)
            if isinstance(v, float):
                parts.append(f"{label} {v:.3g} m")
        if self.message:
            parts.append(f"message {self.message[:200]!r}")
        parts.append(f"runs {sorted(self.runs)}, {self.wall_s:.1f} s")
        return f"Outcome({', '.join(parts)})"


def _rest_check(
    plant: FlexibleRobot, controller: ConstraintController, result: SimulationResult, summary: dict[str, object]
) -> str:
    """The cross-check of the simulated rest state against the closed loop's static equilibrium
    (:func:`closed_loop_equilibrium`): writes ``static_final_error_m`` and ``rest_mismatch_m``
    [m] into ``summary``. When the solve finds no equilibrium both are NaN and the reason is
    returned (a warning on an ``ok`` run: the simulation itself finished; "" when it agreed)."""
    try:
        if controller.config.augmented:  # integral action or adaptation: the rest with zero error
            _, _, d_static = augmented_equilibrium(plant, controller, q_guess=result.q[-1])
        else:
            _, d_static = closed_loop_equilibrium(plant, controller, q_guess=result.q[-1])
    except MicromacroError as e:
        summary["static_final_error_m"] = math.nan
        summary["rest_mismatch_m"] = math.nan
        return f"rest check: the static-equilibrium cross-check failed ({e}); the run itself finished"
    summary["static_final_error_m"] = float(np.linalg.norm(d_static))
    summary["rest_mismatch_m"] = float(np.linalg.norm(result.delta[-1] - d_static))
    return ""


def _limit_check(
    sc: Scenario, plant: FlexibleRobot, runs: dict[str, SimulationResult], summary: dict[str, object]
) -> str:
    """``[limits] positions`` / ``velocities`` over every run: writes ``limit_violations`` into
    ``summary`` (null when not checked) and returns the warning ("" when none).

    Raises:
        LimitExceeded: the first violation of a limit whose action is "stop"."""
    positions = sc.spec.limits.positions or "none"
    velocities = sc.spec.limits.velocities or "none"
    summary["limit_violations"] = None  # not checked
    if positions == "none" and velocities == "none":
        return ""
    found = [
        v
        for stage, r in runs.items()
        for v in joint_limit_violations(
            plant, r, positions=positions != "none", velocities=velocities != "none", run=stage
        )
    ]
    summary["limit_violations"] = found
    stops = [v for v in found if (positions if v["kind"] == "position" else velocities) == "stop"]
    if stops:
        first = min(stops, key=_time_of)
        raise LimitExceeded(
            f'{violation_message(first)} ([limits] {LIMIT_KEYS[str(first["kind"])]} = "stop")', time=_time_of(first)
        )
    if not found:
        return ""
    return "limits: " + violation_message(found[0]) + (f" and {len(found) - 1} more" if len(found) > 1 else "")


def run(scenario: Scenario | str, *, check_static: bool = True) -> Outcome:
    """Run a scenario's whole procedure; failures become an :class:`Outcome` with a status.

    Args:
        scenario: a :class:`Scenario`, a shipped case's name or a scenario file's path.
        check_static: cross-check the final rest state against a direct solve of the closed
            loop's static equilibrium (``rest_mismatch_m`` [m] in the summary). A cross-check
            that finds no equilibrium never changes the status: the metrics stay, the two
            cross-check values are NaN and :attr:`Outcome.message` says why.
    """
    sc = Scenario.load(scenario) if isinstance(scenario, str) else scenario
    if sc.kind != "constraint":  # the plant under another controller: one run (open_scenarios)
        return Outcome(*run_open(sc))
    start = time.perf_counter()
    spec = sc.spec
    expect = spec.expect
    rest = spec.rest
    settle = DEFAULT_SETTLE if rest.settle is None else rest.settle
    rest_velocity = DEFAULT_REST_VELOCITY if rest.velocity is None else rest.velocity
    max_settle = DEFAULT_MAX_SETTLE if rest.max_settle is None else rest.max_settle
    options: dict[str, object] = {
        "output_dt": sc.output_dt(),  # [s] (the simulator's default too)
        **({"max_holds": sc.budget("max_holds")} if spec.budget.max_holds is not None else {}),
        **sc.integrator(),
        **({"frames": sc.frames()} if sc.frames() else {}),
    }
    try:
        plant, _, controller = sc.build()
        comp_kind = spec.compensation
        summary: dict[str, object] = {}
        if comp_kind in ("none", "integral", "adaptive"):  # one maneuver: the controller's own law
            result = run_to_rest(
                plant, controller, settle=settle, rest_velocity=rest_velocity, max_settle=max_settle, **options
            )
            runs = {"uncompensated" if comp_kind == "none" else comp_kind: result}
            final_ctrl = controller
            states = result.metadata.get("controller_states")
            if comp_kind == "adaptive" and isinstance(states, dict):
                summary["payload_mass_final_kg"] = states["payload_mass_final_kg"]
            if comp_kind == "integral":  # the integral term at the final rest: M' ki z, the G of (17)
                g_int = integral_term(controller, result)
                result.metadata["compensation"] = {"procedure": comp_kind, "G_equivalent": g_int.tolist()}
            elif comp_kind == "adaptive":
                result.metadata["compensation"] = {"procedure": comp_kind}
        else:
            stages = 1 if comp_kind == "delta_st" else 2
            comp = compensate(
                plant, controller, stages=stages, settle=settle, rest_velocity=rest_velocity, max_settle=max_settle,
                **options,
            )  # fmt: skip
            runs = comp.runs
            result = runs["G1"] if comp_kind == "delta_st" else runs["G2"]
            G = comp.G1 if comp_kind == "delta_st" or comp.G2 is None else comp.G2
            final_ctrl = controller.with_G(G)
            summary["delta_st_m"] = float(np.linalg.norm(comp.delta_st))
            if comp.delta_ss is not None:
                summary["delta_ss_m"] = float(np.linalg.norm(comp.delta_ss))
            result.metadata["compensation"] = {
                "procedure": comp_kind,
                "delta_st": comp.delta_st.tolist(),
                "delta_ss": None if comp.delta_ss is None else comp.delta_ss.tolist(),
                "G1": comp.G1.tolist(),
                "G2": None if comp.G2 is None else comp.G2.tolist(),
            }
        summary = {**result.summary(), **summary}
        summary["maneuvers"] = len(runs)  # the maneuvers the procedure ran (MANEUVERS)
        summary["start_error_m"] = float(result.error[int(np.argmin(np.abs(result.t)))])  # the rest error at t = 0
        summary["control_rate_hz"] = result.metadata.get("control_rate_hz")  # [Hz]; None: continuous
        poles = result.metadata.get("closed_loop_poles")
        if isinstance(poles, dict):  # the loop linearised at rest before the motion [1/s]
            summary["fastest_pole_1_per_s"] = float(poles["fastest_real_1_per_s"])
        warning = _rest_check(plant, final_ctrl, result, summary) if check_static else ""
        note = _limit_check(sc, plant, runs, summary)
        if note:
            warning = f"{warning}; {note}" if warning else note
        result.metadata["scenario"] = {"name": sc.name, "source": str(sc.source), "data": sc.data}
        wall = time.perf_counter() - start
        summary["wall_s"] = wall
        if expect == Status.INFEASIBLE:
            return Outcome(
                sc.name,
                Status.ERROR,
                "the case is marked infeasible but ran to completion",
                result,
                summary,
                runs,
                wall,
            )
        return Outcome(sc.name, Status.OK, warning, result, summary, runs, wall)
    except OutOfReach as e:
        status = Status.INFEASIBLE if expect == Status.INFEASIBLE else Status.OUT_OF_REACH
        return Outcome(sc.name, status, str(e), wall_s=time.perf_counter() - start)
    except SingularPartition as e:
        return Outcome(sc.name, Status.SINGULAR, str(e), wall_s=time.perf_counter() - start)
    except NotAtRest as e:
        return Outcome(sc.name, Status.UNSETTLED, str(e), wall_s=time.perf_counter() - start)
    except LimitExceeded as e:
        return Outcome(sc.name, Status.LIMIT, str(e), wall_s=time.perf_counter() - start)
    except SimulationError as e:
        # diverged only when the loop found its state growing without bound (Diverged); a failed
        # or stalled integration of a finite state is an error (its message says why)
        status = Status.DIVERGED if isinstance(e, Diverged) else Status.ERROR
        return Outcome(sc.name, status, str(e), wall_s=time.perf_counter() - start)
    except MicromacroError as e:
        return Outcome(sc.name, Status.ERROR, str(e), wall_s=time.perf_counter() - start)
