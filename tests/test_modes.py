"""model/modes.py against an independent high-precision evaluation and against beam theory, for
up to 30 modes (issue 12, "modes without round-off").

References are computed here, never taken from numbers the library printed:

- the textbook closed form ``phi = a1 (cosh - cos) + a2 (sinh - sin)``, its tip conditions and its
  frequency determinant evaluated with mpmath, carrying 50 significant digits through the
  cancellation of the ``e^(bL)`` terms (the working precision adds the digits that cancel);
- orthogonality of the exact modes in the mass operator of beam plus tip body and in the strain
  energy, and the Rayleigh quotient of each mode, by composite Gauss-Legendre quadrature written
  here (not modes.py's own integrals);
- the Euler-Bernoulli static tip deflection of a cantilever, through the public robot API.
"""

from __future__ import annotations

import functools
import math
import re
import xml.etree.ElementTree as ET

import mpmath
import numpy as np
import pytest
from conftest import PAPER_URDF, cantilever_urdf, tip_boundary_determinant
from scipy.optimize import brentq

import micromacro as mm
from micromacro.exceptions import ParameterError
from micromacro.model.modes import ModeSet, TipBody, mode_set

COUNT = 30  # modes compared against the reference
DIGITS = 50  # significant digits the reference keeps after cancellation
TOL_ROOT = 1e-8  # relative, b_k (the requirement; observed below 1e-15)
TOL_SHAPE = 1e-8  # relative to the largest |d^n phi_k / dx^n| on the samples (observed below 4e-12)
TOL_ORTHOGONAL = 1e-10  # normalised off-diagonal of the mass and stiffness Gram matrices
TOL_RAYLEIGH = 1e-10  # relative, int phi''^2 dx against b^4 / rho times the modal mass
SAMPLES = np.concatenate([np.linspace(0.0, 1.0, 21), [0.0123, 0.31415, 0.777, 0.9876]])  # x / L

L_TEST, RHO_TEST = 1.3, 2.7  # [m], [kg/m] of the beam of the non-paper cases
PAPER_SEGMENTS = 32  # segments per flexible link when the paper arm is built with COUNT modes


# ---------------------------------------------------------------- the paper arm's tip bodies
def _paper_tip(link: str) -> tuple[float, float, TipBody]:
    """(L [m], rho [kg/m], tip body) of a flexible link of the paper URDF, read here from the file:
    every body outboard of ``link`` as seen from its tip for bending about z (the arm is planar
    along x at zero angles, all rpy zero), Jt about the tip: sum of izz + m ((x - L)^2 + y^2)."""
    root = ET.parse(PAPER_URDF).getroot()
    joints = root.findall("joint")
    links = {lk.get("name"): lk for lk in root.findall("link")}

    def xyz(el: ET.Element | None) -> np.ndarray:
        o = None if el is None else el.find("origin")
        if o is not None:
            assert np.allclose([float(v) for v in o.get("rpy", "0 0 0").split()], 0.0)
        return np.array([float(v) for v in (o.get("xyz") if o is not None else "0 0 0").split()])

    def inertial(name: str) -> tuple[float, np.ndarray, float]:
        el = links[name].find("inertial")
        if el is None:
            return 0.0, np.zeros(3), 0.0
        return float(el.find("mass").get("value")), xyz(el), float(el.find("inertia").get("izz"))

    children = [j for j in joints if j.find("parent").get("link") == link]
    length = max(float(np.linalg.norm(xyz(j))) for j in children)
    mass, _, _ = inertial(link)
    mt = s = jt = 0.0
    stack = [(j, xyz(j)) for j in children]
    while stack:
        joint, at = stack.pop()
        child = joint.find("child").get("link")
        m, com, izz = inertial(child)
        p = at + com
        mt, s, jt = mt + m, s + m * (p[0] - length), jt + izz + m * ((p[0] - length) ** 2 + p[1] ** 2)
        stack += [(j, at + xyz(j)) for j in joints if j.find("parent").get("link") == child]
    return length, mass / length, TipBody(mass=mt, first_moment=s, inertia=jt)


