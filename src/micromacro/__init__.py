"""micromacro: modelling, control and simulation of flexible micro-macro manipulators."""

import os as _os

# The library works on small dense matrices (n < 100), where BLAS threads only add overhead and,
# on a 2-core machine running several workers, oversubscribe the cores (measured: a 6x6 solve
# took 1.8 ms instead of 5 us). Only a default: set these variables yourself to override, and
# they take effect only if micromacro is imported before numpy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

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
