"""End-effector paths: the protocol any path follows, the rest-to-rest arc of eq. (20), a line.

A path gives the desired end-effector position p_d(t) [m], velocity p_d'(t) [m/s] and
acceleration p_d''(t) [m/s^2] in the world frame, each shape (3,). ``Edot = p_d''`` in eq. (8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..exceptions import PathError

Array = NDArray[np.float64]


@runtime_checkable
class Path(Protocol):
    """What the controller needs of a path. ``motion_time`` [s]: the path is at rest after it."""

    motion_time: float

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
        return path.kinematics(t)  # type: ignore[attr-defined, no-any-return]
    return np.array([path.position(t), path.velocity(t), path.acceleration(t)])


def _defined_by(cls: type, name: str) -> type | None:
    """The class in ``cls``'s MRO whose own namespace defines ``name``."""
    return next((c for c in cls.__mro__ if name in c.__dict__), None)


def sample(path: Path, times: Array) -> Array:
    """p_d at each of ``times`` [s], shape (len(times), 3)."""
    return np.array([path.position(float(t)) for t in times])


def _profile(t: float, w: float) -> tuple[float, float, float]:
    """s(t) = (1 - cos w t) / 2 on [0, pi/w], rest outside; returns (s, s', s'')."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= math.pi / w:
        return 1.0, 0.0, 0.0
    c, s = math.cos(w * t), math.sin(w * t)
    return 0.5 * (1.0 - c), 0.5 * w * s, 0.5 * w * w * c


def _check_w(w: float) -> float:
    if not (math.isfinite(w) and w > 0):
        raise PathError(f"path frequency w must be > 0 [rad/s], got {w}")
    return float(w)


@dataclass(frozen=True)
class ArcPath:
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

    def __post_init__(self) -> None:
        _check_w(self.w)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise PathError(f"arc radius must be > 0 [m], got {self.radius}")

    @property
    def motion_time(self) -> float:
        return math.pi / self.w

    def _phi(self, t: float) -> tuple[float, float, float]:
        s, ds, dds = _profile(t, self.w)
        return self.phi0 + self.theta_f * s, self.theta_f * ds, self.theta_f * dds

    # component by component in floats (one array per call: the closed loop calls these at every
    # right-hand side): centre + r (cos, sin, 0), r phi' (-sin, cos, 0), r (phi'' (-sin, cos, 0) - phi'^2 (cos, sin, 0))
    def position(self, t: float) -> Array:
        phi = self._phi(t)[0]
        cx, cy, cz = self.centre
        r = self.radius
        return np.array((cx + r * math.cos(phi), cy + r * math.sin(phi), cz + r * 0.0))

    def velocity(self, t: float) -> Array:
        phi, dphi, _ = self._phi(t)
        k = self.radius * dphi
        return np.array((k * -math.sin(phi), k * math.cos(phi), k * 0.0))

    def acceleration(self, t: float) -> Array:
        phi, dphi, ddphi = self._phi(t)
        c, s = math.cos(phi), math.sin(phi)
        r, d2 = self.radius, dphi * dphi
        return np.array((r * (ddphi * -s - d2 * c), r * (ddphi * c - d2 * s), r * (ddphi * 0.0 - d2 * 0.0)))


@dataclass(frozen=True)
class LinePath:
    """A straight line from ``start`` to ``end`` [m] with the arc's rest-to-rest timing."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    w: float = 0.2 * math.pi

    def __post_init__(self) -> None:
        _check_w(self.w)

    @property
    def motion_time(self) -> float:
        return math.pi / self.w

    def position(self, t: float) -> Array:
        s = _profile(t, self.w)[0]
        return np.array(self.start) + s * (np.array(self.end) - np.array(self.start))

    def velocity(self, t: float) -> Array:
        return _profile(t, self.w)[1] * (np.array(self.end) - np.array(self.start))

    def acceleration(self, t: float) -> Array:
        return _profile(t, self.w)[2] * (np.array(self.end) - np.array(self.start))
