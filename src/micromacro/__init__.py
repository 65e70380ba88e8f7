"""micromacro: modelling, control and simulation of flexible micro-macro manipulators."""

from .exceptions import (
    ControlError,
    FrameNotFound,
    LinkNotFound,
    MicromacroError,
    OutOfReach,
    ParameterError,
    PathError,
    ResultFileError,
    ScenarioError,
    SimulationError,
    SingularPartition,
    StateError,
    URDFError,
)
from .flexible import FlexibleLink, flexify
from .robot import FlexibleRobot, load_robot

__all__ = [
    "ControlError",
    "FlexibleLink",
    "FlexibleRobot",
    "FrameNotFound",
    "LinkNotFound",
    "MicromacroError",
    "OutOfReach",
    "ParameterError",
    "PathError",
    "ResultFileError",
    "ScenarioError",
    "SimulationError",
    "SingularPartition",
    "StateError",
    "URDFError",
    "flexify",
    "load_robot",
]
__version__ = "0.1.0"
