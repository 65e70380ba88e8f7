"""The library's exceptions: one base class, each subclass carries the offending item.

Every message names what was wrong and what would have been valid, so that a user never has to
read a traceback from inside a dependency to learn what to fix. The context is also kept as
attributes (``ParameterError.name``, ``ResultFileError.path``, ...), so that a caller can act on
it without parsing the message. Every constructor takes the message first; the context is given
as optional keyword arguments (``SomeError("message")`` is always valid, its attributes then
None). The exceptions pickle with their context (a Dask worker may send one back).
"""

from __future__ import annotations

__all__ = [
    "BudgetExceeded",
    "ControlError",
    "FrameNotFound",
    "LinkNotFound",
    "MicromacroError",
    "NotAtRest",
    "OutOfReach",
    "ParameterError",
    "PathError",
    "ResultFileError",
    "RobotModelError",
    "ScenarioError",
    "SimulationError",
    "SingularPartition",
    "StateError",
    "SweepError",
    "URDFError",
    "ViewerError",
]


class MicromacroError(Exception):
    """Base class of every error raised by micromacro; ``str(error)`` is one line."""

    def __reduce__(self) -> tuple[object, ...]:
        # rebuilt from the message, then the context attributes restored (subclasses whose
        # constructors take other positional arguments than the message still unpickle)
        return (_rebuild, (type(self), str(self)), self.__dict__)


def _rebuild(cls: type[MicromacroError], message: str) -> MicromacroError:
    error = cls.__new__(cls)
    Exception.__init__(error, message)
    return error


class URDFError(MicromacroError):
    """A URDF file is malformed, inconsistent or uses something the library does not support.

    ``path`` is the URDF file, ``link`` and ``joint`` the link and joint concerned, when known."""

    def __init__(
        self, message: str, *, path: str | None = None, link: str | None = None, joint: str | None = None
    ) -> None:
        self.path = path
        self.link = link
        self.joint = joint
        super().__init__(message)


class LinkNotFound(URDFError):
    """A link name does not exist in the robot. ``name`` is the name asked for, ``available``
    lists the links that do exist."""

    def __init__(self, name: str, available: list[str], what: str = "link") -> None:
        self.name = name
        self.available = list(available)
        super().__init__(
            f"unknown {what} {name!r}; the robot has: {', '.join(self.available) or '(none)'}",
            link=name if what == "link" else None,
        )


class FrameNotFound(LinkNotFound):
    """A frame name does not exist in the robot model (``name``; ``available``: the frames)."""

    def __init__(self, name: str, available: list[str]) -> None:
        super().__init__(name, available, what="frame")


class ParameterError(MicromacroError):
    """A physical or numerical parameter is out of its valid range.

    ``name`` is the parameter (or option) and ``value`` the value refused, when known."""

    def __init__(self, message: str, *, name: str | None = None, value: object = None) -> None:
        self.name = name
        self.value = value
        super().__init__(message)


class StateError(MicromacroError):
    """A state vector (q, v, ...) has the wrong length or holds non-finite values.

    ``name`` is the vector (``"q"``, ``"x0"``, ...) and ``value`` the vector refused, when known."""

    def __init__(self, message: str, *, name: str | None = None, value: object = None) -> None:
        self.name = name
        self.value = value
        super().__init__(message)


class ControlError(MicromacroError):
    """The controller cannot be built or evaluated (singular partition, bad gains, ...).

    ``setting`` is the controller setting concerned (``"kp"``, ``"G"``, ...) and ``value`` its
    value, when known."""

    def __init__(self, message: str, *, setting: str | None = None, value: object = None) -> None:
        self.setting = setting
        self.value = value
        super().__init__(message)


class SingularPartition(ControlError):
    """The chosen constraint actuators cannot act as constraint forces (B22 or Mtilde singular).

    ``joints`` are the constraint joints chosen, when known."""

    def __init__(
        self,
        message: str,
        *,
        joints: tuple[str, ...] | list[str] | None = None,
        setting: str | None = None,
        value: object = None,
    ) -> None:
        self.joints = None if joints is None else tuple(joints)
        super().__init__(message, setting=setting, value=value)


