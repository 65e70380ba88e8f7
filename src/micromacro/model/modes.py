"""Assumed-mode shapes of a uniform Euler-Bernoulli beam clamped at its root.

Two families (docs/method.md, "Mode shapes"):

``clamped-free``
    The cantilever's own modes, roots of ``1 + cos(bL) cosh(bL) = 0`` (b1 L = 1.8751).
``clamped-mass``
    The exact modes of the beam carrying a rigid body at its tip (mass ``Mt`` [kg], first moment
    ``S = Mt c`` [kg m] of its centre of mass at ``c`` beyond the tip along the beam, rotary
    inertia ``Jt`` [kg m^2] about the bending axis through the tip), as in De Luca and
    Siciliano's closed-form model. With ``Mt = S = Jt = 0`` they are the clamped-free modes.

Every shape is the textbook ``phi(x) = a1 (cosh bx - cos bx) + a2 (sinh bx - sin bx)`` (clamped
root: ``phi(0) = phi'(0) = 0``) normalised so that ``phi(L) = 1``: the modal amplitude is the tip
deflection in metres. Tip boundary conditions with ``lam = omega^2 / EI = b^4 / rho``:

    phi''(L)  - lam (Jt phi'(L) + S phi(L))  = 0     (moment)
    phi'''(L) + lam (Mt phi(L) + S phi'(L))  = 0     (shear)

Numerically stable form (issue 12, "modes without round-off"). In the textbook form the terms
grow like ``e^(bL)`` and cancel (``a1 + a2 = O(e^(-bL))``): beyond about ten modes the roots and
the shapes drown in round-off. Here, with ``z = b x``, ``lam_L = b L`` and ``eps = e^(-bL)``, every
shape is written on two clamped-root functions bounded by 1 + sqrt(2) on [0, L]:

    g1(x) = e^(b (x - L)) - eps (cos z + sin z)  = eps ((cosh z - cos z) + (sinh z - sin z))
    g2(x) = e^(-b x)      - cos z + sin z        =     (cosh z - cos z) - (sinh z - sin z)

    phi(x) = A g1(x) + B g2(x),   a1 = A eps + B,   a2 = A eps - B

No term grows like ``e^(bL)``: shapes, slopes and curvatures of any mode are evaluated to round-off
relative to their size. The frequency equation is the determinant of the tip conditions acting on
``(A, B)``, each row made dimensionless (divided by ``b^2`` and ``b^3``) and by the positive
factors ``1 + j (bL)^3 + |s| (bL)^2`` and ``1 + mu bL + |s| (bL)^2`` (``mu = Mt / (rho L)``,
``s = S / (rho L^2)``, ``j = Jt / (rho L^3)``): it is O(1) for every ``bL`` (``-2 cos bL + O(eps)``
for the free tip), which is ``-2 eps`` times the textbook determinant up to those factors.

Roots are isolated by counting, not by scanning: the Wittrick-Williams algorithm (Wittrick and
Williams 1971, Q. J. Mech. Appl. Math. 24, 263) gives the number of roots below ``bL`` exactly as
the number of clamped-clamped roots below it (``cos bL = 1 / cosh bL``, one in each
``(k pi, (k + 1) pi)``, k >= 1) plus the number of negative eigenvalues of the tip's dynamic
stiffness ``D(omega) - omega^2 [[Mt, S], [S, Jt]]`` (by congruence, of ``W^T (R - omega^2 M W)``
with ``W`` the tip displacement and slope of ``(g1, g2)`` and ``R`` their tip force and moment, so
that nothing is divided; counted from its determinant's and trace's signs). Bisection on that
count yields one interval per root, refined with brentq on the scaled determinant: no root is
missed, none is returned twice. Where double precision cannot deliver a mode (roots that cannot be
told apart, a mode with a node at the tip, which phi(L) = 1 cannot normalise, a tip body ~1e24
times heavier than the beam) a :class:`ParameterError` names the mode (and the link, if given).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from ..exceptions import ParameterError

SHAPES = ("clamped-free", "clamped-mass")
_GAUSS_POINTS = 400  # Gauss-Legendre points for the stiffness integrals (exact to ~1e-13)
_GAUSS_PER_BL = 2.0  # more points per unit b_max L beyond 400 (curvature products oscillate at 2 b)
_COUNT_STEP = math.pi / 4  # [-] step in bL of the root count's scan (roots are ~pi apart)
# [-] the scan's points are (i + offset) step: never at (k + 1/2) pi, where the clamped-clamped
# roots lie within e^(-bL) and the count would be decided by round-off
_COUNT_OFFSET = 0.5 * (3.0 - math.sqrt(5.0))
_MAX_BISECTIONS = 60  # splitting two roots closer than 2^-60 of the scan step is refused
_MIN_SEPARATION = 1e-8  # [-] relative gap below which two roots are refused as indistinct
_MIN_BL = 1e-6  # [-] smallest first root bL accepted (b1 L ~ (3 rho L / Mt)^(1/4): Mt ~ 3e24 rho L)
_TIP_NODE_TOL = 1e-8  # [-] smallest |phi(L)| / max |phi| for the normalisation phi(L) = 1
_RESIDUAL_TOL = 1e-8  # [-] largest tip-condition residual of a shape, relative to the larger row
_NODE_SAMPLES_PER_BL = 8  # samples per unit bL (plus 17) where max |phi| is estimated
_INERTIA_TOL = 1e-12  # [-] relative slack on Mt Jt >= S^2 (a point mass off the tip is on it)

# d^n/dz^n of (cos z, sin z) = (cos, sin) combinations: n mod 4 -> ((cos, sin) of cos^(n), of sin^(n))
_TRIG_DERIVATIVES = (
    ((1.0, 0.0), (0.0, 1.0)),
    ((0.0, -1.0), (1.0, 0.0)),
    ((-1.0, 0.0), (0.0, -1.0)),
    ((0.0, 1.0), (-1.0, 0.0)),
)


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


def _where(link: str | None) -> str:
    return f"link {link!r}: " if link else ""


def _tip_ratios(length: float, rho: float, tip: TipBody, link: str | None) -> tuple[float, float, float]:
    """(mu, s, j) = (Mt / (rho L), S / (rho L^2), Jt / (rho L^3)) [-]; refuses a non-physical body
    (its mass matrix [[Mt, S], [S, Jt]] must be positive semi-definite)."""
    if not (math.isfinite(length) and length > 0.0 and math.isfinite(rho) and rho > 0.0):
        raise ParameterError(
            f"{_where(link)}beam length [m] and rho A [kg/m] must be finite and > 0, got {length}, {rho}"
        )
    mt, s, jt = float(tip.mass), float(tip.first_moment), float(tip.inertia)
    physical = all(map(math.isfinite, (mt, s, jt))) and mt >= 0.0 and jt >= 0.0
    if not physical or mt * jt - s * s < -_INERTIA_TOL * max(mt * jt, s * s):
        raise ParameterError(
            f"{_where(link)}the tip body must have finite mass >= 0 [kg], rotary inertia >= 0 [kg m^2] and "
            f"Mt Jt >= S^2; got Mt = {mt}, S = {s} [kg m], Jt = {jt}"
        )
    return mt / (rho * length), s / (rho * length**2), jt / (rho * length**3)


def _stable_basis(bl: NDArray | float, xi: NDArray | float, order: int) -> tuple[NDArray, NDArray]:
    """``d^n g_i / dz^n`` (z = b x) of the stable clamped-root functions at ``xi = x / L``, for
    ``bl = b L``; ``bl`` and ``xi`` broadcast together (module docstring)."""
    bl, xi = np.asarray(bl, dtype=float), np.asarray(xi, dtype=float)
    z = bl * xi
    u, v, eps = np.exp(z - bl), np.exp(-z), np.exp(-bl)
    cos, sin = np.cos(z), np.sin(z)
    (cc, cs), (sc, ss) = _TRIG_DERIVATIVES[order % 4]
    dcos, dsin = cc * cos + cs * sin, sc * cos + ss * sin
    return u - eps * (dcos + dsin), (-1.0) ** order * v - dcos + dsin


def _tip_values(bl: float) -> NDArray[np.float64]:
    """``G[n, i] = d^n g_i / dz^n`` at the tip, n = 0..3, shape (4, 2)."""
    return np.array([np.array(_stable_basis(bl, 1.0, n), dtype=float) for n in range(4)])


def _tip_rows(bl: float, ratios: tuple[float, float, float]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The dimensionless moment and shear conditions acting on (A, B) (module docstring), unscaled."""
    mu, s, j = ratios
    g = _tip_values(bl)
    moment = g[2] - j * bl**3 * g[1] - s * bl**2 * g[0]
    shear = g[3] + mu * bl * g[0] + s * bl**2 * g[1]
    return moment, shear


