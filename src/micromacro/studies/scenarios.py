"""Scenarios: the paper's cases as data files (``models/<case>.toml``), and running them.

A scenario names the robot file, the actual plant's parameters (relative to the nominal model),
the controller's gains, the path, the compensation procedure and the integrator. Copy one of the
shipped files, edit it, and pass its path wherever a case name is accepted.

Parameters a sweep can vary (:data:`Scenario.parameter_names`): ``payload_mass`` [kg] (the mass
of ``[plant] payload_link``, default ``payload``, offered when the robot has that link),
``<link>_mass`` [kg] of every link, ``<link>_length`` [m] and ``<link>_EI`` [N m^2] of the
actual plant, ``damping`` [-] (every flexible link's modal damping ratio), the error gains
``kp`` [1/s^2], ``kv`` [1/s], the macro gains ``macro_kp``, ``macro_kd``, the path's
``motion_time`` [s] (w = pi / motion_time) and the torque limits' ``torque_scale`` [-] (of
``[limits]``).

``armature = {joint1 = 0.05}`` (rotor inertia reflected to the joint side [kg m^2], per rigid
joint) may be under ``[nominal]`` (the controller's model) and under ``[plant]``; the plant
starts from the nominal model, so a nominal armature is the plant's too unless ``[plant]`` names
that joint.

``[plant]`` may also give the actual robot its own structure (docs/converged-plant.md):
``structure = "converged"`` (clamped-mass modes, the default segments: every mode's frequency
within 0.5 % of converged; :data:`micromacro.model.robot.CONVERGED_STRUCTURE`) and / or ``modes``,
``shape``, ``segments`` (one value, or a table link = value), with ``elastic_measurement`` =
``"tip"`` (the default when the structures differ), ``"strain"`` (with ``strain_stations = {link =
[x1, ...]}`` [m] from the link's root) or ``"exact"`` (equal structures only): how the controller,
which keeps ``[nominal]``'s model, gets its elastic coordinates from the plant.

What differs between robots (docs/stock-arms.md): ``[nominal] locked_joints = {joint = value}``
[rad or m] (a reduced model; gripper joints are locked by default, ``lock_grippers = false``
keeps them), ``[nominal] end_effector`` (a frame, or ``{link, xyz, name}``: a new frame at
``xyz`` [m] of ``link``), ``[controller] initial_deg = {joint = deg}`` (the start pose, within the
joint limits), ``[path] relative = true`` (``start``, ``end``, ``centre`` are offsets [m] from
the end-effector at the start pose). Not given, they are derived from the robot
(:meth:`Scenario.controller_config`, :meth:`Scenario.path`): the constraint joints are the last p
actuated joints, the micro posture the best of a reach-margin scan, an arc without ``radius``
passes through the start point about the base.

``[controller] kind``: ``"constraint"`` (the default: the paper's controller and everything above)
or another controller run on the plant once, ``"none"`` (the free response), ``"pd"``,
``"open-loop"`` or ``"prescribed"``, with ``[start]`` (the initial state), ``[run]`` (``t_final``,
``output_dt``) and the kind's own ``[controller]`` keys: :mod:`micromacro.studies.open_scenarios`.
``[output] frames = [...]`` (any kind): the frames whose world position and velocity the result
records.

``[limits]``: ``torque = "none"`` (the default: no limits), ``"urdf"`` (the actuated joints'
``<limit effort>``) or a table ``{joint1 = 500.0, ...}`` [N m] (actuators not named: unlimited);
``torque_scale`` [-] multiplies them (default 1). The actuators' torques tau = [U; C] are clamped to
the limits after the law (:func:`micromacro.control.law.saturate`).
"""

from __future__ import annotations

import copy
import importlib.resources
import math
import time
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numpy as np

from ..control import law
from ..control.config import SENSOR_KEYS, SensorConfig, check_setting
from ..control.controller import ConstraintController, ControllerConfig, ErrorGains
from ..control.macro import MacroGains
from ..control.paths import ArcPath, LinePath, Path
from ..exceptions import (
    ControlError,
    Diverged,
    LimitExceeded,
    LinkNotFound,
    MicromacroError,
    NotAtRest,
    OutOfReach,
    ParameterError,
    ScenarioError,
    SimulationError,
    SingularPartition,
)
from ..model.base import BASES
from ..model.expand import MAX_SEGMENT_JOINTS
from ..model.measurement import KINDS as MEASUREMENT_KINDS
from ..model.modes import SHAPES
from ..model.robot import CONVERGED_STRUCTURE, FlexibleRobot, load_robot
from ..model.urdf import parse_urdf, read_flexible
from ..results.result import SimulationResult
from ..results.status import Status
from ..simulation.equilibrium import augmented_equilibrium
from ..simulation.integrate import (
    MAX_HOLDS,
    METHODS,  # [integrator] method: the compiled Radau, scipy's solve_ivp methods
    check_holds,
)
from ..validate import as_bool, as_choice, as_float, as_float_map, as_floats, as_int, as_names, is_number, shown
from .compensation import (
    DEFAULT_MAX_SETTLE,
    DEFAULT_REST_VELOCITY,
    DEFAULT_SETTLE,
    closed_loop_equilibrium,
    compensate,
    integral_term,
    run_to_rest,
)
from .open_scenarios import DEFAULT_OUTPUT_DT, KINDS, OPEN_KEYS, check_open, kind_of, run_open

COMPENSATIONS = ("none", "delta_st", "delta_st+delta_ss", "integral", "adaptive")
# maneuvers each procedure runs (the summary counts them: len(Outcome.runs)): the paper's (18)
# needs the uncompensated run first, (19) one more
MANEUVERS = {"none": 1, "delta_st": 2, "delta_st+delta_ss": 3, "integral": 1, "adaptive": 1}
DEFAULT_INTEGRAL_TIME_CONSTANT = 0.1  # [s] the triple pole of (14i) when a scenario gives no gains
DEFAULT_ADAPTIVE_GAIN = 20.0  # gamma of (A3) when a scenario gives none (docs/compensation.md)
DEFAULT_ADAPTIVE_PARAMETERS = ("payload_mass", "payload_com")
# the floating base (issue 27, model/base.py, docs/space.md): [nominal] and [plant] keys
BASE_KEYS = ("base", "base_mass", "base_inertia", "base_actuators", "falling")
# every key a scenario file may have, by section ("" is the top level)
KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "description", "robot", "compensation", "expect"),
    "nominal": (
        "gravity",
        "modes",
        "shape",
        "segments",
        "armature",
        "locked_joints",
        "lock_grippers",
        "end_effector",
        *BASE_KEYS,
    ),
    "plant": (
        *BASE_KEYS,
        "gravity",
        "payload_mass",
        "payload_link",
        "masses",
        "lengths",
        "EI",
        "damping",
        "armature",
        "structure",
        "modes",
        "shape",
        "segments",
        "elastic_measurement",
        "strain_stations",
    ),
    "path": ("type", "w_over_pi", "radius", "theta_f_deg", "phi0_deg", "centre", "start", "end", "relative"),
    "controller": (
        "kp",
        "kv",
        "macro_kp",
        "macro_kd",
        "constraint_joints",
        "micro_angles_deg",
        "initial_deg",
        "axes",
        "measurement",
        "sag_correction",
        "singularity_ratio",
        "reference_grid",
        "rate_hz",
        "delay_s",
        "integral_time_constant",
        "ki",
        "adaptive_parameters",
        "adaptive_gain",
        "adaptive_filter",
        "adaptive_min_mass",
        "kind",  # the controller (studies/open_scenarios.py: the other kinds' keys follow)
        *OPEN_KEYS,
    ),
    "integrator": ("method", "rtol", "atol"),
    "rest": ("settle", "velocity", "max_settle"),
    "limits": ("torque", "torque_scale", "positions", "velocities"),
    "sensors": SENSOR_KEYS,
    "start": ("state", "gravity", "initial_deg"),  # kinds other than "constraint" (open_scenarios)
    "run": ("t_final", "output_dt"),
    "output": ("frames",),
    "budget": ("max_holds", "max_reference_grid", "max_output_samples", "max_segment_joints"),
}
# the work budgets a scenario is checked against before any work ([budget] overrides each; docs/cli.md)
MAX_REFERENCE_GRID = 10_000  # [intervals] of the rigid reference's grid: one solve per point (~1 ms, paper arm)
MAX_OUTPUT_SAMPLES = 1_000_000  # [samples] of one run's output (~300 B each on the paper arm: ~300 MB)
BUDGETS = {  # [budget] key -> its default (holds [control samples], grid [intervals], samples, segment joints)
    "max_holds": MAX_HOLDS,
    "max_reference_grid": MAX_REFERENCE_GRID,
    "max_output_samples": MAX_OUTPUT_SAMPLES,
    "max_segment_joints": MAX_SEGMENT_JOINTS,
}
# [plant] structure: the nominal model's own links, or the converged plant (FlexibleRobot.converged:
# clamped-mass modes, the default segments' 0.5 % accuracy); modes / shape / segments override either
STRUCTURES = ("nominal", "converged")
SAMPLED_PARAMETERS = ("rate_hz", "delay_s")  # sweep parameters of [controller]
SENSOR_PARAMETERS = tuple(k for k in SENSOR_KEYS if k.endswith("_noise"))  # sweep parameters of [sensors]
JOINT_LIMIT_ACTIONS = ("none", "warn", "stop")  # [limits] positions / velocities
LIMIT_KEYS = {"position": "positions", "velocity": "velocities"}  # a violation's kind -> its [limits] key
# the hardware keys of every case's summary (null when the feature is absent or the case failed)
HARDWARE_KEYS = ("control_rate_hz", "peak_torque", "saturated_fraction", "limit_violations")
TORQUE_SOURCES = ("none", "urdf")  # [limits] torque: no limits, the URDF's efforts, or a table [N m]
EXPECTATIONS = (Status.OK, Status.INFEASIBLE)  # what a scenario file may expect (``expect = ...``)
# the settings of [controller] that are ControllerConfig's own (checked there): scenario key -> setting
CONTROLLER_SETTINGS = {
    "kp": "error_gains.kp",
    "kv": "error_gains.kv",
    "macro_kp": "macro_gains.kp",
    "macro_kd": "macro_gains.kd",
    "constraint_joints": "constraint_joints",
    "axes": "axes",
    "measurement": "measurement",
    "sag_correction": "sag_correction",
    "singularity_ratio": "singularity_ratio",
    "reference_grid": "reference_grid",
    "rate_hz": "rate_hz",
    "delay_s": "delay_s",
    "ki": "integral_gain",
    "adaptive_parameters": "adaptive_parameters",
    "adaptive_gain": "adaptive_gain",
    "adaptive_filter": "adaptive_filter",
    "adaptive_min_mass": "adaptive_min_mass",
}
_REFERENCE_GRID = ControllerConfig.__dataclass_fields__["reference_grid"].default  # [intervals] the default
# the [controller] keys each new compensation reads: refused with the others
INTEGRAL_KEYS = ("integral_time_constant", "ki")
ADAPTIVE_KEYS = ("adaptive_parameters", "adaptive_gain", "adaptive_filter", "adaptive_min_mass")


