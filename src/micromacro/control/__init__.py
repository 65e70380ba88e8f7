"""Controllers: the paper's (macro computed torque U and constraint torques C, eqs. (5)-(17)) and
the protocol every other follows (torques from time and state, :mod:`.protocol`).

``config`` (the frozen settings and gains), ``paths`` (eq. 20), ``reference`` (the rigid reference),
``macro`` (U), ``law`` (eqs. 6-17 as compiled functions), ``controller`` (the partition; torques),
``monitor`` (reach and singularity).
"""

from .baselines import BASELINES, baselines_for, build_baseline, joint_pd
from .composite import CompositeController
from .computed_torque import RigidComputedTorque
from .config import ControllerConfig, ErrorGains, MacroGains
from .controller import ConstraintController
from .damping import StrainRateDamping
from .function import TorqueFunction
from .lqr import DiscreteLQR
from .macro import MacroComputedTorque
from .open_loop import OpenLoopTorques
from .pd import JointPD
from .prescribed import PrescribedMotion, SpinUp
from .protocol import TorqueController
from .reference import RigidReference, solve_reference
from .shaping import ShapedComputedTorque, Shaper, zv_shaper, zvd_shaper
from .task import JointGains, JointTask, joint_task
from .zero import ZeroTorque

# the scenario's [controller] kind -> the controller ("constraint": the paper's, ConstraintController)
CONTROLLERS: dict[str, type] = {
    "constraint": ConstraintController,
    "none": ZeroTorque,
    "open-loop": OpenLoopTorques,
    "pd": JointPD,
    "prescribed": PrescribedMotion,
    "function": TorqueFunction,
    "computed-torque": RigidComputedTorque,
    "damping": StrainRateDamping,
    "shaped": ShapedComputedTorque,
    "composite": CompositeController,
    "lqr": DiscreteLQR,
}

__all__ = [
    "BASELINES",
    "CONTROLLERS",
    "CompositeController",
    "ConstraintController",
    "ControllerConfig",
    "DiscreteLQR",
    "ErrorGains",
    "JointGains",
    "JointPD",
    "JointTask",
    "MacroComputedTorque",
    "MacroGains",
    "OpenLoopTorques",
    "PrescribedMotion",
    "RigidComputedTorque",
    "RigidReference",
    "ShapedComputedTorque",
    "Shaper",
    "SpinUp",
    "StrainRateDamping",
    "TorqueController",
    "TorqueFunction",
    "ZeroTorque",
    "baselines_for",
    "build_baseline",
    "joint_pd",
    "joint_task",
    "solve_reference",
    "zv_shaper",
    "zvd_shaper",
]