def test_paper_tip_bodies_read_from_the_urdf():
    """The reader above gives Table 1's tip bodies (summed by hand from the paper's Table 1): link 1 carries
    motor 2, link 2, motor 3, link 3, motor 4, link 4 and the payload (35 kg); link 2 carries
    20 kg from motor 3 outwards."""
    l1, rho1, tip1 = _paper_tip("link1")
    l2, rho2, tip2 = _paper_tip("link2")
    assert (l1, rho1, l2, rho2) == (1.0, 10.0, 1.0, 10.0)
    s1 = 10 * 0.5 + 3 * 1.0 + 2.5 * 1.125 + 2 * 1.25 + 2.5 * 1.375 + 10 * 1.5
    j1 = 10 * 0.25 + 0.8333333333333334 + 3 + 2.5 * 1.125**2 + 0.005 + 2 * 1.25**2 + 2.5 * 1.375**2 + 0.13 + 10 * 2.25
    assert (tip1.mass, tip1.first_moment, tip1.inertia) == pytest.approx((35.0, s1, j1), rel=1e-14)
    s2 = 2.5 * 0.125 + 2 * 0.25 + 2.5 * 0.375 + 10 * 0.5
    j2 = 2.5 * 0.125**2 + 0.005 + 2 * 0.25**2 + 2.5 * 0.375**2 + 0.13 + 10 * 0.25
    assert (tip2.mass, tip2.first_moment, tip2.inertia) == pytest.approx((20.0, s2, j2), rel=1e-14)


# ---------------------------------------------------------------- the cases
def _body(mu: float, s: float, j: float) -> TipBody:
    """A tip body from its ratios Mt / (rho L), S / (rho L^2), Jt / (rho L^3) on the test beam."""
    return TipBody(mass=mu * RHO_TEST * L_TEST, first_moment=s * RHO_TEST * L_TEST**2, inertia=j * RHO_TEST * L_TEST**3)


# name -> (shape, L, rho, tip body); mass ratio 1 with radius of gyration 0.2 L about a centre of
# mass 0.1 L beyond the tip: Jt = 1 (0.04 + 0.01) rho L^3 about the tip, S = 0.1 rho L^2
CASES: dict[str, tuple[str, float, float, TipBody | None]] = {
    "clamped-free": ("clamped-free", L_TEST, RHO_TEST, None),
    "point-mass-1": ("clamped-mass", L_TEST, RHO_TEST, _body(1.0, 0.0, 0.0)),
    "body-offset": ("clamped-mass", L_TEST, RHO_TEST, _body(1.0, 0.1, 0.05)),
    "heavy-inertia": ("clamped-mass", L_TEST, RHO_TEST, _body(5.0, 0.0, 5.0 * 0.2**2)),
    "paper-link1": ("clamped-mass", *_paper_tip("link1")),
    "paper-link2": ("clamped-mass", *_paper_tip("link2")),
}


@functools.cache
def _paper_robot() -> mm.FlexibleRobot:
    return mm.load_robot(PAPER_URDF, modes=COUNT, shape="clamped-mass", segments=PAPER_SEGMENTS)


def _library_modes(name: str) -> ModeSet:
    """The case's modes as the library builds them: paper cases through the robot API (so that
    expand.py's tip body is the one tested), the others through mode_set."""
    if name.startswith("paper-"):
        link = name.removeprefix("paper-")
        info = next(i for i in _paper_robot().links if i.name == link)
        return info.modes[0]
    shape, length, rho, tip = CASES[name]
    return mode_set(shape, COUNT, length, rho, tip)


# ---------------------------------------------------------------- the mpmath reference
def _ratios(name: str) -> tuple[float, float, float]:
    shape, length, rho, tip = CASES[name]
    if shape == "clamped-free" or tip is None:
        return 0.0, 0.0, 0.0
    return tip.mass / (rho * length), tip.first_moment / (rho * length**2), tip.inertia / (rho * length**3)