class OutOfReach(ControlError):
    """The micro arm cannot keep the end-effector on the path (out of reach or near singularity).

    ``time`` [s] is when it happened and ``joint`` names the micro joint concerned.
    """

    def __init__(self, message: str, time: float | None = None, joint: str | None = None) -> None:
        self.time = time
        self.joint = joint
        super().__init__(message)


class PathError(MicromacroError):
    """A path is malformed or lies outside the robot's workspace.

    ``time`` [s] and ``position`` [m] (shape (3,)) are the path point concerned, ``parameter``
    the path parameter refused (``"w"``, ``"radius"``, ...), when known."""

    def __init__(
        self,
        message: str,
        *,
        time: float | None = None,
        position: object = None,
        parameter: str | None = None,
    ) -> None:
        self.time = time
        self.position = position
        self.parameter = parameter
        super().__init__(message)


class SimulationError(MicromacroError):
    """An integration failed, diverged, stalled or exceeded its budget.

    ``time`` [s] is the simulated time reached and ``state`` the last state, shape (2 n,).
    """

    def __init__(self, message: str, time: float | None = None, state: object = None) -> None:
        self.time = time
        self.state = state
        super().__init__(message)


class Diverged(SimulationError):
    """The closed loop's state grew without bound: a non-finite coordinate, or a rate beyond the
    loop's divergence limit (the kernels' DIVERGED status). ``time`` [s] and ``state`` (2 n,)
    are where it was detected."""


class BudgetExceeded(SimulationError):
    """The integration used up its budget of right-hand-side evaluations (a stall, or a non-stiff
    method on a stiff loop). ``time`` and ``state`` as in :class:`SimulationError`."""


class LimitExceeded(SimulationError):
    """A joint left its URDF position range or exceeded its velocity limit in a run whose
    ``[limits] positions`` / ``velocities`` is ``"stop"``. ``time`` [s] and ``state`` (2 n,) are
    the first output sample beyond the limit."""


class NotAtRest(SimulationError):
    """The arm is still moving when the rest error is to be measured (eqs. 18-19 need it at rest).

    ``time`` [s] is the end of the longest settle tried and ``state`` the state there."""


class ResultFileError(MicromacroError):
    """A result file is missing, corrupt, or does not match what was expected.

    ``path`` is the file concerned, when known."""

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path = None if path is None else str(path)
        super().__init__(message)


class RobotModelError(ResultFileError):
    """The result's robot model cannot be rebuilt, or it does not match the result's coordinates.

    ``path`` is the result file (when the result was read from one) and ``robot`` the model
    concerned (``"plant"`` or ``"nominal"``)."""

    def __init__(self, message: str, *, path: str | None = None, robot: str | None = None) -> None:
        self.robot = robot
        super().__init__(message, path=path)


class ScenarioError(MicromacroError):
    """A scenario name is unknown or a scenario file is malformed.

    ``scenario`` is the case name or file asked for, ``key`` the offending key or parameter,
    when known."""

    def __init__(self, message: str, *, scenario: str | None = None, key: str | None = None) -> None:
        self.scenario = None if scenario is None else str(scenario)
        self.key = key
        super().__init__(message)


class SweepError(MicromacroError):
    """A sweep's arguments are invalid, its output directory holds another sweep, or its cluster
    cannot be reached.

    ``argument`` is the offending argument (a varied parameter's name, ``"--samples"``,
    ``"--workers"``, ...), ``out`` the output directory and ``address`` the scheduler, when known."""

    def __init__(
        self,
        message: str,
        *,
        argument: str | None = None,
        out: str | None = None,
        address: str | None = None,
    ) -> None:
        self.argument = argument
        self.out = None if out is None else str(out)
        self.address = address
        super().__init__(message)


class ViewerError(MicromacroError):
    """The viewer cannot serve: the port is in use, or its server failed to start.

    ``port`` is the port concerned, when known."""

    def __init__(self, message: str, *, port: int | None = None) -> None:
        self.port = port
        super().__init__(message)