def _scaled_rows(bl: float, ratios: tuple[float, float, float]) -> NDArray[np.float64]:
    """The tip conditions, rows divided by positive factors so that they stay O(1), shape (2, 2)."""
    mu, s, j = ratios
    moment, shear = _tip_rows(bl, ratios)
    return np.array([moment / (1.0 + j * bl**3 + abs(s) * bl**2), shear / (1.0 + mu * bl + abs(s) * bl**2)])


def _frequency_determinant(bl: float, ratios: tuple[float, float, float]) -> float:
    """The scaled frequency equation in ``bl = b L``: O(1), zero exactly at the beam's roots."""
    m = _scaled_rows(bl, ratios)
    return float(m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0])


def _clamped_clamped_count(bl: float) -> int:
    """Number of roots of ``cos x cosh x = 1`` in (0, bl): one in each (k pi, (k + 1) pi), k >= 1,
    located by the sign of the stable form ``cos x - 1 / cosh x`` (which is (-1)^k at k pi)."""
    m = math.floor(bl / math.pi)
    if m < 1:
        return 0
    f = math.cos(bl) - (2.0 * math.exp(-bl) / (1.0 + math.exp(-2.0 * bl)))
    return m - 1 + (1 if (-1.0) ** m * f < 0.0 else 0)


