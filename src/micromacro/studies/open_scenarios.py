"""Scenarios of the plant under a controller other than the paper's: ``[controller] kind``.

``kind = "constraint"`` (the default) is the paper's controller and procedure
(:func:`micromacro.studies.scenarios.run`). The other kinds run the plant (``[nominal]`` with
``[plant]``'s changes, built as for the paper's cases) once, from ``[start]`` to ``[run] t_final``:

- ``"none"``: zero torque, the free response;
- ``"pd"``: a joint PD (:class:`~micromacro.control.pd.JointPD`): ``joint_kp`` [N m/rad] and
  ``joint_kd`` [N m s/rad] (one number or ``{joint = value}``), ``setpoint_deg = {joint = deg}``;
- ``"open-loop"``: ``times = [...]`` [s] and ``torques = {joint = [...]}`` [N m] (one value per
  time; actuators not named apply none), linear in time;
- ``"prescribed"``: ``motion = {joint = {profile = "spin-up", rate = 6.0, ramp_time = 15.0}}``
  (:class:`~micromacro.control.prescribed.SpinUp`: rate [rad/s], ramp_time [s]) or
  ``{joint = {times = [...], positions_deg = [...]}}`` (a table, splined).

``[start]``: ``state = "rest"`` (at rest at ``initial_deg = {joint = deg}``, the links straight;
the default) or ``"static-equilibrium"`` (at rest with the links at their static sag there, under
gravity when ``[start] gravity = true`` even if the plant runs without: a release). ``[run]``:
``t_final`` [s] (required), ``output_dt`` [s] (default 0.01). ``[output] frames = [...]``: the
frames whose world position and velocity the result records (any kind).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from ..control.open_loop import OpenLoopTorques
from ..control.pd import JointPD
from ..control.prescribed import PrescribedMotion, SpinUp
from ..control.protocol import TorqueController
from ..control.zero import ZeroTorque
from ..exceptions import Diverged, MicromacroError, ScenarioError, SimulationError
from ..model.robot import FlexibleRobot
from ..results.status import Status
from ..validate import as_bool, as_choice, as_float, as_float_map, as_floats, shown

if TYPE_CHECKING:
    from ..results.result import SimulationResult
    from .scenario.scenario import Scenario

KINDS = ("constraint", "none", "pd", "open-loop", "prescribed")
KIND_KEYS: dict[str, tuple[str, ...]] = {  # the [controller] keys of each kind besides ``kind``
    "none": (),
    "pd": ("joint_kp", "joint_kd", "setpoint_deg"),
    "open-loop": ("times", "torques"),
    "prescribed": ("motion",),
}
OPEN_KEYS = tuple(dict.fromkeys(k for keys in KIND_KEYS.values() for k in keys))
START_STATES = ("rest", "static-equilibrium")
PROFILES = ("spin-up",)
DEFAULT_OUTPUT_DT = 0.01  # [s]


def _table(data: Mapping[str, object], name: str) -> dict[str, object]:
    """The section ``name`` of a scenario's TOML content (empty when absent)."""
    value = data.get(name)
    return {str(k): v for k, v in value.items()} if isinstance(value, Mapping) else {}


def kind_of(data: Mapping[str, object]) -> str:
    """The scenario's ``[controller] kind`` (default "constraint"), checked."""
    ctrl = data.get("controller") or {}
    value = ctrl.get("kind", "constraint") if isinstance(ctrl, dict) else "constraint"
    return as_choice(value, "[controller] kind", KINDS)


