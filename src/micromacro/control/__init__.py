"""The paper's controller: macro computed torque (U) and constraint torques (C), eqs. (5)-(17)."""

from .controller import ConstraintController, ControllerConfig, ErrorGains
from .macro import MacroComputedTorque, MacroGains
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