def _root_count(bl: float, ratios: tuple[float, float, float]) -> int:
    """Number of roots of the frequency equation in (0, bl) (Wittrick-Williams, module docstring).

    The negative eigenvalues of the symmetric 2x2 ``Q = W^T X`` are counted from the sign of its
    determinant, ``det W det X`` with ``det X = bl^5 det(moment; shear)`` taken from the scaled
    frequency determinant (accurate to round-off relative to itself even when the tip body's
    inertia terms dwarf the beam's stiffness), and, when that is positive, from its trace (the two
    eigenvalues then share its sign, so that it has no cancellation)."""
    g = _tip_values(bl)
    w = np.array([g[0], bl * g[1]])  # tip displacement / L and slope per unit (A, B)
    det_q = float(w[0, 0] * w[1, 1] - w[0, 1] * w[1, 0]) * _frequency_determinant(bl, ratios)
    if det_q < 0.0:
        negative = 1
    else:
        moment, shear = _tip_rows(bl, ratios)
        x = np.array([-(bl**3) * shear, bl**2 * moment])  # (force L^2 / EI, moment L / EI) less inertia
        trace = float(np.trace(w.T @ x))
        if det_q > 0.0:
            negative = 2 if trace < 0.0 else 0
        else:  # on a root: one eigenvalue is zero (not counted), the other has the trace's sign
            negative = 1 if trace < 0.0 else 0
    return _clamped_clamped_count(bl) + negative


def _isolate(count: int, ratios: tuple[float, float, float], link: str | None) -> list[tuple[float, float]]:
    """One interval (a, b] of bL per root, each holding exactly that root, for the first ``count``."""
    found: list[tuple[float, float]] = []

    def split(a: float, na: int, b: float, nb: int, depth: int) -> None:
        if nb <= na:
            return
        if nb == na + 1:
            found.append((a, b))
            return
        if depth >= _MAX_BISECTIONS:
            raise ParameterError(
                f"{_where(link)}modes {na + 1} to {nb} of the beam have frequencies that cannot be told apart "
                f"(b L within [{a:.17g}, {b:.17g}]); use fewer modes or the other mode shape"
            )
        mid = 0.5 * (a + b)
        nm = _root_count(mid, ratios)
        if not na <= nm <= nb:
            raise ParameterError(
                f"{_where(link)}the count of the beam's roots is inconsistent ({na}, {nm}, {nb} below b L = {a:.6g}, "
                f"{mid:.6g}, {b:.6g}): modes {na + 1} to {nb} cannot be computed in double precision"
            )
        split(a, na, mid, nm, depth + 1)
        split(mid, nm, b, nb, depth + 1)

    a, na, i = 0.0, 0, 0
    while len(found) < count:
        b = (i + _COUNT_OFFSET) * _COUNT_STEP
        i += 1
        nb = _root_count(b, ratios)
        # a count cannot drop, and the k-th root lies below the k-th clamped-clamped one, below
        # (k + 1) pi (adding constraints raises every root): otherwise the evaluation is broken
        if nb < na or b > (count + 1) * math.pi + _COUNT_STEP:
            raise ParameterError(
                f"{_where(link)}the count of the beam's roots is inconsistent ({na} below b L = {a:.6g}, {nb} below "
                f"{b:.6g}): mode {min(len(found) + 1, count)} cannot be computed in double precision"
            )
        split(a, na, b, nb, 0)
        a, na = b, nb
    found = found[:count]
    lo, hi = found[0]
    if lo == 0.0:  # the frequency equation vanishes trivially at b = 0: start right of it
        lo = 0.5 * hi
        while _root_count(lo, ratios) > 0:
            lo *= 0.5
            if lo < _MIN_BL:
                raise ParameterError(
                    f"{_where(link)}mode 1 has b L below {_MIN_BL:g}: the tip body is too heavy for the beam's modes"
                )
        found[0] = (lo, hi)
    return found