def _textbook(lam: mpmath.mpf) -> tuple[tuple, tuple]:
    """d^n/dz^n of c1 = cosh - cos and c2 = sinh - sin at z = lam, n = 0..3."""
    ch, sh, c, s = mpmath.cosh(lam), mpmath.sinh(lam), mpmath.cos(lam), mpmath.sin(lam)
    return (ch - c, sh + s, ch + c, sh - s), (sh - s, ch - c, sh + s, ch + c)


def _tip_conditions(lam: mpmath.mpf, ratios) -> tuple[list, list]:
    """Moment and shear conditions on (a1, a2) at the tip (modes.py docstring, with
    lam_L^4 = b^4 L^4 = rho omega^2 L^4 / EI): w'' - j lam^3 w' - s lam^2 w, w''' + mu lam w + s lam^2 w'."""
    mu, s, j = (mpmath.mpf(r) for r in ratios)
    c1, c2 = _textbook(lam)
    moment = [c[2] - j * lam**3 * c[1] - s * lam**2 * c[0] for c in (c1, c2)]
    shear = [c[3] + mu * lam * c[0] + s * lam**2 * c[1] for c in (c1, c2)]
    return moment, shear


def _precision(lam_max: float) -> int:
    """Working digits keeping DIGITS after the cancellation of terms of size e^(lam_max)."""
    return DIGITS + math.ceil(lam_max / math.log(10)) + 10


@functools.cache
def _reference(name: str) -> tuple[np.ndarray, list[tuple[mpmath.mpf, mpmath.mpf, mpmath.mpf]]]:
    """(b_k L for k = 1..COUNT, [(b_k L, a1, a2)] normalised to phi(L) = 1) at high precision:
    roots bracketed by sign changes of the textbook determinant on a grid of pi / 16 and refined
    by the Anderson-Bjorck bracketing solver."""
    ratios = _ratios(name)
    with mpmath.workdps(_precision((COUNT + 1) * math.pi)):

        def det(lam):
            m, s = _tip_conditions(lam, ratios)
            return m[0] * s[1] - m[1] * s[0]

        step = mpmath.pi / 16
        roots, a, fa = [], step, det(step)
        while len(roots) < COUNT:
            b = a + step
            fb = det(b)
            if fa * fb < 0:
                root = mpmath.findroot(det, (a, b), solver="anderson", verify=False)
                assert a < root < b
                roots.append(root)
            a, fa = b, fb
        modes = []
        for lam in roots:
            moment, shear = _tip_conditions(lam, ratios)
            row = moment if abs(moment[0]) + abs(moment[1]) >= abs(shear[0]) + abs(shear[1]) else shear
            a1, a2 = row[1], -row[0]
            c1, c2 = _textbook(lam)
            tip = a1 * c1[0] + a2 * c2[0]
            modes.append((lam, a1 / tip, a2 / tip))
        return np.array([float(r) for r in roots]), modes


def _reference_derivatives(name: str, xi: np.ndarray, order: int) -> np.ndarray:
    """d^order phi_k / dx^order [1/m^order] of the reference modes at x = xi L, shape (len(xi), COUNT)."""
    length = CASES[name][1]
    _, modes = _reference(name)
    out = np.empty((len(xi), COUNT))
    with mpmath.workdps(_precision((COUNT + 1) * math.pi)):
        for k, (lam, a1, a2) in enumerate(modes):
            for i, x in enumerate(xi):
                c1, c2 = _textbook(lam * mpmath.mpf(float(x)))
                out[i, k] = float((lam / length) ** order * (a1 * c1[order] + a2 * c2[order]))
    return out


def test_reference_reproduces_tabulated_roots():
    """The reference's own roots: the clamped-free ones against 1 + cos cosh = 0 as tabulated
    (Blevins) and the asymptote (k - 1/2) pi, the point-mass ones against the tabulated mass
    ratio 1 values (1.24791741, 4.03113944, 7.13413224)."""
    free, _ = _reference("clamped-free")
    np.testing.assert_allclose(free[:4], [1.87510407, 4.69409113, 7.85475744, 10.99554073], atol=1e-8)
    np.testing.assert_allclose(free[10:], (np.arange(11, COUNT + 1) - 0.5) * np.pi, rtol=1e-15)
    mass, _ = _reference("point-mass-1")
    np.testing.assert_allclose(mass[:3], [1.24791741, 4.03113944, 7.13413224], atol=1e-8)