def check_open(data: Mapping[str, object], source: object) -> None:
    """The checks of a scenario (its TOML content ``data``, its file ``source``) of another kind
    than "constraint": no paper-only settings, the kind's own keys, ``[run] t_final``
    (:class:`ScenarioError`, one line naming the key)."""
    src = str(source)
    kind = kind_of(data)
    ctrl = _table(data, "controller")
    allowed = {"kind", *KIND_KEYS[kind]}
    extra = [k for k in ctrl if k not in allowed]
    if extra:
        raise ScenarioError(
            f"{src}: [controller] {extra[0]} is not a setting of kind = {kind!r}; its settings: "
            f"{', '.join(sorted(allowed))}",
            scenario=src,
            key=f"controller.{extra[0]}",
        )
    for key, what in (("path", "[path]"), ("rest", "[rest]"), ("limits", "[limits]"), ("sensors", "[sensors]")):
        if key in data:
            raise ScenarioError(
                f'{src}: {what} is for the paper\'s controller (kind = "constraint"); kind = {kind!r} runs the plant '
                "once over [run] t_final",
                scenario=src,
                key=key,
            )
    if data.get("compensation", "none") != "none":
        raise ScenarioError(
            f'{src}: compensation = {data["compensation"]!r} needs kind = "constraint"',
            scenario=src,
            key="compensation",
        )
    run = _table(data, "run")
    if "t_final" not in run:
        raise ScenarioError(
            f"{src}: kind = {kind!r} needs [run] t_final [s] (the end of the run)", scenario=src, key="run.t_final"
        )
    if kind == "prescribed" and "motion" not in ctrl:
        raise ScenarioError(
            f'{src}: kind = "prescribed" needs [controller] motion = {{joint = {{profile = "spin-up", rate = ..., '
            "ramp_time = ...}} or {joint = {times = [...], positions_deg = [...]}}",
            scenario=src,
            key="controller.motion",
        )
    if kind == "open-loop" and ("times" not in ctrl or "torques" not in ctrl):
        raise ScenarioError(
            f'{src}: kind = "open-loop" needs [controller] times = [...] [s] and torques = {{joint = [...]}} [N m]',
            scenario=src,
            key="controller.times",
        )
    if kind == "pd" and ("joint_kp" not in ctrl or "joint_kd" not in ctrl):
        raise ScenarioError(
            f'{src}: kind = "pd" needs [controller] joint_kp [N m/rad] and joint_kd [N m s/rad]',
            scenario=src,
            key="controller.joint_kp",
        )


def _gain(value: object, where: str) -> object:
    if isinstance(value, dict):
        return as_float_map(value, where, lo=0.0, unit="[N m/rad]")
    return as_float(value, where, lo=0.0)


def _motion(joint: str, spec: object, where: str) -> object:
    if not isinstance(spec, dict):
        raise ScenarioError(f"{where}.{joint} must be a table, got {shown(spec)}", key=f"controller.motion.{joint}")
    if "profile" in spec:
        profile = as_choice(spec["profile"], f"{where}.{joint} profile", PROFILES)
        unknown = [k for k in spec if k not in ("profile", "rate", "ramp_time")]
        if unknown or "rate" not in spec or "ramp_time" not in spec:
            raise ScenarioError(
                f'{where}.{joint}: profile = "{profile}" takes rate [rad/s] and ramp_time [s]'
                + (f", not {unknown[0]}" if unknown else ""),
                key=f"controller.motion.{joint}",
            )
        rate = as_float(spec["rate"], f"{where}.{joint} rate", unit="[rad/s]")
        ramp = as_float(spec["ramp_time"], f"{where}.{joint} ramp_time", lo=0.0, lo_open=True, unit="[s]")
        return SpinUp(rate, ramp)
    if "times" in spec and "positions_deg" in spec:
        times = as_floats(spec["times"], f"{where}.{joint} times")
        pos = as_floats(spec["positions_deg"], f"{where}.{joint} positions_deg", length=len(times))
        return (np.asarray(times), np.radians(pos))
    raise ScenarioError(
        f'{where}.{joint} must give profile = "spin-up" (rate, ramp_time) or times and positions_deg',
        key=f"controller.motion.{joint}",
    )


def controller(sc: Scenario, robot: FlexibleRobot) -> TorqueController:
    """The ``[controller]`` of kind other than "constraint", built for ``robot``."""
    kind = kind_of(sc.data)
    ctrl = _table(sc.data, "controller")
    if kind == "none":
        return ZeroTorque(robot)
    if kind == "pd":
        kp = _gain(ctrl["joint_kp"], "[controller] joint_kp")
        kd = _gain(ctrl["joint_kd"], "[controller] joint_kd")
        deg = ctrl.get("setpoint_deg")
        setpoint = None
        if deg is not None:
            setpoint = {k: math.radians(v) for k, v in as_float_map(deg, "[controller] setpoint_deg").items()}
        return JointPD(robot, kp, kd, setpoint=setpoint)
    if kind == "open-loop":
        times = as_floats(ctrl["times"], "[controller] times")
        table = ctrl["torques"]
        if not isinstance(table, dict):
            raise ScenarioError(
                f"[controller] torques must be a table {{joint = [...]}}, got {shown(table)}", key="controller.torques"
            )
        torques = np.zeros((len(times), len(robot.actuator_names)))
        for name, column in table.items():
            if name not in robot.actuator_names:
                raise ScenarioError(
                    f"[controller] torques: {name!r} is not an actuator; the actuators: "
                    f"{', '.join(robot.actuator_names)}",
                    key="controller.torques",
                )
            torques[:, robot.actuator_names.index(name)] = as_floats(
                column, f"[controller] torques.{name}", length=len(times)
            )
        return OpenLoopTorques(robot, times, torques)
    motion = ctrl["motion"]
    if not isinstance(motion, dict) or not motion:
        raise ScenarioError("[controller] motion must be a table {joint = {...}}", key="controller.motion")
    return PrescribedMotion(robot, {j: _motion(j, s, "[controller] motion") for j, s in motion.items()})


