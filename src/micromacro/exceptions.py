"""The library's exceptions: one base class, each subclass carries the offending item.

Every message names what was wrong and what would have been valid, so that a user never has to
read a traceback from inside a dependency to learn what to fix.
"""

from __future__ import annotations


class MicromacroError(Exception):
    """Base class of every error raised by micromacro."""


class URDFError(MicromacroError):
    """A URDF file is malformed, inconsistent or uses something the library does not support."""


class LinkNotFound(URDFError):
    """A link name does not exist in the robot. ``available`` lists the links that do."""

    def __init__(self, name: str, available: list[str], what: str = "link") -> None:
        self.name = name
        self.available = list(available)
        super().__init__(f"unknown {what} {name!r}; the robot has: {', '.join(self.available) or '(none)'}")


class FrameNotFound(LinkNotFound):
    """A frame name does not exist in the robot model."""

    def __init__(self, name: str, available: list[str]) -> None:
        super().__init__(name, available, what="frame")


class ParameterError(MicromacroError):
    """A physical or numerical parameter is out of its valid range."""


class StateError(MicromacroError):
    """A state vector (q, v, ...) has the wrong length or holds non-finite values."""


class ControlError(MicromacroError):
    """The controller cannot be built or evaluated (singular partition, bad gains, ...)."""


class SingularPartition(ControlError):
    """The chosen constraint actuators cannot act as constraint forces (B22 or Mtilde singular)."""


class OutOfReach(ControlError):
    """The micro arm cannot keep the end-effector on the path (out of reach or near singularity).

    ``time`` [s] is when it happened and ``joint`` names the micro joint concerned.
    """

    def __init__(self, message: str, time: float | None = None, joint: str | None = None) -> None:
        self.time = time
        self.joint = joint
        super().__init__(message)


class PathError(MicromacroError):
    """A path is malformed or lies outside the robot's workspace."""


class SimulationError(MicromacroError):
    """An integration failed, diverged, stalled or exceeded its budget.

    ``time`` [s] is the simulated time reached and ``state`` the last state, shape (2 n,).
    """

    def __init__(self, message: str, time: float | None = None, state: object = None) -> None:
        self.time = time
        self.state = state
        super().__init__(message)


class BudgetExceeded(SimulationError):
    """The integration used up its budget of right-hand-side evaluations (a stall, or a non-stiff
    method on a stiff loop). ``time`` and ``state`` as in :class:`SimulationError`."""


class NotAtRest(SimulationError):
    """The arm is still moving when the rest error is to be measured (eqs. 18-19 need it at rest).

    ``time`` [s] is the end of the longest settle tried and ``state`` the state there."""


class ResultFileError(MicromacroError):
    """A result file is missing, corrupt, or does not match what was expected."""


class ScenarioError(MicromacroError):
    """A scenario name is unknown or a scenario file is malformed."""
