"""The paper's controller: macro computed torque (U) and constraint torques (C), eqs. (5)-(17).

``config`` (the frozen settings and gains), ``paths`` (eq. 20), ``reference`` (the rigid reference),
``macro`` (U), ``law`` (eqs. 6-17 as compiled functions), ``controller`` (the partition; torques),
``monitor`` (reach and singularity).
"""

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
