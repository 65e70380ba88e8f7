"""The paper's controller: macro computed torque (U) and constraint torques (C), eqs. (5)-(17)."""

from .config import ControllerConfig, ErrorGains, MacroGains
from .controller import ConstraintController
from .macro import MacroComputedTorque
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