# ---------------------------------------------------------------- 1. roots and shapes vs mpmath
@pytest.mark.parametrize("name", list(CASES))
def test_roots_match_high_precision_reference(name):
    """b_k L of modes 1..30 within 1e-8 relative of the 50-digit reference, strictly ascending.
    Observed: at most 8.9e-16 (2.2e-16 clamped-free, 8.9e-16 point mass, 7.8e-16 paper link 1):
    the round-off of the double-precision root."""
    lib = _library_modes(name)
    ref, _ = _reference(name)
    bl = lib.beta * lib.length
    rel = np.abs(bl / ref - 1.0)
    print(f"\n{name}: max relative root error {rel.max():.2e} (mode {int(rel.argmax()) + 1})")
    assert lib.count == COUNT
    assert np.all(np.diff(bl) > 0.1)  # strictly ascending, no duplicates (the roots are ~pi apart)
    assert rel.max() < TOL_ROOT


@pytest.mark.parametrize("order", [0, 1, 2, 3], ids=["value", "slope", "curvature", "third"])
@pytest.mark.parametrize("name", list(CASES))
def test_shapes_match_high_precision_reference(name, order):
    """d^n phi_k / dx^n of modes 1..30 (normalised phi_k(L) = 1 on both sides) at 25 points of
    [0, L], within 1e-8 of the reference relative to the mode's largest |d^n phi_k / dx^n| on
    those points. Observed, all four orders alike: clamped-free 2.1e-14, heavy rotary inertia
    2.7e-14, point mass 8.6e-13, body off the tip 1.3e-12, paper link 2 5.4e-13, paper link 1
    3.1e-12 (mode 30, whose tip moves 1.5 % of its largest deflection: the normalisation
    phi(L) = 1 then changes by 1.2e-12 per unit in the last place of b L, the conditioning of
    the problem, not of the evaluation). The old cosh/cos form was off by 1e-5 at nine modes and
    lost the shapes beyond ten."""
    lib = _library_modes(name)
    ref = _reference_derivatives(name, SAMPLES, order)
    got = lib.evaluate(SAMPLES * lib.length, order)
    err = np.abs(got - ref).max(axis=0) / np.abs(ref).max(axis=0)
    print(f"\n{name} order {order}: max relative error {err.max():.2e} (mode {int(err.argmax()) + 1})")
    assert err.max() < TOL_SHAPE
    if order == 0:
        np.testing.assert_allclose(lib.evaluate(lib.length)[0], 1.0, rtol=1e-13)  # phi_k(L) = 1


def test_textbook_coefficients_kept_for_information():
    """ModeSet.coef still gives the textbook (a1, a2), here against the reference for the modes
    where they are meaningful in double precision (they are O(1); a1 + a2 = O(e^(-bL)))."""
    lib = _library_modes("body-offset")
    _, modes = _reference("body-offset")
    ref = np.array([[float(a1), float(a2)] for _, a1, a2 in modes])
    np.testing.assert_allclose(lib.coef, ref, rtol=1e-10, atol=1e-10)


