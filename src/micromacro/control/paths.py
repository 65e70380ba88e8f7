"""End-effector paths: the protocol any path follows, the rest-to-rest arc of eq. (20), a line.

A path gives the desired end-effector position p_d(t) [m], velocity p_d'(t) [m/s] and
acceleration p_d''(t) [m/s^2] in the world frame, each shape (3,). ``Edot = p_d''`` in eq. (8).

The arc's and the line's kinematics are one compiled function, :func:`path_rows`, which their
methods call and which the closed loop's kernel calls with the path's :class:`PathModel`
(:func:`compiled_path`); any other path (a subclass, a wrapper, a user's own class) is evaluated
through its methods (kind :data:`PATH_PYTHON`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple, Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..exceptions import PathError
from ..jit import njit

Array = NDArray[np.float64]

# kinds of path for the compiled loop: evaluated in Python and passed in, or the library's own arc
# and line, evaluated by path_rows
PATH_PYTHON, PATH_ARC, PATH_LINE = range(3)


class PathModel(NamedTuple):
    """A path as :func:`path_rows` reads it (built by :func:`compiled_path`).

    Attributes:
        kind: :data:`PATH_ARC`, :data:`PATH_LINE`, or :data:`PATH_PYTHON` (evaluated in Python).
        params: the kind's parameters (see :func:`path_rows`), float64, read-only.
    """

    kind: int
    params: Array


@runtime_checkable
class Path(Protocol):
    """What the controller needs of a path. ``motion_time`` [s]: the path is at rest after it."""

    @property
    def motion_time(self) -> float: ...  # read-only: an attribute or a property satisfies it

    def position(self, t: float) -> Array: ...
    def velocity(self, t: float) -> Array: ...
    def acceleration(self, t: float) -> Array: ...


def kinematics(path: Path, t: float) -> Array:
    """Rows p_d, p_d', p_d'' at ``t`` [s], shape (3, 3) [m, m/s, m/s^2]: one call of the path's
    own ``kinematics`` when the class that defines it also defines the three methods (a subclass
    that overrides ``position`` alone is evaluated through its methods)."""
    if _defined_by(type(path), "kinematics") is not None and all(
        _defined_by(type(path), m) is _defined_by(type(path), "kinematics")
        for m in ("position", "velocity", "acceleration")
    ):
        return cast("_Compiled", path).kinematics(t)  # its class defines kinematics (checked above)
    return np.array([path.position(t), path.velocity(t), path.acceleration(t)])


def _defined_by(cls: type, name: str) -> type | None:
    """The class in ``cls``'s MRO whose own namespace defines ``name``."""
    return next((c for c in cls.__mro__ if name in c.__dict__), None)


def sample(path: Path, times: Array) -> Array:
    """p_d at each of ``times`` [s], shape (len(times), 3)."""
    return np.array([path.position(float(t)) for t in times])


@njit
def path_rows(model: PathModel, t: float, out: Array) -> None:
    """Rows p_d [m], p_d' [m/s], p_d'' [m/s^2] at ``t`` [s] into ``out`` (3, 3), world frame.

    Timing (both kinds): s(t) = (1 - cos w t) / 2 on [0, pi / w], at rest (s = 0 or 1) outside.

    Args:
        model: ``kind`` :data:`PATH_ARC`: the arc of eq. (20), p_d = centre + r (cos phi, sin phi, 0)
            with phi = phi0 + theta_f s, ``params`` = (w [rad/s], r [m], theta_f [rad], phi0 [rad],
            centre (3,) [m]); :data:`PATH_LINE`: p_d = start + s (end - start), ``params`` =
            (w [rad/s], start (3,) [m], end (3,) [m]).
    """
    kind, c = model.kind, model.params
    w = c[0]
    if t <= 0.0:  # s(t) = (1 - cos w t) / 2 on [0, pi / w], at rest outside
        s, ds, dds = 0.0, 0.0, 0.0
    elif t >= math.pi / w:
        s, ds, dds = 1.0, 0.0, 0.0
    else:
        cw, sw = math.cos(w * t), math.sin(w * t)
        s, ds, dds = 0.5 * (1.0 - cw), 0.5 * w * sw, 0.5 * w * w * cw
    if kind == PATH_ARC:  # (20): phi = phi0 + theta_f s; centre + r (cos, sin, 0)
        r, th = c[1], c[2]
        phi, dphi, ddphi = c[3] + th * s, th * ds, th * dds
        cp, sp = math.cos(phi), math.sin(phi)
        out[0, 0], out[0, 1], out[0, 2] = c[4] + r * cp, c[5] + r * sp, c[6]
        out[1, 0], out[1, 1], out[1, 2] = -r * dphi * sp, r * dphi * cp, 0.0
        d2 = dphi * dphi
        out[2, 0], out[2, 1], out[2, 2] = r * (-ddphi * sp - d2 * cp), r * (ddphi * cp - d2 * sp), 0.0
    else:  # start + s (end - start)
        for i in range(3):
            d = c[4 + i] - c[1 + i]
            out[0, i] = c[1 + i] + s * d
            out[1, i] = ds * d
            out[2, i] = dds * d


