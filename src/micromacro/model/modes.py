"""Assumed-mode shapes of a uniform Euler-Bernoulli beam clamped at its root.

Two families (NOTES.md, "Mode shapes"):

``clamped-free``
    The cantilever's own modes, roots of ``1 + cos(bL) cosh(bL) = 0`` (b1 L = 1.8751).
``clamped-mass``
    The exact modes of the beam carrying a rigid body at its tip (mass ``Mt`` [kg], first moment
    ``S = Mt c`` [kg m] of its centre of mass at ``c`` beyond the tip along the beam, rotary
    inertia ``Jt`` [kg m^2] about the bending axis through the tip), as in De Luca and
    Siciliano's closed-form model. With ``Mt = S = Jt = 0`` they are the clamped-free modes.

Every shape is ``phi(x) = a1 (cosh bx - cos bx) + a2 (sinh bx - sin bx)`` (clamped root:
``phi(0) = phi'(0) = 0``) normalised so that ``phi(L) = 1``: the modal amplitude is the tip
deflection in metres. Tip boundary conditions with ``lam = omega^2 / EI = b^4 / rho``:

    phi''(L)  - lam (Jt phi'(L) + S phi(L))  = 0     (moment)
    phi'''(L) + lam (Mt phi(L) + S phi'(L))  = 0     (shear)
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from ..exceptions import ParameterError

SHAPES = ("clamped-free", "clamped-mass")
_GAUSS_POINTS = 400  # Gauss-Legendre points for the stiffness integrals (exact to ~1e-13)


@dataclass(frozen=True)
class TipBody:
    """Rigid body carried at a beam's tip, in the beam's bending plane.

    Attributes:
        mass: Mt [kg].
        first_moment: S = Mt c [kg m], c the body's centre of mass beyond the tip along the beam.
        inertia: Jt [kg m^2], rotary inertia about the bending axis through the tip.
    """

    mass: float = 0.0
    first_moment: float = 0.0
    inertia: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("mass", "[kg]"), ("first_moment", "[kg m]"), ("inertia", "[kg m^2]")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ParameterError(f"TipBody: {name} must be a finite number {unit}, got {value!r}")
        if self.mass < 0.0:
            raise ParameterError(f"TipBody: mass must be >= 0 [kg], got {self.mass}")


def _basis(beta: float, x: NDArray[np.float64], order: int) -> tuple[NDArray, NDArray]:
    """The two clamped-root functions c1 = cosh - cos, c2 = sinh - sin and their derivatives."""
    z = beta * x
    ch, sh, c, s = np.cosh(z), np.sinh(z), np.cos(z), np.sin(z)
    k = beta**order
    if order == 0:
        return ch - c, sh - s
    if order == 1:
        return k * (sh + s), k * (ch - c)
    if order == 2:
        return k * (ch + c), k * (sh + s)
    if order == 3:
        return k * (sh - s), k * (ch + c)
    raise ValueError(order)


def _tip_matrix(beta: float, length: float, rho: float, tip: TipBody) -> NDArray[np.float64]:
    """The 2x2 matrix of the tip boundary conditions acting on (a1, a2), rows scaled to O(1)."""
    x = np.array([length])
    f0 = np.array(_basis(beta, x, 0))[:, 0]
    f1 = np.array(_basis(beta, x, 1))[:, 0]
    f2 = np.array(_basis(beta, x, 2))[:, 0]
    f3 = np.array(_basis(beta, x, 3))[:, 0]
    lam = beta**4 / rho
    moment = f2 - lam * (tip.inertia * f1 + tip.first_moment * f0)
    shear = f3 + lam * (tip.mass * f0 + tip.first_moment * f1)
    scale = np.cosh(beta * length)
    return np.array([moment / (beta**2 * scale), shear / (beta**3 * scale)])


def frequency_parameters(count: int, length: float, rho: float, tip: TipBody | None = None) -> NDArray[np.float64]:
    """The first ``count`` roots b_k [1/m] of the beam's frequency equation (ascending).

    Args:
        count: number of modes.
        length: L [m].
        rho: mass per unit length rho A [kg/m].
        tip: the tip body; ``None`` for a free tip.
    """
    tip = tip or TipBody()

    def det(bl: float) -> float:
        return float(np.linalg.det(_tip_matrix(bl / length, length, rho, tip)))

    roots: list[float] = []
    grid = np.linspace(1e-3, np.pi * (count + 2), 400 * (count + 2))
    values = [det(b) for b in grid]
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if fa == 0.0:
            roots.append(a)
        elif fa * fb < 0.0:
            roots.append(brentq(det, a, b, xtol=1e-14, rtol=1e-15))
        if len(roots) == count:
            break
    if len(roots) < count:
        raise ParameterError(f"found only {len(roots)} of {count} beam modes")
    return np.array(roots) / length


@dataclass(frozen=True)
class ModeSet:
    """Mode shapes phi_k of one beam, each normalised to phi_k(L) = 1 (frozen; ``beta`` and
    ``coef`` are read-only copies).

    Attributes:
        length: L [m].
        beta: b_k [1/m], shape (k,).
        coef: (a1, a2) per mode, shape (k, 2).
        shape: the family name.
    """

    length: float
    beta: NDArray[np.float64]
    coef: NDArray[np.float64]
    shape: str

    def __post_init__(self) -> None:
        beta = np.array(self.beta, dtype=float).reshape(-1)
        coef = np.array(self.coef, dtype=float)
        if coef.shape != (beta.size, 2):
            raise ParameterError(
                f"ModeSet: coef must have shape ({beta.size}, 2) (one (a1, a2) per mode), got {coef.shape}"
            )
        if self.shape not in SHAPES:
            raise ParameterError(f"unknown mode shape {self.shape!r}; valid shapes: {', '.join(SHAPES)}")
        beta.setflags(write=False)
        coef.setflags(write=False)
        object.__setattr__(self, "beta", beta)
        object.__setattr__(self, "coef", coef)

    @property
    def count(self) -> int:
        return len(self.beta)

    def evaluate(self, x: NDArray[np.float64] | float, order: int = 0) -> NDArray[np.float64]:
        """``d^order phi_k / dx^order`` at ``x`` [m]; shape (len(x), k)."""
        xs = np.atleast_1d(np.asarray(x, dtype=float))
        out = np.empty((xs.size, self.count))
        for k, (b, (a1, a2)) in enumerate(zip(self.beta, self.coef, strict=True)):
            c1, c2 = _basis(float(b), xs, order)
            out[:, k] = a1 * c1 + a2 * c2
        return out

    def curvature_gram(self) -> NDArray[np.float64]:
        """``int_0^L phi_k'' phi_l'' dx`` [1/m^3], shape (k, k): K = EI times this."""
        nodes, weights = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
        x = 0.5 * self.length * (nodes + 1.0)
        w = 0.5 * self.length * weights
        d2 = self.evaluate(x, 2)
        return d2.T @ (w[:, None] * d2)


def mode_set(shape: str, count: int, length: float, rho: float, tip: TipBody | None = None) -> ModeSet:
    """Build ``count`` modes of the family ``shape`` for a beam of ``length`` [m] and ``rho``
    [kg/m]; ``tip`` is used by ``clamped-mass`` only."""
    if shape not in SHAPES:
        raise ParameterError(f"unknown mode shape {shape!r}; valid shapes: {', '.join(SHAPES)}")
    if count < 1:
        raise ParameterError(f"number of modes must be >= 1, got {count}")
    body = tip if shape == "clamped-mass" and tip is not None else TipBody()
    beta = frequency_parameters(count, length, rho, body)
    coef = np.empty((count, 2))
    for k, b in enumerate(beta):
        m = _tip_matrix(float(b), length, rho, body)
        # null vector of the (numerically) singular 2x2 matrix
        row = m[0] if np.abs(m[0]).sum() >= np.abs(m[1]).sum() else m[1]
        a = np.array([row[1], -row[0]])
        c1, c2 = _basis(float(b), np.array([length]), 0)
        tip_value = a[0] * c1[0] + a[1] * c2[0]
        coef[k] = a / tip_value
    return ModeSet(length=length, beta=beta, coef=coef, shape=shape)