def _per_link(value: object, where: str, check: Callable[[object, str], object], *, table_only: bool = False) -> object:
    """One value for every flexible link, or a table link -> value, each checked by ``check``."""
    if isinstance(value, dict):
        return {str(k): check(v, f"{where}.{k}") for k, v in value.items()}
    if table_only:
        raise ParameterError(f"{where} must be a table link = value, got {shown(value)}", name=where, value=value)
    return check(value, where)


def _text(value: object, where: str) -> str:
    if isinstance(value, str):
        return value
    raise ParameterError(f"{where} must be a string, got {shown(value)}", name=where, value=value)


def _atol(value: object, where: str) -> float | tuple[float, float]:
    if isinstance(value, list | tuple):
        pair = as_floats(value, where, length=2, lo=0.0, lo_open=True, unit="[positions, rates]")
        return (pair[0], pair[1])
    try:
        return as_float(value, where, lo=0.0, lo_open=True)
    except ParameterError:
        raise ParameterError(
            f"{where} must be a number > 0 or a list of two (positions [rad, m], rates [rad/s, m/s]), "
            f"got {shown(value)}",
            name=where,
            value=value,
        ) from None


def _torque_limits(value: object, where: str) -> str | dict[str, float]:
    """``[limits] torque``: "none", "urdf" or a table joint = limit (each a finite number > 0 [N m])."""
    if isinstance(value, str):
        return as_choice(value, where, TORQUE_SOURCES)
    if isinstance(value, dict):
        return as_float_map(value, where, lo=0.0, lo_open=True, unit="[N m]")
    raise ParameterError(
        f'{where} must be "none", "urdf" or a table joint = limit [N m] (each > 0), got {shown(value)}',
        name=where,
        value=value,
    )


def _frames(value: object, where: str) -> list[str]:
    """A list of frame names (each checked against the robot when the run starts)."""
    if isinstance(value, list) and all(isinstance(v, str) and v for v in value):
        return list(value)
    raise ParameterError(f"{where} must be a list of frame names, got {shown(value)}", name=where, value=value)


def _end_effector(value: object, where: str) -> str | dict[str, object]:
    """``[nominal] end_effector``: a frame's name, or a table {link, xyz, name} (a new frame)."""
    if isinstance(value, str) and value:
        return value
    if isinstance(value, dict) and set(value) <= {"link", "xyz", "name"} and isinstance(value.get("link"), str):
        out: dict[str, object] = {"link": value["link"]}
        if "xyz" in value:
            out["xyz"] = as_floats(value["xyz"], f"{where} xyz", length=3, unit="[m]")
        if "name" in value:
            out["name"] = _text(value["name"], f"{where} name")
        return out
    raise ParameterError(
        f'{where} must be a frame name or a table {{link = "LINK", xyz = [x, y, z], name = "NAME"}} '
        f"(a new frame at xyz [m] of LINK; name optional, default end_effector), got {shown(value)}",
        name=where,
        value=value,
    )


def _base_inertia(value: object, where: str) -> float | list[float]:
    """A floating base's inertia [kg m^2]: one number (planar) or a list of 3 or 6 (model/base.py)."""
    if is_number(value):
        return as_float(value, where, lo=0.0, lo_open=True, unit="[kg m^2]")
    values = list(as_floats(value, where, unit="[kg m^2]"))
    if len(values) not in (3, 6):
        raise ParameterError(
            f"{where} must be one number (a planar base) or a list of 3 (principal) or 6 (ixx, ixy, ixz, iyy, iyz, "
            f"izz) [kg m^2], got {len(values)} values",
            name=where,
            value=value,
        )
    return values


def _base_actuators(value: object, where: str) -> str | list[str]:
    """A free-flying base's actuators: "attitude", "all", a base coordinate or a list of them
    (the names checked against the base's coordinates when the robot is built)."""
    if isinstance(value, str):
        return value
    return list(as_names(value, where, example='["base_theta"]'))


def _in_budget(message: str, key: str) -> str:
    """A budget's message as a scenario gives it: "raise KEY" -> "raise [budget] KEY"."""
    return message.replace(f"raise {key}", f"raise [budget] {key}")


def _where(key: str) -> str:
    """A scenario key as the messages write it: "plant.masses" -> "[plant] masses", "plant" -> "[plant]"."""
    section, _, name = key.partition(".")
    return f"[{section}] {name}" if name else f"[{section}]"


def urdf_efforts(robot: FlexibleRobot) -> dict[str, float]:
    """The ``<limit effort>`` [N m] of the robot's actuated joints (its actuators), from its URDF.

    Raises:
        ParameterError: one line naming the first actuated joint with no, a zero or a bad effort.
    """
    joints = {j.get("name"): j for j in parse_urdf(robot.source_xml).getroot().findall("joint")}
    out: dict[str, float] = {}
    for name in robot.actuator_names:
        joint = joints.get(name)
        limit = joint.find("limit") if joint is not None else None
        text = limit.get("effort") if limit is not None else None
        try:
            effort = float(text) if text is not None else 0.0
        except ValueError:
            effort = math.nan
        if not (effort > 0 and math.isfinite(effort)):
            raise ParameterError(
                f'[limits] torque = "urdf": actuated joint {name!r} has no positive finite <limit effort> in '
                f"the URDF (got {text!r}); give the limits as a table joint = limit [N m]",
                name="[limits] torque",
                value=text,
            )
        out[name] = effort
    return out


def _sensor_value(key: str) -> Callable[[object, str], object]:
    def check(value: object, where: str) -> object:
        return getattr(SensorConfig.from_value({key: value}, "[sensors]"), key)

    return check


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


