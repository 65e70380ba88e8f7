"""Scenarios: the format (:mod:`.spec`, one frozen section type per TOML section, checked once),
the builders (:mod:`.build`), the user-facing :class:`Scenario` (:mod:`.scenario`), the run
procedure (:mod:`.procedure`) and the format's JSON Schema (:mod:`.schema`).
:mod:`micromacro.studies.scenarios` re-exports all of it (and documents the keys)."""

from .procedure import HARDWARE_KEYS, MANEUVERS, Outcome, joint_limit_violations, run, urdf_joint_limits
from .scenario import Scenario, available_cases, check_name, check_unique_names, models_dir
from .spec import ScenarioSpec, parse

__all__ = [
    "HARDWARE_KEYS",
    "MANEUVERS",
    "Outcome",
    "Scenario",
    "ScenarioSpec",
    "available_cases",
    "check_name",
    "check_unique_names",
    "joint_limit_violations",
    "models_dir",
    "parse",
    "run",
    "urdf_joint_limits",
]