def compiled_path(path: Path) -> PathModel:
    """The :class:`PathModel` of a path :func:`path_rows` evaluates (the library's own paths,
    exactly their types: a subclass may override a method), else kind :data:`PATH_PYTHON` with
    the parameters [0.0]."""
    if type(path) is ArcPath or type(path) is LinePath:
        return path.model
    return _PYTHON


def _check_w(w: float) -> float:
    if not (math.isfinite(w) and w > 0):
        raise PathError(f"path frequency w must be > 0 [rad/s], got {w}")
    return float(w)


def _read_only(a: Array) -> Array:
    a.setflags(write=False)
    return a


_PYTHON = PathModel(PATH_PYTHON, _read_only(np.zeros(1)))


class _Compiled:
    """Position, velocity and acceleration of a path evaluated by :func:`path_rows`."""

    kind: int

    @cached_property
    def parameters(self) -> Array:
        """The parameters :func:`path_rows` reads (see there), float64."""
        raise NotImplementedError

    @cached_property
    def model(self) -> PathModel:
        """The path as :func:`path_rows` reads it (its parameters copied, read-only)."""
        return PathModel(self.kind, _read_only(self.parameters.copy()))

    def kinematics(self, t: float) -> Array:
        """Rows p_d [m], p_d' [m/s], p_d'' [m/s^2] at ``t`` [s], shape (3, 3)."""
        out = np.empty((3, 3))
        path_rows(self.model, float(t), out)
        return out

    def position(self, t: float) -> Array:
        """p_d(t) [m], shape (3,)."""
        return self.kinematics(t)[0]

    def velocity(self, t: float) -> Array:
        """p_d'(t) [m/s], shape (3,)."""
        return self.kinematics(t)[1]

    def acceleration(self, t: float) -> Array:
        """p_d''(t) [m/s^2], shape (3,)."""
        return self.kinematics(t)[2]


def _point(p: tuple[float, float, float]) -> str:
    """A point [m] rounded to 0.1 mm, as ``(x, y, z)``."""
    return "(" + ", ".join(f"{round(float(c), 4):g}" for c in p) + ")"


@dataclass(frozen=True)
class ArcPath(_Compiled):
    """The rest-to-rest circular arc of eq. (20) in the x-y plane.

    phi(t) = phi0 + (theta_f / 2)(1 - cos w t) for 0 <= t <= pi / w, then phi0 + theta_f.

    Attributes:
        radius: r [m] (2.25 in the paper).
        theta_f: swept angle theta_f [rad] (pi / 4).
        w: w [rad/s] (0.2 pi for the gravity cases).
        phi0: start angle [rad].
        centre: circle centre [m], shape (3,).
    """

    radius: float = 2.25
    theta_f: float = math.pi / 4
    w: float = 0.2 * math.pi
    phi0: float = 0.0
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = PATH_ARC

    def __post_init__(self) -> None:
        _check_w(self.w)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise PathError(f"arc radius must be > 0 [m], got {self.radius}")

    @property
    def motion_time(self) -> float:
        """pi / w [s]: at rest after it."""
        return math.pi / self.w

    def __str__(self) -> str:
        """The arc in a user's units, rounded: radius [m], swept and start angles [deg], centre [m],
        w [rad/s] as a multiple of pi and the motion time [s]."""
        return (
            f"arc of radius {self.radius:.4g} m through {math.degrees(self.theta_f):.4g} deg from "
            f"{math.degrees(self.phi0):.4g} deg about {_point(self.centre)} m, w = {self.w / math.pi:.4g} pi rad/s "
            f"({self.motion_time:.4g} s)"
        )

    @cached_property
    def parameters(self) -> Array:
        """(w [rad/s], r [m], theta_f [rad], phi0 [rad], centre (3,) [m]) for :func:`path_rows`."""
        return np.array([self.w, self.radius, self.theta_f, self.phi0, *self.centre], dtype=np.float64)


@dataclass(frozen=True)
class LinePath(_Compiled):
    """A straight line from ``start`` to ``end`` [m] with the arc's rest-to-rest timing."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    w: float = 0.2 * math.pi
    kind = PATH_LINE

    def __post_init__(self) -> None:
        _check_w(self.w)

    @property
    def motion_time(self) -> float:
        """pi / w [s]: at rest after it."""
        return math.pi / self.w

    def __str__(self) -> str:
        """The line in a user's units, rounded: its end points [m], length [m], w [rad/s] as a
        multiple of pi and the motion time [s]."""
        length = math.dist(self.start, self.end)
        return (
            f"line from {_point(self.start)} to {_point(self.end)} m ({length:.4g} m), "
            f"w = {self.w / math.pi:.4g} pi rad/s ({self.motion_time:.4g} s)"
        )

    @cached_property
    def parameters(self) -> Array:
        """(w [rad/s], start (3,) [m], end (3,) [m]) for :func:`path_rows`."""
        return np.array([self.w, *self.start, *self.end], dtype=np.float64)
