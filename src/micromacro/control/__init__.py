"""The paper's controller: macro computed torque (U) and constraint torques (C), eqs. (5)-(17)."""

from .macro import MacroComputedTorque, MacroGains
from .partition import ConstraintController, ControllerConfig, ErrorGains
from .reference import RigidReference, solve_reference

__all__ = [
    "ConstraintController",
    "ControllerConfig",
    "ErrorGains",
    "MacroComputedTorque",
    "MacroGains",
    "RigidReference",
    "solve_reference",
]