def frequency_parameters(
    count: int, length: float, rho: float, tip: TipBody | None = None, *, link: str | None = None
) -> NDArray[np.float64]:
    """The first ``count`` roots b_k [1/m] of the beam's frequency equation (strictly ascending).

    Args:
        count: number of modes.
        length: L [m].
        rho: mass per unit length rho A [kg/m].
        tip: the tip body; ``None`` for a free tip.
        link: the link's name, for error messages only.

    Raises:
        ParameterError: a non-physical beam or tip body, or roots that cannot be isolated or told
            apart in double precision (the message names the modes).
    """
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise ParameterError(f"{_where(link)}number of modes must be an integer >= 1, got {count!r}")
    ratios = _tip_ratios(length, rho, tip or TipBody(), link)

    def det(bl: float) -> float:
        return _frequency_determinant(bl, ratios)

    roots = []
    for k, (a, b) in enumerate(_isolate(count, ratios, link), start=1):
        fa, fb = det(a), det(b)
        if fb == 0.0:
            roots.append(b)
        elif fa * fb < 0.0:
            roots.append(brentq(det, a, b, xtol=1e-14, rtol=1e-15))
        else:
            raise ParameterError(
                f"{_where(link)}mode {k}: the frequency equation does not change sign across its root "
                f"(b L in ({a:.12g}, {b:.12g}]); the mode cannot be computed in double precision"
            )
    bl = np.array(roots)
    gaps = np.diff(bl) / bl[1:]
    if np.any(gaps <= _MIN_SEPARATION):
        k = int(np.argmax(gaps <= _MIN_SEPARATION)) + 1
        raise ParameterError(
            f"{_where(link)}modes {k} and {k + 1} have b L = {bl[k - 1]:.17g} and {bl[k]:.17g}, closer than "
            f"{_MIN_SEPARATION:g} relative: their shapes cannot be told apart"
        )
    return bl / length


@dataclass(frozen=True)
class ModeSet:
    """Mode shapes phi_k of one beam, each normalised to phi_k(L) = 1 (frozen; ``beta`` and
    ``weights`` are read-only copies).

    Attributes:
        length: L [m].
        beta: b_k [1/m], shape (k,), strictly ascending.
        weights: (A_k, B_k) [-] of each mode on the stable functions (g1, g2) of the module
            docstring, shape (k, 2).
        shape: the family name.
    """

    length: float
    beta: NDArray[np.float64]
    weights: NDArray[np.float64]
    shape: str

    def __post_init__(self) -> None:
        beta = np.array(self.beta, dtype=float).reshape(-1)
        weights = np.array(self.weights, dtype=float)
        if weights.shape != (beta.size, 2):
            raise ParameterError(
                f"ModeSet: weights must have shape ({beta.size}, 2) (one (A, B) per mode), got {weights.shape}"
            )
        if self.shape not in SHAPES:
            raise ParameterError(f"unknown mode shape {self.shape!r}; valid shapes: {', '.join(SHAPES)}")
        beta.setflags(write=False)
        weights.setflags(write=False)
        object.__setattr__(self, "beta", beta)
        object.__setattr__(self, "weights", weights)

    @property
    def count(self) -> int:
        return len(self.beta)

    @property
    def coef(self) -> NDArray[np.float64]:
        """The textbook coefficients (a1, a2) per mode, shape (k, 2) (a1 = A eps + B, a2 = A eps - B,
        eps = e^(-b L)). For information only: evaluating the textbook form with them loses the
        shape to round-off beyond about ten modes; use :meth:`evaluate`."""
        eps = np.exp(-self.beta * self.length)
        a, b = self.weights[:, 0], self.weights[:, 1]
        return np.column_stack([a * eps + b, a * eps - b])

    def evaluate(self, x: NDArray[np.float64] | float, order: int = 0) -> NDArray[np.float64]:
        """``d^order phi_k / dx^order`` [1/m^order] (phi per metre of tip deflection) at ``x`` [m]
        (in [0, L]); shape (len(x), k). ``order``: any integer >= 0."""
        if not isinstance(order, (int, np.integer)) or order < 0:
            raise ParameterError(f"derivative order must be an integer >= 0, got {order!r}")
        xs = np.atleast_1d(np.asarray(x, dtype=float))
        bl = self.beta * self.length
        g1, g2 = _stable_basis(bl[None, :], xs[:, None] / self.length, int(order))
        return self.beta[None, :] ** order * (self.weights[:, 0] * g1 + self.weights[:, 1] * g2)

    def curvature_gram(self) -> NDArray[np.float64]:
        """``int_0^L phi_k'' phi_l'' dx`` [1/m^3], shape (k, k): K = EI times this."""
        points = max(_GAUSS_POINTS, math.ceil(_GAUSS_PER_BL * float(self.beta[-1]) * self.length) + 100)
        nodes, weights = _gauss_legendre(points)
        x = 0.5 * self.length * (nodes + 1.0)
        w = 0.5 * self.length * weights
        d2 = self.evaluate(x, 2)
        return d2.T @ (w[:, None] * d2)


