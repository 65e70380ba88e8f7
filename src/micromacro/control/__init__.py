"""Controllers: the paper's (macro computed torque U and constraint torques C, eqs. (5)-(17)) and
the protocol every other follows (torques from time and state, :mod:`.protocol`).

``config`` (the frozen settings and gains), ``paths`` (eq. 20), ``reference`` (the rigid reference),
``macro`` (U), ``law`` (eqs. 6-17 as compiled functions), ``controller`` (the partition; torques),
``monitor`` (reach and singularity).
"""

from .config import ControllerConfig, ErrorGains, MacroGains
from .controller import ConstraintController
from .function import TorqueFunction
from .macro import MacroComputedTorque
from .open_loop import OpenLoopTorques
from .pd import JointPD
from .prescribed import PrescribedMotion, SpinUp
from .protocol import TorqueController
from .reference import RigidReference, solve_reference
from .zero import ZeroTorque

# the scenario's [controller] kind -> the controller ("constraint": the paper's, ConstraintController)
CONTROLLERS: dict[str, type] = {
    "constraint": ConstraintController,
    "none": ZeroTorque,
    "open-loop": OpenLoopTorques,
    "pd": JointPD,
    "prescribed": PrescribedMotion,
    "function": TorqueFunction,
}

__all__ = [
    "CONTROLLERS",
    "ConstraintController",
    "ControllerConfig",
    "ErrorGains",
    "JointPD",
    "MacroComputedTorque",
    "MacroGains",
    "OpenLoopTorques",
    "PrescribedMotion",
    "RigidReference",
    "SpinUp",
    "TorqueController",
    "TorqueFunction",
    "ZeroTorque",
    "solve_reference",
]