def joint_limit_violations(
    robot: FlexibleRobot, result: SimulationResult, *, positions: bool = True, velocities: bool = True, run: str = ""
) -> list[dict[str, object]]:
    """The first output sample of ``result`` at which each rigid joint leaves its URDF position
    range or exceeds its velocity limit (:func:`urdf_joint_limits`): one entry per joint and
    kind, in time order, each {"joint", "kind" ("position" | "velocity"), "time_s", "value",
    "limit", "run"} [rad, rad/s]; checked at the output samples (every ``output_dt``)."""
    found: list[dict[str, object]] = []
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
    return sorted(found, key=lambda e: e["time_s"])  # type: ignore[arg-type, return-value]


def violation_message(v: dict[str, object]) -> str:
    """One line naming a violation's joint, kind, time, value and limit."""
    unit = "rad" if v["kind"] == "position" else "rad/s"
    run = f" ({v['run']} run)" if v.get("run") else ""
    return (
        f"joint {v['joint']!r} {v['kind']} {v['value']:.4g} {unit} beyond its URDF limit {v['limit']:.4g} {unit} "
        f"at t = {v['time_s']:.3f} s{run}"
    )


def _controller_value(key: str) -> Callable[[object, str], object]:
    def check(value: object, where: str) -> object:
        try:
            return check_setting(CONTROLLER_SETTINGS[key], value, where)
        except ControlError as e:
            raise ParameterError(str(e), name=where, value=value) from None

    return check


