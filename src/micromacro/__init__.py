"""micromacro: modelling, control and simulation of flexible micro-macro manipulators."""

import os as _os

__version__ = "0.1.0"

# The library works on small dense matrices (n < 100), where BLAS threads only add overhead and,
# on a 2-core machine running several workers, oversubscribe the cores (measured: a 6x6 solve
# took 1.8 ms instead of 5 us). Only a default: set these variables yourself to override, and
# they take effect only if micromacro is imported before numpy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from .exceptions import (  # noqa: E402 (after the BLAS thread defaults)
    ControlError,
    FrameNotFound,
    LinkNotFound,
    MicromacroError,
    NotAtRest,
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
from .flexible import FlexibleLink, flexify  # noqa: E402
from .robot import FlexibleRobot, load_robot  # noqa: E402

__all__ = [
    "ControlError",
    "FlexibleLink",
    "FlexibleRobot",
    "FrameNotFound",
    "LinkNotFound",
    "MicromacroError",
    "NotAtRest",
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

# heavier parts of the API, imported on first use (nothing heavy at ``import micromacro``)
_LAZY = {
    "simulate": ("micromacro.simulation", "simulate"),
    "closed_loop_equilibrium": ("micromacro.simulation", "closed_loop_equilibrium"),
    "SimulationResult": ("micromacro.results", "SimulationResult"),
    "ConstraintController": ("micromacro.control", "ConstraintController"),
    "ControllerConfig": ("micromacro.control", "ControllerConfig"),
    "ErrorGains": ("micromacro.control", "ErrorGains"),
    "MacroGains": ("micromacro.control", "MacroGains"),
    "ArcPath": ("micromacro.paths", "ArcPath"),
    "LinePath": ("micromacro.paths", "LinePath"),
    "compensate": ("micromacro.compensation", "compensate"),
    "Scenario": ("micromacro.scenarios", "Scenario"),
    "run_scenario": ("micromacro.scenarios", "run"),
    "sweep": ("micromacro.sweeps", "sweep"),
}
__all__ += sorted(_LAZY)


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'micromacro' has no attribute {name!r}")