def start_state(sc: Scenario, plant: FlexibleRobot, ctrl: TorqueController) -> np.ndarray:
    """x0 = [q; q'] of ``[start]``: at rest at ``initial_deg`` (the prescribed joints at their
    motion at t = 0), the links straight or at their static sag."""
    start = _table(sc.data, "start")
    unknown = [k for k in start if k not in ("state", "gravity", "initial_deg")]
    if unknown:
        raise ScenarioError(
            f"[start] {unknown[0]} is not a setting; valid: state, gravity, initial_deg", key=f"start.{unknown[0]}"
        )
    state = as_choice(start.get("state", "rest"), "[start] state", START_STATES)
    q = plant.neutral()
    for joint, deg in as_float_map(start.get("initial_deg", {}), "[start] initial_deg", unit="[deg]").items():
        if joint not in plant.rigid_joints:
            raise ScenarioError(
                f"[start] initial_deg: {joint!r} is not a joint; the joints: {', '.join(plant.rigid_joints) or 'none'}",
                key="start.initial_deg",
            )
        q[plant.coordinate_names.index(joint)] = math.radians(deg)
    v = np.zeros(plant.nq)
    presc = ctrl if isinstance(ctrl, PrescribedMotion) else None
    if presc is not None:
        k = len(presc.joints)
        qp, vp, ap = np.zeros(k), np.zeros(k), np.zeros(k)
        presc.evaluate(0.0, qp, vp, ap)
        q[presc.index], v[presc.index] = qp, vp
    if state == "static-equilibrium":
        gravity = as_bool(start.get("gravity", plant.gravity_enabled), "[start] gravity")
        loaded = plant if gravity == plant.gravity_enabled else plant.with_parameters(gravity=gravity)
        q = loaded.static_equilibrium(q)
    return np.concatenate([q, v])


def run_open(
    sc: Scenario,
) -> tuple[str, Status, str, SimulationResult | None, dict[str, object], dict[str, SimulationResult], float]:
    """Run a scenario of kind other than "constraint": the fields of its
    :class:`~micromacro.studies.scenarios.Outcome` (case, status, message, result, summary, runs,
    wall time [s])."""
    from ..simulation.integrate import simulate

    name = sc.name
    start = time.perf_counter()
    try:
        nominal = sc.nominal_robot()
        plant = sc.plant_robot(nominal)
        ctrl = controller(sc, plant)
        x0 = start_state(sc, plant, ctrl)
        run = _table(sc.data, "run")
        t_final = as_float(run["t_final"], "[run] t_final", lo=0.0, lo_open=True, unit="[s]")
        output_dt = as_float(run.get("output_dt", DEFAULT_OUTPUT_DT), "[run] output_dt", lo=0.0, lo_open=True)
        result = simulate(
            plant,
            ctrl,
            t_final=t_final,
            x0=x0,
            output_dt=output_dt,
            frames=sc.frames(),
            **sc.integrator(),
        )
        result.metadata["scenario"] = {"name": name, "source": str(sc.source), "data": sc.data}
        summary = {**result.summary(), "maneuvers": 1, "control_rate_hz": None, "kind": ctrl.kind}
        integrator = result.metadata["integrator"]
        if isinstance(integrator, Mapping):
            summary["evaluations"] = integrator["rhs_evaluations"]
            summary["method"] = integrator["method"]
        wall = time.perf_counter() - start
        summary["wall_s"] = wall
        return name, Status.OK, "", result, summary, {"run": result}, wall
    except SimulationError as e:
        status = Status.DIVERGED if isinstance(e, Diverged) else Status.ERROR
        return name, status, str(e), None, {}, {}, time.perf_counter() - start
    except MicromacroError as e:
        return name, Status.ERROR, str(e), None, {}, {}, time.perf_counter() - start