# the type and valid values of every value a scenario file may hold (section, key) -> check
# (each returns the value normalised or raises ParameterError naming "[section] key")
CHECKS: dict[tuple[str, str], Callable[[object, str], object]] = {
    ("", "description"): _text,
    ("", "robot"): _text,
    ("", "compensation"): lambda v, w: as_choice(v, w, COMPENSATIONS),
    ("", "expect"): lambda v, w: as_choice(v, w, EXPECTATIONS),
    ("nominal", "gravity"): as_bool,
    ("nominal", "modes"): lambda v, w: as_int(v, w, lo=1),
    ("nominal", "shape"): lambda v, w: as_choice(v, w, SHAPES),
    ("nominal", "segments"): lambda v, w: as_int(v, w, lo=1),
    ("nominal", "armature"): lambda v, w: as_float_map(v, w, lo=0.0, unit="[kg m^2]"),
    ("nominal", "locked_joints"): lambda v, w: as_float_map(v, w, unit="[rad or m]"),
    ("nominal", "lock_grippers"): as_bool,
    ("nominal", "end_effector"): _end_effector,
    **{(section, "base"): (lambda v, w: as_choice(v, w, BASES)) for section in ("nominal", "plant")},
    **{
        (section, "base_mass"): (lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[kg]"))
        for section in ("nominal", "plant")
    },
    **{(section, "base_inertia"): _base_inertia for section in ("nominal", "plant")},
    **{(section, "base_actuators"): _base_actuators for section in ("nominal", "plant")},
    **{(section, "falling"): as_bool for section in ("nominal", "plant")},
    ("plant", "payload_link"): _text,
    ("plant", "gravity"): as_bool,
    ("plant", "payload_mass"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[kg]"),
    ("plant", "masses"): lambda v, w: as_float_map(v, w, lo=0.0, lo_open=True, unit="[kg]"),
    ("plant", "lengths"): lambda v, w: as_float_map(v, w, lo=0.0, lo_open=True, unit="[m]"),
    ("plant", "EI"): lambda v, w: as_float_map(v, w, lo=0.0, lo_open=True, unit="[N m^2]"),
    ("plant", "damping"): lambda v, w: as_float(v, w, lo=0.0, unit="[-]"),
    ("plant", "armature"): lambda v, w: as_float_map(v, w, lo=0.0, unit="[kg m^2]"),
    ("plant", "structure"): lambda v, w: as_choice(v, w, STRUCTURES),
    ("plant", "modes"): lambda v, w: _per_link(v, w, lambda x, ww: as_int(x, ww, lo=1)),
    ("plant", "shape"): lambda v, w: _per_link(v, w, lambda x, ww: as_choice(x, ww, SHAPES)),
    ("plant", "segments"): lambda v, w: _per_link(v, w, lambda x, ww: as_int(x, ww, lo=1)),
    ("plant", "elastic_measurement"): lambda v, w: as_choice(v, w, MEASUREMENT_KINDS),
    ("plant", "strain_stations"): lambda v, w: _per_link(
        v, w, lambda x, ww: as_floats(x if isinstance(x, list) else [x], ww, lo=0.0, unit="[m]"), table_only=True
    ),
    ("path", "type"): lambda v, w: as_choice(v, w, ("arc", "line")),
    ("path", "w_over_pi"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[1/s]"),
    ("path", "radius"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[m]"),
    ("path", "theta_f_deg"): lambda v, w: as_float(v, w, unit="[deg]"),
    ("path", "phi0_deg"): lambda v, w: as_float(v, w, unit="[deg]"),
    ("path", "centre"): lambda v, w: as_floats(v, w, length=3, unit="[m]"),
    ("path", "start"): lambda v, w: as_floats(v, w, length=3, unit="[m]"),
    ("path", "end"): lambda v, w: as_floats(v, w, length=3, unit="[m]"),
    ("path", "relative"): as_bool,
    **{("controller", key): _controller_value(key) for key in CONTROLLER_SETTINGS},
    ("controller", "micro_angles_deg"): lambda v, w: as_floats(v, w, unit="[deg]"),
    ("controller", "integral_time_constant"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[s]"),
    ("controller", "initial_deg"): lambda v, w: as_float_map(v, w, unit="[deg]"),
    ("integrator", "method"): lambda v, w: as_choice(v, w, METHODS),
    ("integrator", "rtol"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True),
    ("integrator", "atol"): _atol,
    ("rest", "settle"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[s]"),
    ("rest", "velocity"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[rad/s, m/s]"),
    ("rest", "max_settle"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[s]"),
    ("limits", "torque"): _torque_limits,
    ("limits", "torque_scale"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[-]"),
    ("limits", "positions"): lambda v, w: as_choice(v, w, JOINT_LIMIT_ACTIONS),
    ("limits", "velocities"): lambda v, w: as_choice(v, w, JOINT_LIMIT_ACTIONS),
    **{("sensors", key): _sensor_value(key) for key in SENSOR_KEYS},
    ("output", "frames"): lambda v, w: _frames(v, w),
    ("controller", "kind"): lambda v, w: as_choice(v, w, KINDS),
    ("run", "t_final"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[s]"),
    ("run", "output_dt"): lambda v, w: as_float(v, w, lo=0.0, lo_open=True, unit="[s]"),
    **{("budget", key): (lambda v, w: as_int(v, w, lo=1)) for key in BUDGETS},
}
PAPER_CASES = (
    "nominal",
    "fig3a",
    "fig3b",
    "fig3-paper-speed",
    "fig4a",
    "fig4b",
    "fig5a",
    "fig5b",
    "fig6a",
    "fig6b",
)


NAME_MAX = 100  # [characters] of a scenario's name: it becomes the file name of the case's results
NAME_FORM = (
    f"a plain file name of 1-{NAME_MAX} printable characters, no path separator, not '.' or '..', "
    "not starting with a dot (best from A-Z a-z 0-9 . _ + -)"
)


def check_name(name: object, source: object, *, from_file_name: bool = False) -> str:
    """``name`` when it is a valid scenario name (:data:`NAME_FORM`: a case's results are written
    as ``<out>/<name>.npz``, ``.json`` and ``.png``, so a name such as ``../x`` or ``/tmp/x``
    would write outside the output directory).

    Args:
        name: the name to check.
        source: the scenario file, for the message.
        from_file_name: the name is the file's stem (the file has no ``name`` key).

    Raises:
        ScenarioError: one line naming the file, the key ``name`` and the valid form.
    """
    problem = None
    if not isinstance(name, str):
        problem = f"is not a string ({type(name).__name__})"
    elif not name:
        problem = "is empty"
    elif len(name) > NAME_MAX:
        problem = f"is {len(name)} characters long"
    elif not name.isprintable():
        problem = "holds a non-printable character"
    elif "/" in name or "\\" in name:  # both, whatever the platform: a scenario file is portable
        problem = "holds a path separator"
    elif name in (".", ".."):
        problem = "is a directory name"
    elif name.startswith("."):
        problem = "starts with a dot (a hidden file)"
    if problem is None:
        return name  # type: ignore[return-value]
    shown = f"{name[:40]!r}..." if isinstance(name, str) and len(name) > NAME_MAX else repr(name)
    what = f"the name {shown} (the file's own: it has no 'name' key)" if from_file_name else f"name = {shown}"
    raise ScenarioError(
        f"{source}: {what} {problem}; a scenario's name is the file name of its results: use {NAME_FORM}",
        scenario=str(source),
        key="name",
    )


def check_unique_names(scenarios: Iterable[Scenario]) -> None:
    """Refuse two scenarios with one name: their results would overwrite each other's files
    (names that differ only in case count as one: they are one file on macOS and Windows).

    Raises:
        ScenarioError: one line naming the name and both scenario files.
    """
    seen: dict[str, Scenario] = {}
    for sc in scenarios:
        key = sc.name.casefold()
        if key not in seen:
            seen[key] = sc
            continue
        first = seen[key]
        where = (
            f"scenario {sc.name!r} ({sc.source}) is given twice"
            if first.source == sc.source and first.name == sc.name
            else f"two scenarios are named {first.name!r}"
            + ("" if first.name == sc.name else f" and {sc.name!r}")
            + f": {first.source} and {sc.source}"
        )
        raise ScenarioError(
            f"{where}; each case's results are written to <out>/<name>.npz, so every name must be unique "
            "(names that differ only in case count as one)",
            scenario=str(sc.source),
            key="name",
        )


def models_dir() -> FilePath:
    """The shipped models directory (installed as the package ``micromacro.models``)."""
    return FilePath(str(importlib.resources.files("micromacro.models")))


def available_cases() -> list[str]:
    return sorted(p.stem for p in models_dir().glob("*.toml"))


@dataclass
class Scenario:
    """A parsed scenario file (``data`` is its TOML content; ``source`` its path)."""

    name: str
    data: dict[str, object]
    source: FilePath

    def __post_init__(self) -> None:
        check_name(self.name, self.source)  # it becomes the results' file name

    # -------------------------------------------------------------- construction
    @classmethod
    def load(cls, case: str) -> Scenario:
        """A shipped case by name, or a scenario file by path."""
        p = FilePath(case)
        if not (p.suffix == ".toml" and p.is_file()):
            p = models_dir() / f"{case}.toml"
            if not p.is_file():
                raise ScenarioError(
                    f"unknown case {case!r}; available: {', '.join(available_cases())} (or a .toml path)",
                    scenario=case,
                )
        try:
            raw = p.read_bytes()
        except OSError as e:
            raise ScenarioError(
                f"scenario file {p} cannot be read ({e.strerror or type(e).__name__}); give a readable .toml file",
                scenario=str(p),
            ) from None
        raw = raw.removeprefix(b"\xef\xbb\xbf")  # a byte-order mark is let through
        try:
            text = raw.decode("utf-8")  # TOML is UTF-8, whatever the locale
        except UnicodeDecodeError as e:
            line = raw[: e.start].count(b"\n") + 1
            raise ScenarioError(
                f"scenario file {p} is not UTF-8 text (byte 0x{raw[e.start]:02x} on line {line}); a TOML file is "
                "UTF-8: save it with that encoding",
                scenario=str(p),
            ) from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"scenario file {p} is malformed: {e}", scenario=str(p)) from None
        name = check_name(data.get("name", p.stem), p, from_file_name="name" not in data)
        sc = cls(name=name, data=data, source=p)
        sc._validate()
        return sc

    def _validate(self) -> None:
        d, src = self.data, str(self.source)
        for key, value in d.items():
            if key not in KEYS or key == "":
                if key not in KEYS[""]:
                    valid = ", ".join([*KEYS[""], *(f"[{s}]" for s in KEYS if s)])
                    raise ScenarioError(f"{self.source}: unknown key {key!r}; valid: {valid}", scenario=src, key=key)
            elif not isinstance(value, dict):
                raise ScenarioError(f"{self.source}: {key!r} must be a [{key}] section", scenario=src, key=key)
            else:
                unknown = [k for k in value if k not in KEYS[key]]
                if unknown:
                    raise ScenarioError(
                        f"{self.source}: unknown key(s) {', '.join(map(repr, unknown))} in [{key}]; "
                        f"valid: {', '.join(KEYS[key])}",
                        scenario=src,
                        key=f"{key}.{unknown[0]}",
                    )
        if self.value("controller", "kind", "constraint") != "constraint":  # another controller: its own checks
            check_open(self)
        elif any(k in self.section("controller") for k in OPEN_KEYS) or any(k in d for k in ("start", "run")):
            key = next((k for k in OPEN_KEYS if k in self.section("controller")), None)
            where = f"[controller] {key}" if key else ("[start]" if "start" in d else "[run]")
            raise ScenarioError(
                f'{self.source}: {where} is for the other controller kinds ("none", "pd", "open-loop", '
                '"prescribed"); set [controller] kind, or drop it for the paper\'s controller',
                scenario=src,
                key=f"controller.{key}" if key else ("start" if "start" in d else "run"),
            )
        if d.get("compensation", "none") not in COMPENSATIONS:
            raise ScenarioError(
                f"{self.source}: compensation must be one of {', '.join(COMPENSATIONS)}",
                scenario=src,
                key="compensation",
            )
        comp = d.get("compensation", "none")
        ctrl = self.section("controller")
        for keys, kind in ((INTEGRAL_KEYS, "integral"), (ADAPTIVE_KEYS, "adaptive")):
            given = [k for k in keys if k in ctrl]
            if given and comp != kind:
                raise ScenarioError(
                    f'{self.source}: [controller] {given[0]} needs compensation = "{kind}", got {comp!r}',
                    scenario=src,
                    key=f"controller.{given[0]}",
                )
        if "integral_time_constant" in ctrl and any(k in ctrl for k in ("kp", "kv", "ki")):
            raise ScenarioError(
                f"{self.source}: [controller] integral_time_constant sets kp, kv and ki (a triple pole); "
                "give either it or the gains",
                scenario=src,
                key="controller.integral_time_constant",
            )
        if d.get("expect", Status.OK) not in EXPECTATIONS:
            raise ScenarioError(
                f"{self.source}: expect must be one of {', '.join(EXPECTATIONS)}", scenario=src, key="expect"
            )
        if "robot" not in d:
            raise ScenarioError(
                f"{self.source}: no 'robot' (the URDF file, relative to the scenario)", scenario=src, key="robot"
            )
        self._check_values()
        if self.section("sensors") and "rate_hz" not in self.section("controller"):
            raise ScenarioError(
                f"{self.source}: [sensors] needs [controller] rate_hz: the measurement model (noise, quantisation, "
                "the endpoint sensor's rate and latency) acts at the samples of a sampled-data controller",
                scenario=src,
                key="sensors",
            )
        rest = self.section("rest")
        settle = self.value("rest", "settle", DEFAULT_SETTLE)
        if float(self.value("rest", "max_settle", DEFAULT_MAX_SETTLE)) < float(settle):  # type: ignore[arg-type]
            raise ScenarioError(
                f"{self.source}: [rest] max_settle = {rest.get('max_settle', DEFAULT_MAX_SETTLE)!r} is shorter than "
                f"[rest] settle = {settle!r}; it must be >= settle [s]",
                scenario=src,
                key="rest.max_settle",
            )
        self._check_controller()
        self._check_budgets()

    def _check_values(self) -> None:
        """Every value of the file checked by :data:`CHECKS` (one-line :class:`ScenarioError`)."""
        for section, key in CHECKS:
            self.value(section, key)

    def budget(self, key: str) -> int:
        """The work budget ``key`` of :data:`BUDGETS`: ``[budget] key``, else its default."""
        return int(self.value("budget", key, BUDGETS[key]))  # type: ignore[call-overload]

    def motion_time(self) -> float:
        """The path's motion time [s]: pi / w with w = pi ``[path] w_over_pi`` (as
        :attr:`ArcPath.motion_time`; :meth:`path`)."""
        return math.pi / self._w()

    def _w(self) -> float:
        """w [rad/s] of the path: pi times ``[path] w_over_pi`` (default 0.2)."""
        return math.pi * float(self.value("path", "w_over_pi", 0.2))  # type: ignore[arg-type]

    def run_duration(self) -> float:
        """How long one run simulates [s]: the paper's controller's first run to rest is the
        motion and ``[rest] settle`` (doubled up to ``max_settle`` while not at rest, each run
        checked again by the simulator); another kind's run is ``[run] t_final``."""
        if self.kind != "constraint":
            return float(self.value("run", "t_final"))  # type: ignore[arg-type]
        return self.motion_time() + float(self.value("rest", "settle", DEFAULT_SETTLE))  # type: ignore[arg-type]

    def output_dt(self) -> float:
        """The output step [s]: ``[run] output_dt`` (other kinds), else :data:`DEFAULT_OUTPUT_DT`."""
        return float(self.value("run", "output_dt", DEFAULT_OUTPUT_DT))  # type: ignore[arg-type]

    def output_samples(self) -> int:
        """The output samples of one run (:meth:`run_duration` over :meth:`output_dt`, plus one)."""
        return round(self.run_duration() / self.output_dt()) + 1

    def _check_budgets(self) -> None:
        """The run's work against the budgets (:data:`BUDGETS`, ``[budget]``) before any work: the
        sampled-data controller's control samples (hold intervals), the reference grid's points
        and the output samples (the segment joints are checked when the robots are built, before
        their model is). Each refusal is one line naming the key, the estimated work and the budget."""
        duration = self.run_duration()
        if self.kind == "constraint":
            rate = self.value("controller", "rate_hz")
            if rate is not None:
                try:
                    check_holds(float(rate), duration, self.budget("max_holds"))  # type: ignore[arg-type]
                except ParameterError as e:
                    text = str(e).replace("controller setting rate_hz", "[controller] rate_hz", 1)
                    raise self._error(_in_budget(text, "max_holds"), "controller.rate_hz") from None
            grid = int(self.value("controller", "reference_grid", _REFERENCE_GRID))  # type: ignore[call-overload]
            if grid > self.budget("max_reference_grid"):
                raise self._error(
                    f"[controller] reference_grid = {grid} intervals is {grid + 1} solves of the rigid reference "
                    f"(about 1 ms each on the paper arm), more than the budget of {self.budget('max_reference_grid')} "
                    "intervals: use fewer, or raise [budget] max_reference_grid",
                    "controller.reference_grid",
                )
        samples, budget = self.output_samples(), self.budget("max_output_samples")
        if samples > budget:
            if self.kind == "constraint":
                what = (
                    f"the motion ({self.motion_time():.4g} s, [path] w_over_pi) and [rest] settle "
                    f"({duration - self.motion_time():.4g} s) at the output step {self.output_dt():g} s"
                )
                key, fix = "path.w_over_pi", "shorten the motion or the settling"
            else:
                what = f"[run] t_final = {duration:g} s and output_dt = {self.output_dt():g} s"
                key, fix = "run.t_final", f"shorten t_final or raise output_dt (>= {duration / (budget - 1):.3g} s)"
            raise self._error(
                f"{what} give {samples:.3g} output samples, more than the budget of {budget:.3g}: {fix}, or raise "
                "[budget] max_output_samples",
                key,
            )

    def _check_controller(self) -> None:
        """The paper's controller's settings together (ControllerConfig's own checks, no robot
        needed: the endpoint sensor's rate within rate_hz, sampled-data control of the augmented
        loop, ...)."""
        if self.kind != "constraint":
            return
        try:
            self.controller_config()
        except ControlError as e:
            setting = e.setting or "controller"
            raise self._error(str(e), setting if setting.startswith("sensors") else f"controller.{setting}") from None

    def value(self, section: str, key: str, default: object = None) -> object:
        """The value of ``key`` in ``[section]`` ("" the top level), checked and normalised as
        :data:`CHECKS` says (``default`` when absent, unchecked).

        Raises:
            ScenarioError: one line naming the file, ``[section] key``, the expected type, the
                valid values and the value found.
        """
        table = self.data if section == "" else self.section(section)
        if key not in table:
            return default
        where = key if section == "" else f"[{section}] {key}"
        try:
            return CHECKS[(section, key)](table[key], where)
        except ParameterError as e:
            raise ScenarioError(
                f"{self.source}: {e}", scenario=str(self.source), key=f"{section}.{key}" if section else key
            ) from None

    @property
    def robot_path(self) -> FilePath:
        r = str(self.data["robot"])
        if r.startswith("example-robot-data:"):
            return FilePath(r)
        return (self.source.parent / r).resolve()

    def section(self, name: str) -> dict[str, object]:
        return dict(self.data.get(name, {}) or {})  # type: ignore[call-overload]

    # -------------------------------------------------------------- parameters
    def _source_tree(self):  # type: ignore[no-untyped-def]
        """The robot's URDF as parsed (an ``example-robot-data:`` robot: the package's file)."""
        r = str(self.robot_path)
        if r.startswith("example-robot-data:"):
            from ..model.example_robots import source_urdf

            r = str(source_urdf(r.split(":", 1)[1]))
        return parse_urdf(r)

    @property
    def payload_link(self) -> str:
        """The link ``payload_mass`` sets: ``[plant] payload_link`` (default ``payload``)."""
        return str(self.value("plant", "payload_link", "payload"))

    @property
    def parameter_names(self) -> list[str]:
        """The parameters a sweep may vary (see the module docstring): ``payload_mass`` only when
        the robot has the payload link, ``<link>_mass`` for every link with a mass or a name in
        the file."""
        root = self._source_tree().getroot()
        parents = {j.find("parent").get("link") for j in root.findall("joint") if j.get("type") != "fixed"}  # type: ignore[union-attr]
        all_links = [lk.get("name", "") for lk in root.findall("link")]
        links = [lk for lk in all_links if lk in parents]
        flex = list(read_flexible(ET.ElementTree(root)))
        names = ["payload_mass"] if self.payload_link in all_links else []
        names += ["damping", "kp", "kv", "macro_kp", "macro_kd", "motion_time", "torque_scale"]
        names += [*SAMPLED_PARAMETERS, *SENSOR_PARAMETERS, "armature"]
        names += [f"{lk}_length" for lk in links] + [f"{lk}_EI" for lk in flex]
        names += [f"{lk}_mass" for lk in all_links]
        return names

    def with_values(self, values: dict[str, float], *, check_sampled: bool = True) -> Scenario:
        """A copy with the named parameters set (see the module docstring). ``check_sampled``:
        refuse sensor noise without ``rate_hz`` (a sweep checks each range alone without it,
        then all of them together)."""
        valid = self.parameter_names
        data = copy.deepcopy(self.data)
        plant = data.setdefault("plant", {})
        ctrl = data.setdefault("controller", {})
        path = data.setdefault("path", {})
        for name, value in values.items():
            if name not in valid:
                hint = ""
                if name == "payload_mass":
                    hint = (
                        f" (the robot has no link {self.payload_link!r}: set [plant] payload_link, or vary <link>_mass)"
                    )
                raise ScenarioError(
                    f"unknown parameter {name!r}{hint}; valid: {', '.join(valid)}", scenario=self.name, key=name
                )
            value = float(value)
            if name == "payload_mass":
                plant["payload_mass"] = value  # type: ignore[index]
            elif name == "damping":
                plant["damping"] = value  # type: ignore[index]
            elif name in ("kp", "kv", "macro_kp", "macro_kd"):
                ctrl[name] = value  # type: ignore[index]
            elif name == "motion_time":
                if not value > 0:
                    raise ScenarioError(
                        f"motion_time must be > 0 [s], got {value}", scenario=self.name, key="motion_time"
                    )
                path["w_over_pi"] = 1.0 / value  # type: ignore[index]
            elif name == "torque_scale":
                if not value > 0:
                    raise ScenarioError(
                        f"torque_scale must be > 0 [-], got {value}", scenario=self.name, key="torque_scale"
                    )
                data.setdefault("limits", {})["torque_scale"] = value  # type: ignore[index]
            elif name in SAMPLED_PARAMETERS or name in SENSOR_PARAMETERS:
                section, where = ("controller", ctrl) if name in SAMPLED_PARAMETERS else ("sensors", None)
                target = where if where is not None else data.setdefault("sensors", {})
                try:
                    target[name] = CHECKS[(section, name)](value, name)  # type: ignore[index]
                except ParameterError as e:
                    raise ScenarioError(str(e), scenario=self.name, key=name) from None
            elif name == "armature":
                if not value >= 0:
                    raise ScenarioError(
                        f"armature must be >= 0 [kg m^2], got {value}", scenario=self.name, key="armature"
                    )
                joints = self._rigid_joints()
                for section in ("nominal", "plant"):  # the controller's model knows the rotor inertia
                    data.setdefault(section, {})["armature"] = dict.fromkeys(joints, value)  # type: ignore[union-attr]
            elif name.endswith("_length"):
                plant.setdefault("lengths", {})[name[: -len("_length")]] = value  # type: ignore[union-attr]
            elif name.endswith("_EI"):
                plant.setdefault("EI", {})[name[: -len("_EI")]] = value  # type: ignore[union-attr]
            elif name.endswith("_mass"):
                if not value > 0:
                    raise ScenarioError(f"{name} must be > 0 [kg], got {value}", scenario=self.name, key=name)
                plant.setdefault("masses", {})[name[: -len("_mass")]] = value  # type: ignore[union-attr]
        if check_sampled and data.get("sensors") and "rate_hz" not in ctrl:
            raise ScenarioError(
                f"{self.name}: sensor noise needs a sampled-data controller: set [controller] rate_hz in the "
                "scenario or vary rate_hz too",
                scenario=self.name,
                key="sensors",
            )
        sc = Scenario(name=self.name, data=data, source=self.source)
        sc._check_values()  # the values set are checked as a file's are (payload_mass > 0 [kg], ...)
        if check_sampled:
            sc._check_controller()
        sc._check_budgets()
        return sc

    def on_converged_plant(self) -> Scenario:
        """A copy whose ``[plant]`` has ``structure = "converged"`` (the same parametric error;
        the controller keeps ``[nominal]``'s model; the same name: results overwrite)."""
        data = copy.deepcopy(self.data)
        data.setdefault("plant", {})["structure"] = "converged"  # type: ignore[index]
        sc = Scenario(name=self.name, data=data, source=self.source)
        sc._validate()
        return sc

    def _rigid_joints(self) -> list[str]:
        """The nominal robot's rigid joints (the coordinates q[:n_rigid]), which carry an armature."""
        robot = self.nominal_robot()
        return list(robot.coordinate_names[: robot.n_rigid])

    # -------------------------------------------------------------- building
    def nominal_robot(self) -> FlexibleRobot:
        """The controller's model: ``robot`` with ``[nominal]`` (gravity, modes, shape,
        segments, armature, locked_joints [rad or m], lock_grippers, end_effector)."""
        return load_robot(
            str(self.robot_path),
            gravity=self.value("nominal", "gravity", True),  # type: ignore[arg-type]
            modes=self.value("nominal", "modes"),  # type: ignore[arg-type]
            shape=self.value("nominal", "shape"),  # type: ignore[arg-type]
            segments=self.value("nominal", "segments"),  # type: ignore[arg-type]
            armature=self.value("nominal", "armature"),  # type: ignore[arg-type]
            locked_joints=self.value("nominal", "locked_joints"),  # type: ignore[arg-type]
            lock_grippers=self.value("nominal", "lock_grippers", True),  # type: ignore[arg-type]
            end_effector=self.value("nominal", "end_effector"),  # type: ignore[arg-type]
            max_segment_joints=self.value("budget", "max_segment_joints"),  # type: ignore[arg-type]
            **self._base("nominal"),  # type: ignore[arg-type]
        )

    def _base(self, section: str) -> dict[str, object]:
        """The ``load_robot`` base arguments of ``[section]`` (only the keys it gives)."""
        return {k: self.value(section, k) for k in BASE_KEYS if k in self.section(section)}

    def plant_robot(self, nominal: FlexibleRobot) -> FlexibleRobot:
        """The actual robot: the nominal model with ``[plant]``'s parameters and, with
        ``structure = "converged"`` or ``modes`` / ``shape`` / ``segments``, its own structure
        (the controller then measures its elastic coordinates: ``elastic_measurement``,
        :mod:`micromacro.model.measurement`)."""
        flex = list(nominal.flexible)
        damping = self.value("plant", "damping")
        payload = self.value("plant", "payload_mass")
        if payload is not None and self.payload_link not in nominal.link_names():
            raise ScenarioError(
                f"{self.source}: [plant] payload_mass sets the mass of the link {self.payload_link!r}, which the "
                f"robot does not have: set [plant] payload_link (links: {', '.join(nominal.link_names())})",
                scenario=str(self.source),
                key="plant.payload_link",
            )
        base = nominal
        plant_base = self._base("plant")
        if plant_base.get("base", nominal.base.kind) != nominal.base.kind:
            raise ScenarioError(
                f"{self.source}: [plant] base = {plant_base['base']!r} differs from the controller's model's "
                f"{nominal.base.kind!r} ([nominal] base): the controller measures the plant's coordinates, so both "
                "need the same base; change base_mass / base_inertia in [plant] for a model error",
                scenario=str(self.source),
                key="plant.base",
            )
        if plant_base:
            base = nominal.with_base(**plant_base)  # type: ignore[arg-type]
        structure = {k: self.value("plant", k) for k in ("modes", "shape", "segments")}
        if self.value("plant", "structure", "nominal") == "converged":
            structure = {**CONVERGED_STRUCTURE, **{k: v for k, v in structure.items() if v is not None}}
        measurement = self.value("plant", "elastic_measurement")
        stations = self.value("plant", "strain_stations")
        if any(v is not None for v in structure.values()) or measurement is not None or stations is not None:
            try:
                base = nominal.with_structure(
                    **structure,  # type: ignore[arg-type]
                    elastic_measurement=measurement,  # type: ignore[arg-type]
                    strain_stations=stations,  # type: ignore[arg-type]
                )
            except (ParameterError, LinkNotFound) as e:
                raise ScenarioError(
                    f"{self.source}: [plant]: {_in_budget(str(e), 'max_segment_joints')}",
                    scenario=str(self.source),
                    key="plant",
                ) from None
        return base.with_parameters(
            payload_mass=payload,  # type: ignore[arg-type]
            payload_link=self.payload_link,
            masses=self.value("plant", "masses"),  # type: ignore[arg-type]
            lengths=self.value("plant", "lengths"),  # type: ignore[arg-type]
            EI=self.value("plant", "EI"),  # type: ignore[arg-type]
            damping={k: float(damping) for k in flex} if damping is not None else None,  # type: ignore[arg-type]
            gravity=self.value("plant", "gravity"),  # type: ignore[arg-type]
            armature=self.value("plant", "armature"),  # type: ignore[arg-type]
        )

    def _error(self, message: str, key: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {message}", scenario=str(self.source), key=key)

    def output_bytes(self, plant: FlexibleRobot) -> int:
        """About how many bytes the case's files take (``.npz``, ``.json`` and ``.png`` of its
        final run, :func:`~micromacro.results.schema.estimated_bytes`) for its first run's
        :meth:`output_samples` on ``plant``: what ``micromacro reproduce`` and ``run`` check the
        output's free space against before any run."""
        from ..results.plots import PNG_BYTES
        from ..results.schema import estimated_bytes

        axes = len(self.controller_config().axes) if self.kind == "constraint" else 0
        metadata = 2 * len(plant.source_xml) + len(str(self.data)) + 4096  # the two robots' URDFs, the file
        return estimated_bytes(self.output_samples(), plant.nq, len(plant.actuator_names), axes, metadata) + PNG_BYTES

    def preflight(self) -> FlexibleRobot:
        """Check before any run what only the robot can tell: the robot file, every link, joint
        and frame the file names (``[plant] masses``, ``lengths``, ``EI``, ``armature``, ``[limits]
        torque``, ``[nominal] locked_joints``, ``end_effector``, ``armature``, ``[controller]
        initial_deg``, ``constraint_joints``, the other kinds' joints, ``[output] frames``), the
        derived controller settings, the start pose and the path. It builds the nominal and plant
        robots (a fraction of a second for the shipped robots), not the controller's reference:
        ``micromacro run``, ``reproduce``, ``compare`` and ``sweep`` call it before their work.

        Returns:
            the plant robot it built (for :meth:`output_bytes`).

        Raises:
            ScenarioError: one line naming the file and the key (``key``) and what is valid.
        """
        key = "robot"
        try:
            try:
                nominal = self.nominal_robot()
            except MicromacroError as e:
                key = self._nominal_key(e)
                raise
            key = "plant"
            self._check_plant_names(nominal)
            plant = self.plant_robot(nominal)
            key = "controller"
            if self.kind == "constraint":
                cfg = self.controller_config(nominal)  # constraint joints, the torque table, the sensors' rate
                self.start_pose(nominal, cfg)  # initial_deg's joints, the joint limits
                key = "path"
                self.path(nominal)
            else:
                from .open_scenarios import controller, start_state

                start_state(self, plant, controller(self, plant))
            key = "output.frames"
            for frame in self.frames():
                plant.frame_id(frame)
            return plant
        except ScenarioError as e:
            if str(e).startswith(f"{self.source}:"):
                raise
            raise self._error(str(e), e.key or key) from None
        except MicromacroError as e:
            where = "robot = " + repr(self.data.get("robot")) if key == "robot" else _where(key)
            raise self._error(f"{where}: {_in_budget(str(e), 'max_segment_joints')}", key) from None

    def _nominal_key(self, error: MicromacroError) -> str:
        """The ``[nominal]`` key an error building the nominal robot is about ("robot" when none)."""
        name = getattr(error, "name", None)
        ee = self.value("nominal", "end_effector")
        for k in ("locked_joints", "armature"):
            if name is not None and name in (self.value("nominal", k) or {}):  # type: ignore[operator]
                return f"nominal.{k}"
        if name is not None and name in (ee, ee.get("link") if isinstance(ee, dict) else None):
            return "nominal.end_effector"
        if isinstance(error, ParameterError) and self.section("nominal"):
            return "nominal"
        return "robot"

    def _check_plant_names(self, nominal: FlexibleRobot) -> None:
        """The links and joints of ``[plant]`` masses, lengths, EI and armature: the nominal robot's."""
        valid = {
            "masses": ("a link", nominal.link_names()),
            "lengths": ("a link", nominal.link_names()),
            "EI": ("a flexible link", list(nominal.flexible)),
            "armature": ("an actuated joint", nominal.rigid_joints),
        }
        for k, (what, names) in valid.items():
            for name in self.value("plant", k) or {}:  # type: ignore[attr-defined]
                if name not in names:
                    raise self._error(
                        f"[plant] {k} names {name!r}, not {what} of the robot; valid: {', '.join(names) or 'none'}",
                        f"plant.{k}",
                    )

    def start_pose(self, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
        """The rigid joint angles [rad] the motion starts from: ``[controller] initial_deg`` for
        the joints it names, the micro joints at the reference posture, the other joints at
        :meth:`FlexibleRobot.default_pose` (within the limits), shape (n_rigid,).

        Raises:
            ScenarioError: a joint of ``initial_deg`` that is no actuated joint (the message lists
                them), or a start outside the joint limits (joint, value, limits).
        """
        config = config or self.controller_config(nominal)
        joints = nominal.rigid_joints
        q = nominal.default_pose()[: nominal.n_rigid]
        initial = self.value("controller", "initial_deg", {}) or {}
        for name, deg in initial.items():  # type: ignore[attr-defined]
            if name not in joints:
                raise self._error(
                    f"[controller] initial_deg names {name!r}, not an actuated joint; valid: {', '.join(joints)}",
                    "controller.initial_deg",
                )
            q[joints.index(name)] = math.radians(deg)
        for name, angle in zip(config.constraint_joints, config.micro_angles, strict=True):
            q[joints.index(name)] = angle
        bad = nominal.outside_limits(np.concatenate([q, np.zeros(nominal.n_elastic)]))
        if bad:
            raise self._error(
                f"the start pose is outside the joint limits: {bad[0]} rad; set [controller] initial_deg "
                "(macro joints) or micro_angles_deg (micro joints) within them",
                "controller.initial_deg",
            )
        return q

    def start_position(self, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
        """The end-effector's position [m] at :meth:`start_pose` (at the nominal static sag when
        the reference is sag-corrected, as the reference's first point is), shape (3,)."""
        config = config or self.controller_config(nominal)
        q = np.concatenate([self.start_pose(nominal, config), np.zeros(nominal.n_elastic)])
        sag = config.sag_correction
        if (nominal.gravity_enabled and nominal.n_elastic > 0) if sag is None else sag:
            q = nominal.static_equilibrium(q)
        return nominal.end_effector_position(q)

    def path(self, nominal: FlexibleRobot | None = None) -> Path:
        """The desired path of ``[path]``. With ``relative = true`` its ``start``, ``end`` (line)
        and ``centre`` (arc) are offsets [m] from the end-effector at the start pose; an arc
        without ``radius`` is derived from the robot: about the world z axis, through the
        end-effector at the start pose (a base joint about z sweeps it: within reach).
        Both need ``nominal``; an arc without ``radius`` and without ``nominal`` keeps the paper's
        2.25 m."""
        v = self.value
        kind = v("path", "type", "arc")
        w = self._w()
        relative = bool(v("path", "relative", False))
        sec = self.section("path")
        derived = kind == "arc" and "radius" not in sec and nominal is not None
        origin = np.zeros(3)
        if relative or derived:
            if nominal is None:
                raise self._error("[path] relative = true needs the robot: call path(nominal)", "path.relative")
            origin = self.start_position(nominal)
        if kind == "arc":
            centre = np.asarray(v("path", "centre", (0.0, 0.0, 0.0)), dtype=float)  # type: ignore[arg-type]
            if relative:
                centre = centre + origin
            radius = float(v("path", "radius", 2.25))  # type: ignore[arg-type]
            phi0 = math.radians(float(v("path", "phi0_deg", 0.0)))  # type: ignore[arg-type]
            if derived:
                if "centre" not in sec:
                    centre = np.array([0.0, 0.0, origin[2]])
                radius = float(np.hypot(*(origin - centre)[:2]))
                if radius < 1e-6:
                    raise self._error(
                        "cannot derive the arc: the end-effector starts on the vertical axis of its centre; "
                        "set [path] radius and centre",
                        "path.radius",
                    )
                if "phi0_deg" not in sec:
                    phi0 = math.atan2(origin[1] - centre[1], origin[0] - centre[0])
            return ArcPath(
                radius=radius,
                theta_f=math.radians(float(v("path", "theta_f_deg", 45.0))),  # type: ignore[arg-type]
                w=w,
                phi0=phi0,
                centre=tuple(float(c) for c in centre),  # type: ignore[arg-type]
            )
        if kind == "line":
            for key in ("start", "end"):
                if key not in sec:
                    raise ScenarioError(
                        f"{self.source}: a line path needs [path] {key} (3 numbers [m])",
                        scenario=str(self.source),
                        key=f"path.{key}",
                    )
            start = np.asarray(v("path", "start"), dtype=float) + origin  # type: ignore[arg-type]
            end = np.asarray(v("path", "end"), dtype=float) + origin  # type: ignore[arg-type]
            return LinePath(start=tuple(map(float, start)), end=tuple(map(float, end)), w=w)  # type: ignore[arg-type]
        raise ScenarioError(
            f"{self.source}: unknown path type {kind!r}; valid: arc, line", scenario=str(self.source), key="path.type"
        )

    def torque_limits(self, nominal: FlexibleRobot) -> tuple[float, ...] | None:
        """The actuators' torque limits [N m] of ``[limits]`` in actuator order (inf: unlimited;
        a table's missing actuators are unlimited), times ``torque_scale``; ``None`` without limits
        (``torque = "none"``, the default).

        Raises:
            ScenarioError: one line naming ``[limits] torque``: a joint of the table that is no
                actuator, or (``"urdf"``) an actuated joint without a positive effort.
        """
        src, key = str(self.source), "limits.torque"
        torque = self.value("limits", "torque", "none")
        scale = float(self.value("limits", "torque_scale", 1.0))  # type: ignore[arg-type]
        if torque == "none":
            return None
        names = nominal.actuator_names
        if torque == "urdf":
            try:
                table = urdf_efforts(nominal)
            except ParameterError as e:
                raise ScenarioError(f"{self.source}: {e}", scenario=src, key=key) from None
        else:
            table = dict(torque)  # type: ignore[call-overload]
            unknown = [j for j in table if j not in names]
            if unknown:
                raise ScenarioError(
                    f"{self.source}: [limits] torque names {unknown[0]!r}, not an actuated joint; "
                    f"valid: {', '.join(names)}",
                    scenario=src,
                    key=key,
                )
        return tuple(scale * table[j] if j in table else math.inf for j in names)

    def controller_config(self, nominal: FlexibleRobot | None = None) -> ControllerConfig:
        """The controller's settings of ``[controller]``, with the torque limits of ``[limits]``
        when ``nominal`` (the robot they name the actuators of) is given."""
        v = self.value
        comp = self.data.get("compensation", "none")
        kp, kv = v("controller", "kp", 100.0), v("controller", "kv", 20.0)
        ki = None
        if comp == "integral":  # (14i): a triple pole at -1/tau unless the gains are given
            tau = v("controller", "integral_time_constant")
            if tau is None and "ki" not in self.section("controller"):
                tau = DEFAULT_INTEGRAL_TIME_CONSTANT
            if tau is not None:
                kp, kv, ki = law.triple_pole_gains(float(tau))  # type: ignore[arg-type]
            else:
                ki = v("controller", "ki")
        cfg = ControllerConfig(
            error_gains=ErrorGains(kp=kp, kv=kv),  # type: ignore[arg-type]
            macro_gains=MacroGains(kp=v("controller", "macro_kp", 25.0), kd=v("controller", "macro_kd", 10.0)),  # type: ignore[arg-type]
        )
        if "micro_angles_deg" in self.section("controller"):
            cfg = cfg.replace(micro_angles=[math.radians(a) for a in v("controller", "micro_angles_deg")])  # type: ignore[union-attr]
        keys = (
            "constraint_joints", "axes", "measurement", "sag_correction", "singularity_ratio", "reference_grid",
            "rate_hz", "delay_s",
        )  # fmt: skip
        c = self.section("controller")
        cfg = cfg.replace(**{key: v("controller", key) for key in keys if key in c})
        if ki is not None:
            cfg = cfg.replace(integral_gain=ki)
        if comp == "adaptive":
            cfg = cfg.replace(
                adaptive_parameters=v("controller", "adaptive_parameters", DEFAULT_ADAPTIVE_PARAMETERS),
                adaptive_gain=v("controller", "adaptive_gain", DEFAULT_ADAPTIVE_GAIN),
                adaptive_filter=v("controller", "adaptive_filter"),
                adaptive_min_mass=v("controller", "adaptive_min_mass", 0.1),
            )
        if self.section("sensors"):
            try:
                cfg = cfg.replace(sensors=SensorConfig.from_value(self.section("sensors"), "[sensors]"))
            except (ControlError, ParameterError) as e:
                raise ScenarioError(f"{self.source}: {e}", scenario=str(self.source), key="sensors") from None
        if nominal is not None:
            cfg = self._derived(nominal, cfg)
        limits = None if nominal is None else self.torque_limits(nominal)
        return cfg if limits is None else cfg.replace(torque_limits=limits)

    def _derived(self, nominal: FlexibleRobot, cfg: ControllerConfig) -> ControllerConfig:
        """``cfg`` with the settings the file does not give derived from the robot: the constraint
        joints (the last p actuated joints: the last links as the micro arm) and the micro arm's
        reference posture (``initial_deg`` of the micro joints, else the best reach margin of a
        scan, :func:`~micromacro.control.reference.scan_micro_angles`)."""
        from ..control.controller import macro_count_message
        from ..control.reference import scan_micro_angles

        c = self.section("controller")
        joints = nominal.arm_joints  # a floating base's coordinates are neither macro nor micro joints
        p = len(cfg.axes)
        if "constraint_joints" not in c:
            if len(joints) < p:
                raise self._error(
                    f"the robot has {len(joints)} actuated joints ({', '.join(joints)}), fewer than the {p} "
                    f"constraint joints for [controller] axes = {list(cfg.axes)}: unlock joints or use fewer axes",
                    "controller.axes",
                )
            cfg = cfg.replace(constraint_joints=joints[-p:])
        constraint = list(cfg.constraint_joints)
        unknown = [j for j in constraint if j not in joints]
        if unknown:
            raise self._error(
                f"[controller] constraint_joints names {unknown[0]!r}, not an actuated joint; "
                f"candidates: {', '.join(joints)}",
                "controller.constraint_joints",
            )
        if len(constraint) == p and len(joints) - p != p:
            raise self._error(
                macro_count_message(joints, constraint, p).replace("locked_joints", "[nominal] locked_joints", 1),
                "nominal.locked_joints",
            )
        if "micro_angles_deg" not in c:
            initial = dict(self.value("controller", "initial_deg", {}) or {})  # type: ignore[call-overload]
            if all(j in initial for j in constraint):
                angles = [math.radians(initial[j]) for j in constraint]
            else:
                rigid = nominal.rigid_joints  # the indices among the rigid joints: a floating base's come first
                macro_start = nominal.default_pose()
                for name, deg in initial.items():
                    if name in joints:
                        macro_start[rigid.index(name)] = math.radians(deg)
                micro = [rigid.index(j) for j in constraint]
                try:
                    angles = scan_micro_angles(nominal, micro, macro_start, cfg.axes)[0].tolist()
                except ControlError as e:
                    raise self._error(
                        f"{str(e).replace('set end_effector', 'set [nominal] end_effector')} "
                        "(or [controller] micro_angles_deg)",
                        "nominal.end_effector",
                    ) from None
            cfg = cfg.replace(micro_angles=angles)
        return cfg

    def frames(self) -> list[str]:
        """``[output] frames``: the frames recorded in the result (none by default)."""
        return list(self.value("output", "frames", []))  # type: ignore[call-overload]

    @property
    def kind(self) -> str:
        """``[controller] kind``: "constraint" (the paper's controller, the default) or another
        controller of :mod:`micromacro.studies.open_scenarios`."""
        return kind_of(self.data)

    def integrator(self) -> dict[str, object]:
        i = self.section("integrator")
        return {key: self.value("integrator", key) for key in ("method", "rtol", "atol") if key in i}

    def build(self) -> tuple[FlexibleRobot, FlexibleRobot, ConstraintController]:
        """(plant, nominal, controller)."""
        nominal = self.nominal_robot()
        plant = self.plant_robot(nominal)
        return plant, nominal, self.controller(nominal)

    def controller(self, nominal: FlexibleRobot) -> ConstraintController:
        """The controller of ``[controller]`` and ``[path]`` on the nominal model; its reference's
        first solve starts from :meth:`start_pose` when the file gives ``initial_deg``."""
        cfg = self.controller_config(nominal)
        guess = None
        if "initial_deg" in self.section("controller"):
            q = self.start_pose(nominal, cfg)
            guess = np.array(
                [a for j, a in zip(nominal.rigid_joints, q, strict=True) if j not in cfg.constraint_joints]
            )
        return ConstraintController(nominal, self.path(nominal), cfg, initial_guess=guess)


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
    expect = sc.data.get("expect", Status.OK)
    rest_opts = {
        "settle": sc.value("rest", "settle", DEFAULT_SETTLE),
        "rest_velocity": sc.value("rest", "velocity", DEFAULT_REST_VELOCITY),
        "max_settle": sc.value("rest", "max_settle", DEFAULT_MAX_SETTLE),
        "output_dt": sc.output_dt(),  # [s] (the simulator's default too)
        **({"max_holds": sc.budget("max_holds")} if "max_holds" in sc.section("budget") else {}),
        **sc.integrator(),
        **({"frames": sc.frames()} if sc.frames() else {}),
    }
    try:
        plant, _, controller = sc.build()
        comp_kind = sc.data.get("compensation", "none")
        summary: dict[str, object] = {}
        if comp_kind in ("none", "integral", "adaptive"):  # one maneuver: the controller's own law
            result = run_to_rest(plant, controller, **rest_opts)  # type: ignore[arg-type]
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
            comp = compensate(plant, controller, stages=1 if comp_kind == "delta_st" else 2, **rest_opts)  # type: ignore[arg-type]
            runs = comp.runs
            result = runs["G1"] if comp_kind == "delta_st" else runs["G2"]
            final_ctrl = controller.with_G(comp.G1 if comp_kind == "delta_st" else comp.G2)  # type: ignore[arg-type]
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
        positions = sc.value("limits", "positions", "none")
        velocities = sc.value("limits", "velocities", "none")
        summary["limit_violations"] = None  # not checked
        if positions != "none" or velocities != "none":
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
                first = min(stops, key=lambda v: v["time_s"])  # type: ignore[arg-type, return-value]
                raise LimitExceeded(
                    f'{violation_message(first)} ([limits] {LIMIT_KEYS[first["kind"]]} = "stop")',  # type: ignore[index]
                    time=first["time_s"],
                )  # type: ignore[arg-type]
            if found:
                note = (
                    "limits: " + violation_message(found[0]) + (f" and {len(found) - 1} more" if len(found) > 1 else "")
                )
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
