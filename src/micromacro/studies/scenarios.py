"""Scenarios: the paper's cases as data files (``models/<case>.toml``), and running them.

This module re-exports :mod:`micromacro.studies.scenario` (the format as frozen section types
parsed once, the builders, the run procedure, the JSON Schema ``models/scenario.schema.json``)
and documents the keys. The schema is generated from the spec (``python -m
micromacro.studies.scenario.schema OUT``); each shipped file starts with ``#:schema
./scenario.schema.json``, the directive TOML editors (taplo, Even Better TOML) read to validate a
file as it is edited: keep it in a copy and point it at the schema's path.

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

``[nominal] structure = "converged"`` gives the controller's model the converged structure
(2 clamped-mass modes on the default segments, as ``[plant] structure = "converged"`` gives the
plant; ``modes`` / ``shape`` / ``segments`` override it; :meth:`Scenario.with_nominal_structure`).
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
from .scenario.build import (
    BASE_KEYS,
    DEFAULT_ADAPTIVE_GAIN,
    DEFAULT_ADAPTIVE_PARAMETERS,
    DEFAULT_INTEGRAL_TIME_CONSTANT,
    urdf_efforts,
)
from .scenario.procedure import (
    HARDWARE_KEYS,
    LIMIT_KEYS,
    MANEUVERS,
    Outcome,
    _rest_check,
    joint_limit_violations,
    run,
    urdf_joint_limits,
    violation_message,
)
from .scenario.scenario import (
    NAME_FORM,
    NAME_MAX,
    SAMPLED_PARAMETERS,
    SENSOR_PARAMETERS,
    Scenario,
    _where,
    available_cases,
    check_name,
    check_unique_names,
    models_dir,
)
from .scenario.spec import (
    ADAPTIVE_KEYS,
    BUDGETS,
    CHECKS,
    COMPENSATIONS,
    EXPECTATIONS,
    INTEGRAL_KEYS,
    JOINT_LIMIT_ACTIONS,
    KEYS,
    MAX_OUTPUT_SAMPLES,
    MAX_REFERENCE_GRID,
    STRUCTURES,
    ScenarioSpec,
    _in_budget,
    parse,
)
from .scenario.values import CONTROLLER_SETTINGS, TORQUE_SOURCES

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

__all__ = [
    "ADAPTIVE_KEYS",
    "BASE_KEYS",
    "BUDGETS",
    "CHECKS",
    "COMPENSATIONS",
    "CONTROLLER_SETTINGS",
    "DEFAULT_ADAPTIVE_GAIN",
    "DEFAULT_ADAPTIVE_PARAMETERS",
    "DEFAULT_INTEGRAL_TIME_CONSTANT",
    "DEFAULT_MAX_SETTLE",
    "DEFAULT_OUTPUT_DT",
    "DEFAULT_REST_VELOCITY",
    "DEFAULT_SETTLE",
    "EXPECTATIONS",
    "HARDWARE_KEYS",
    "INTEGRAL_KEYS",
    "JOINT_LIMIT_ACTIONS",
    "KEYS",
    "KINDS",
    "LIMIT_KEYS",
    "MANEUVERS",
    "MAX_OUTPUT_SAMPLES",
    "MAX_REFERENCE_GRID",
    "NAME_FORM",
    "NAME_MAX",
    "OPEN_KEYS",
    "PAPER_CASES",
    "SAMPLED_PARAMETERS",
    "SENSOR_PARAMETERS",
    "STRUCTURES",
    "TORQUE_SOURCES",
    "Outcome",
    "Scenario",
    "ScenarioSpec",
    "_in_budget",
    "_rest_check",
    "_where",
    "available_cases",
    "check_name",
    "check_open",
    "check_unique_names",
    "closed_loop_equilibrium",
    "compensate",
    "integral_term",
    "joint_limit_violations",
    "kind_of",
    "models_dir",
    "parse",
    "run",
    "run_open",
    "run_to_rest",
    "urdf_efforts",
    "urdf_joint_limits",
    "violation_message",
]