# ---------------------------------------------------------------- 2. orthogonality
def _gauss(length: float, panels: int = 64, points: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes [m] and weights [m] on [0, L] (exact for each panel's
    polynomials of degree 47; the 30th mode's integrands oscillate about 30 times over L)."""
    t, w = np.polynomial.legendre.leggauss(points)
    edges = np.linspace(0.0, length, panels + 1)
    half = 0.5 * np.diff(edges)
    x = (edges[:-1, None] + half[:, None] * (t[None, :] + 1.0)).ravel()
    return x, (half[:, None] * w[None, :]).ravel()


def _normalised_off_diagonal(a: np.ndarray) -> float:
    d = np.sqrt(np.outer(np.diag(a), np.diag(a)))
    return float(np.abs(a / d - np.eye(len(a))).max())


@pytest.mark.parametrize("name", list(CASES))
def test_modes_orthogonal_in_mass_and_stiffness(name):
    """The exact modes are orthogonal in the kinetic energy of beam plus tip body,
    rho int phi_k phi_l dx + [phi_k, phi_k'](L) [[Mt, S], [S, Jt]] [phi_l, phi_l'](L)^T, and in the
    strain energy int phi_k'' phi_l'' dx (normalised off-diagonal below 1e-10 for 30 modes), each
    with the Rayleigh quotient int phi_k''^2 dx = (b_k^4 / rho) M_kk to 1e-10, and modes.py's own
    stiffness integral agrees with this quadrature. Observed: off-diagonals of M below 6e-14
    (1.4e-12 with the heavy rotary inertia), of K below 2e-14; Rayleigh quotients below 4e-15."""
    shape, length, rho, tip = CASES[name]
    body = tip if shape == "clamped-mass" else TipBody()
    lib = _library_modes(name)
    x, w = _gauss(length)
    phi, d2 = lib.evaluate(x, 0), lib.evaluate(x, 2)
    tip_state = np.vstack([lib.evaluate(length, 0), lib.evaluate(length, 1)])  # (2, k)
    tip_mass = np.array([[body.mass, body.first_moment], [body.first_moment, body.inertia]])
    mass = rho * phi.T @ (w[:, None] * phi) + tip_state.T @ tip_mass @ tip_state
    curvature = d2.T @ (w[:, None] * d2)
    off_m, off_k = _normalised_off_diagonal(mass), _normalised_off_diagonal(curvature)
    rayleigh = np.abs(np.diag(curvature) / (lib.beta**4 / rho * np.diag(mass)) - 1.0)
    print(f"\n{name}: off-diagonal M {off_m:.1e}, K {off_k:.1e}; Rayleigh {rayleigh.max():.1e}")
    assert off_m < TOL_ORTHOGONAL
    assert off_k < TOL_ORTHOGONAL
    assert rayleigh.max() < TOL_RAYLEIGH
    gram = lib.curvature_gram()
    np.testing.assert_allclose(gram, curvature, rtol=0, atol=1e-11 * np.abs(np.diag(curvature)).max())


# ---------------------------------------------------------------- 3. static sag through the robot API
SAG_SEGMENTS = 32
SAG_EI, SAG_RHO, SAG_TIP, SAG_G = 1e5, 2.0, 1.0, 9.81  # [N m^2], [kg/m], [kg], [m/s^2]
SAG_CONDITION = 1e10  # largest condition number of M accepted at 30 modes


def _sag_references(length: float) -> tuple[float, float]:
    """Euler-Bernoulli tip deflections [m] (downwards, positive): P L^3 / (3 EI) + w L^4 / (8 EI)
    for the continuous load, and the same beam under the loads the segment model applies (the tip
    body's weight P at the tip, each segment's weight at its chord's mid-point, i.e. w h / 2 at
    each end of a segment), by superposition of the tip's Green's function x^2 (3L - x) / (6 EI).
    The two differ by (w L^4 / 8 EI) h^2 / (3 L^2), the trapezoid rule's error on that cubic."""
    p, w = SAG_TIP * SAG_G, SAG_RHO * SAG_G
    continuous = p * length**3 / (3 * SAG_EI) + w * length**4 / (8 * SAG_EI)
    x = np.linspace(0.0, length, SAG_SEGMENTS + 1)
    loads = np.full(x.size, w * length / SAG_SEGMENTS)
    loads[[0, -1]] *= 0.5
    lumped = p * length**3 / (3 * SAG_EI) + float(loads @ (x**2 * (3 * length - x))) / (6 * SAG_EI)
    return continuous, lumped


def test_static_sag_converges_monotonically_from_below(write_urdf):
    """Horizontal cantilever (1 m, 2 kg/m, EI = 1e5 N m^2, 1 kg tip body, gravity -y), 32
    segments, clamped-free modes 1..31: the static tip sag grows strictly with every mode added
    and stays below the Euler-Bernoulli deflection under the model's loads, which it reaches within
    2e-6 at 31 modes (every mode adds P phi_k(L) + w int phi_k > 0 over its stiffness, the
    deflection being the complete sum); the locked natural frequencies never rise as modes are
    added (nested Ritz bases); M stays well conditioned (< 1e10) at 30 modes.

    Run ``pytest -s tests/test_modes.py -k sag`` for the table. Observed (relative to the lumped /
    continuous references): 1 mode -1.1e-2; 5 -1.8e-4; 10 -2.4e-5; 20 -3.0e-6; 31 -8.1e-7, and
    +1.39e-4 against the continuous load from 6 modes on (the O(h^2) load lumping, not the modes);
    cond(M) 2.6e2 at 1 mode, 1.2e6 at 10, 4.3e9 at 30 (the highest modes near the segments'
    Nyquist limit). The old cosh/cos modes overshot by 1.8 % at 15 modes and failed from 27."""
    continuous, lumped = _sag_references(1.0)
    path = write_urdf(cantilever_urdf(length=1.0, rho=SAG_RHO, EI=SAG_EI, tip_mass=SAG_TIP, gravity=(0, -SAG_G, 0)))
    sag, first_frequencies = [], []
    print(f"\nEuler-Bernoulli tip sag: continuous load {continuous:.9e} m, model's loads {lumped:.9e} m")
    print(" modes   sag [m]           vs model's loads  vs continuous   cond(M)")
    for n in range(1, SAG_SEGMENTS):
        robot = mm.load_robot(path, modes=n, segments=SAG_SEGMENTS)
        q = robot.static_equilibrium(robot.neutral())
        sag.append(-float(q[robot.elastic_index].sum()))  # phi_k(L) = 1: the tip deflection
        first_frequencies.append(robot.natural_frequencies(robot.neutral(), locked=True)[:3])
        condition = float(np.linalg.cond(robot.mass_matrix(robot.neutral())))
        rel_lumped, rel_continuous = sag[-1] / lumped - 1, sag[-1] / continuous - 1
        print(f"{n:6d}   {sag[-1]:.9e}   {rel_lumped:+.3e}        {rel_continuous:+.3e}     {condition:.2e}")
        if n == 30:
            assert condition < SAG_CONDITION
    sag_arr = np.array(sag)
    assert np.all(np.diff(sag_arr) > 0), np.diff(sag_arr)
    assert np.all(sag_arr < lumped)
    assert sag_arr[-1] / lumped - 1 > -2e-6
    f = np.array([row for row in first_frequencies[2:]])  # three locked modes from 3 modes on
    assert np.all(np.diff(f, axis=0) <= 1e-12 * f[1:]), np.diff(f, axis=0)


def test_as_many_modes_as_segments_allow_build(write_urdf):
    """31 clamped-free modes on 32 segments (the most validate() allows) build, with K diagonal
    and M symmetric positive definite (Cholesky)."""
    path = write_urdf(cantilever_urdf(length=1.0, rho=SAG_RHO, EI=SAG_EI, tip_mass=SAG_TIP))
    robot = mm.load_robot(path, modes=SAG_SEGMENTS - 1, segments=SAG_SEGMENTS)
    s = robot.elastic_index
    assert _normalised_off_diagonal(robot.stiffness_matrix[s, s]) < 1e-10
    m = robot.mass_matrix(robot.neutral())
    np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-12 * np.abs(m).max())
    np.linalg.cholesky(m)


# ---------------------------------------------------------------- 4. refusals
def _tip_node_body(j: float) -> tuple[float, TipBody]:
    """(b L, tip body) of a beam (L_TEST, RHO_TEST) whose mode at b L has a node at the tip: the
    clamped beam pinned at the tip with a rotary inertia j rho L^3 has a root b L (first sign
    change of its 2x2 determinant, textbook form, b L < 10); the tip body's first moment is
    chosen so that its shear condition holds there too (any Mt >= S^2 / Jt then)."""

    def rows(lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
        w = np.array([[ch - c, sh - s], [sh + s, ch - c], [ch + c, sh + s], [sh - s, ch + c]])  # (order, a_i)
        return w[0], w[2] - j * lam**3 * w[1], w

    def det(lam: float) -> float:
        w0, moment, _ = rows(lam)
        return float(w0[0] * moment[1] - w0[1] * moment[0])

    grid = np.linspace(0.5, 10.0, 2000)
    k = next(i for i in range(len(grid) - 1) if det(grid[i]) * det(grid[i + 1]) < 0)
    lam = brentq(det, grid[k], grid[k + 1], xtol=1e-15)
    w0, _, w = rows(lam)
    a = np.array([w0[1], -w0[0]])  # phi(L) = 0
    s = -float(w[3] @ a) / (lam**2 * float(w[1] @ a))
    mu = s**2 / j + 1.0
    return lam, _body(mu, s, j)


def test_mode_with_a_tip_node_is_refused_by_index():
    """A tip body for which one exact mode has phi(L) = 0 (it cannot be normalised to phi(L) = 1):
    mode_set refuses it with a ParameterError naming the link and that mode (its index counted
    here from the textbook determinant's sign changes, its b L to 1e-9)."""
    lam, body = _tip_node_body(0.1)
    mu, s, j = body.mass / (RHO_TEST * L_TEST), body.first_moment / (RHO_TEST * L_TEST**2), 0.1
    grid = np.linspace(1e-3, lam - 1e-6, 20000)
    vals = np.array([tip_boundary_determinant(x, mu, j, s) for x in grid])
    index = int(np.sum(vals[:-1] * vals[1:] < 0)) + 1
    expected = rf"^link 'beam': mode {index} \(b L = [0-9.]+\) has a node at the tip .*; use at most {index - 1} mode"
    with pytest.raises(ParameterError, match=expected) as e:
        mode_set("clamped-mass", index + 2, L_TEST, RHO_TEST, body, link="beam")
    shown = float(re.search(r"b L = ([0-9.]+)", str(e.value)).group(1))
    assert shown == pytest.approx(lam, rel=1e-9)
    mode_set("clamped-mass", index - 1, L_TEST, RHO_TEST, body, link="beam")  # the modes below it build


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (TipBody(mass=1.0, first_moment=2.0, inertia=1.0), r"link 'beam': the tip body must have .* Mt Jt >= S\^2"),
        (TipBody(mass=-1.0), r"link 'beam': the tip body must have finite mass >= 0"),
        (TipBody(mass=1.0, inertia=float("nan")), r"link 'beam': the tip body must have"),
        (TipBody(mass=1e30), r"link 'beam': mode 1 has b L below 1e-06: the tip body is too heavy"),
    ],
    ids=["S2-above-MtJt", "negative-mass", "nan-inertia", "too-heavy"],
)
def test_non_physical_or_degenerate_tip_bodies_are_refused(body, match):
    with pytest.raises(ParameterError, match=match):
        mode_set("clamped-mass", 3, L_TEST, RHO_TEST, body, link="beam")


def test_bad_arguments_are_refused():
    with pytest.raises(ParameterError, match=r"link 'beam': unknown mode shape 'free'; valid shapes: clamped-free"):
        mode_set("free", 2, L_TEST, RHO_TEST, link="beam")
    with pytest.raises(ParameterError, match=r"number of modes must be >= 1, got 0"):
        mode_set("clamped-free", 0, L_TEST, RHO_TEST)
    with pytest.raises(ParameterError, match=r"derivative order must be an integer >= 0, got -1"):
        mode_set("clamped-free", 2, L_TEST, RHO_TEST).evaluate(0.5, -1)


def test_fourth_derivative_satisfies_the_beam_equation():
    """Any derivative order is available; phi'''' = b^4 phi (EI w'''' = rho omega^2 w) for 30 modes
    to 1e-12 relative to b^4."""
    lib = mode_set("clamped-free", COUNT, L_TEST, RHO_TEST)
    x = SAMPLES * L_TEST
    np.testing.assert_allclose(lib.evaluate(x, 4) / lib.beta**4, lib.evaluate(x, 0), rtol=0, atol=1e-12)