@functools.lru_cache(maxsize=16)
def _gauss_legendre(points: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """numpy's Gauss-Legendre nodes and weights on [-1, 1] (read-only), kept: a rule of a few
    hundred points costs numpy an eigenvalue problem of that size (about 0.1 s), and every robot
    built with the same modes asks for the same rule."""
    nodes, weights = np.polynomial.legendre.leggauss(points)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


def _mode_weights(bl: float, ratios: tuple[float, float, float], k: int, link: str | None) -> NDArray[np.float64]:
    """(A, B) of the mode with root ``bl``: the null vector of the tip conditions, normalised to
    phi(L) = 1; refuses a mode whose tip is (nearly) a node or whose conditions are not met."""
    m = _scaled_rows(bl, ratios)
    big, other = (m[0], m[1]) if np.abs(m[0]).sum() >= np.abs(m[1]).sum() else (m[1], m[0])
    ab = np.array([big[1], -big[0]])
    # both rows vanish on (A, B) at a root; the smaller one may vanish for every (A, B) (the moment
    # row does when the tip is a node of the mode), so it is measured against the larger
    residual = abs(float(other @ ab)) / max(float(np.abs(big).sum() * np.abs(ab).sum()), 1e-300)
    if residual > _RESIDUAL_TOL:
        raise ParameterError(
            f"{_where(link)}mode {k} (b L = {bl:.12g}) misses its tip conditions by {residual:.2e} relative: "
            "the mode cannot be computed in double precision"
        )
    xi = np.linspace(0.0, 1.0, math.ceil(_NODE_SAMPLES_PER_BL * bl) + 17)
    g1, g2 = _stable_basis(bl, xi, 0)
    phi = ab[0] * g1 + ab[1] * g2
    tip, largest = float(phi[-1]), float(np.abs(phi).max())
    if abs(tip) < _TIP_NODE_TOL * largest:
        fewer = (
            f"use at most {k - 1} mode{'s' if k > 2 else ''} or clamped-free modes"
            if k > 1
            else "use clamped-free modes"
        )
        raise ParameterError(
            f"{_where(link)}mode {k} (b L = {bl:.12g}) has a node at the tip (|phi(L)| = {abs(tip) / largest:.1e} of "
            f"its largest value): it cannot be normalised to phi(L) = 1; {fewer}"
        )
    return ab / tip


def mode_set(
    shape: str, count: int, length: float, rho: float, tip: TipBody | None = None, *, link: str | None = None
) -> ModeSet:
    """Build ``count`` modes of the family ``shape`` for a beam of ``length`` [m] and ``rho``
    [kg/m]; ``tip`` is used by ``clamped-mass`` only; ``link`` names the link in error messages.

    Raises:
        ParameterError: an unknown shape, ``count < 1``, a non-physical beam or tip body, or a mode
            that cannot be computed in double precision (the message names the mode).
    """
    if shape not in SHAPES:
        raise ParameterError(f"{_where(link)}unknown mode shape {shape!r}; valid shapes: {', '.join(SHAPES)}")
    if count < 1:
        raise ParameterError(f"{_where(link)}number of modes must be >= 1, got {count}")
    body = tip if shape == "clamped-mass" and tip is not None else TipBody()
    beta = frequency_parameters(count, length, rho, body, link=link)
    ratios = _tip_ratios(length, rho, body, link)
    weights = np.array([_mode_weights(float(b) * length, ratios, k, link) for k, b in enumerate(beta, start=1)])
    return ModeSet(length=length, beta=beta, weights=weights, shape=shape)
