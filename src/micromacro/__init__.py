"""micromacro: modelling, control and simulation of flexible micro-macro manipulators.

``import micromacro`` is light (the exceptions only); every other name below is imported from
its subpackage on first use, so that a command-line call or a worker process pays only for what
it touches. The subpackages follow the method: :mod:`micromacro.model` (URDF, modes, the
assumed-mode robot), :mod:`micromacro.control` (paths, reference, the law, the controller),
:mod:`micromacro.simulation` (the closed loop and its integration), :mod:`micromacro.results`,
:mod:`micromacro.studies` (scenarios, compensation, sweeps) and :mod:`micromacro.cli`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .exceptions import (
    BudgetExceeded,
    ControlError,
    Diverged,
    FrameNotFound,
    LimitExceeded,
    LinkNotFound,
    MicromacroError,
    NotAtRest,
    OutOfReach,
    ParameterError,
    PathError,
    ResultFileError,
    RobotModelError,
    ScenarioError,
    SimulationError,
    SingularPartition,
    StateError,
    SweepError,
    URDFError,
    ViewerError,
)
from .version import __version__

if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from .control import (
        ConstraintController,
        ControllerConfig,
        ErrorGains,
        JointPD,
        MacroGains,
        OpenLoopTorques,
        PrescribedMotion,
        SpinUp,
        TorqueController,
        TorqueFunction,
        ZeroTorque,
    )
    from .control.paths import ArcPath, LinePath
    from .model.robot import FlexibleRobot, load_robot
    from .model.urdf import FlexibleLink, flexify
    from .model.workspace import Workspace
    from .results.result import SimulationResult
    from .results.status import Status
    from .simulation import closed_loop_equilibrium, simulate
    from .simulation.plant import Plant
    from .studies.compensation import compensate
    from .studies.scenarios import Scenario
    from .studies.scenarios import run as run_scenario
    from .studies.sweep import sweep

# name -> (module, attribute), imported on first use
_LAZY = {
    "FlexibleRobot": ("micromacro.model.robot", "FlexibleRobot"),
    "load_robot": ("micromacro.model.robot", "load_robot"),
    "FlexibleLink": ("micromacro.model.urdf", "FlexibleLink"),
    "flexify": ("micromacro.model.urdf", "flexify"),
    "simulate": ("micromacro.simulation", "simulate"),
    "closed_loop_equilibrium": ("micromacro.simulation", "closed_loop_equilibrium"),
    "SimulationResult": ("micromacro.results.result", "SimulationResult"),
    "Status": ("micromacro.results.status", "Status"),
    "Workspace": ("micromacro.model.workspace", "Workspace"),
    "ConstraintController": ("micromacro.control", "ConstraintController"),
    "ControllerConfig": ("micromacro.control", "ControllerConfig"),
    "ErrorGains": ("micromacro.control", "ErrorGains"),
    "MacroGains": ("micromacro.control", "MacroGains"),
    "TorqueController": ("micromacro.control", "TorqueController"),
    "ZeroTorque": ("micromacro.control", "ZeroTorque"),
    "OpenLoopTorques": ("micromacro.control", "OpenLoopTorques"),
    "JointPD": ("micromacro.control", "JointPD"),
    "PrescribedMotion": ("micromacro.control", "PrescribedMotion"),
    "SpinUp": ("micromacro.control", "SpinUp"),
    "TorqueFunction": ("micromacro.control", "TorqueFunction"),
    "Plant": ("micromacro.simulation.plant", "Plant"),
    "ArcPath": ("micromacro.control.paths", "ArcPath"),
    "LinePath": ("micromacro.control.paths", "LinePath"),
    "compensate": ("micromacro.studies.compensation", "compensate"),
    "Scenario": ("micromacro.studies.scenarios", "Scenario"),
    "run_scenario": ("micromacro.studies.scenarios", "run"),
    "sweep": ("micromacro.studies.sweep", "sweep"),
}

__all__ = [
    "ArcPath",
    "BudgetExceeded",
    "ConstraintController",
    "ControlError",
    "ControllerConfig",
    "Diverged",
    "ErrorGains",
    "FlexibleLink",
    "FlexibleRobot",
    "FrameNotFound",
    "JointPD",
    "LimitExceeded",
    "LinePath",
    "LinkNotFound",
    "MacroGains",
    "MicromacroError",
    "NotAtRest",
    "OpenLoopTorques",
    "OutOfReach",
    "ParameterError",
    "PathError",
    "Plant",
    "PrescribedMotion",
    "ResultFileError",
    "RobotModelError",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "SimulationResult",
    "SingularPartition",
    "SpinUp",
    "StateError",
    "Status",
    "SweepError",
    "TorqueController",
    "TorqueFunction",
    "URDFError",
    "ViewerError",
    "Workspace",
    "ZeroTorque",
    "__version__",
    "closed_loop_equilibrium",
    "compensate",
    "flexify",
    "load_robot",
    "run_scenario",
    "simulate",
    "sweep",
]


def __getattr__(name: str) -> object:
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'micromacro' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The public names (``__all__``): not the module's machinery (``TYPE_CHECKING``, ``importlib``,
    the ``annotations`` of ``from __future__``) nor the subpackages imported so far."""
    return sorted(__all__)
