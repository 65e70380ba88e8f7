"""The flexible model against references computed here (issue 12, "Done when"):

- the large-deflection cantilever under a vertical (dead) tip load: the elastica's closed form
  with elliptic integrals, for P L^2 / EI = 1, 2, 5, 10 (the closed form itself checked against
  direct quadrature of the elastica's first integral);
- a discrete elastica chain written out in numpy (every segment joint its own coordinate,
  bending springs 2 EI / h at the link's ends and EI / h inside) converging at O(h^2) to the
  same values;
- Euler-Bernoulli frequencies of a cantilever carrying a tip body, modes 1-10, from the textbook
  frequency equation evaluated with mpmath at 40 digits, against the model at its default
  segment count;
- 30 clamped-free modes on 32 segments, the small-deflection tip sag P L^3 / (3 EI) approached
  from below, monotonically, by 1 ... 30 modes.

Nothing here is a number the library printed.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from conftest import cantilever_urdf
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

import micromacro as mm

L, EI, G = 1.0, 100.0, 9.81  # [m], [N m^2], [m/s^2]
LOADS = (1.0, 2.0, 5.0, 10.0)  # P L^2 / EI [-]


# ---------------------------------------------------------------- the references
def elastica(alpha: float) -> tuple[float, float]:
    """(tip angle [rad], tip deflection / L) of the cantilever under a dead tip load with
    alpha = P L^2 / EI. With k^2 = (1 + sin th0) / 2 and sin phi1 = 1 / (sqrt(2) k) (Bisshopp and
    Drucker 1945): sqrt(alpha) = K(k) - F(phi1, k), delta / L = 1 - 2 (E(k) - E(phi1, k)) / sqrt(alpha)."""

    def tip(th0: float) -> float:
        m = (1.0 + math.sin(th0)) / 2.0
        phi1 = math.asin(1.0 / math.sqrt(2.0 * m))
        return ellipk(m) - ellipkinc(phi1, m) - math.sqrt(alpha)

    th0 = brentq(tip, 1e-12, math.pi / 2 - 1e-12, xtol=1e-15)
    m = (1.0 + math.sin(th0)) / 2.0
    phi1 = math.asin(1.0 / math.sqrt(2.0 * m))
    return th0, 1.0 - 2.0 / math.sqrt(alpha) * (ellipe(m) - ellipeinc(phi1, m))


@pytest.mark.parametrize("alpha", LOADS)
def test_elastica_closed_form_is_the_first_integral(alpha):
    """The elliptic closed form against quadrature of EI th'^2 / 2 = P (sin th0 - sin th):
    sqrt(alpha) = int_0^th0 dth / sqrt(2 (sin th0 - sin th)), delta / L = the same of sin th, / sqrt(alpha)."""
    th0, dy = elastica(alpha)
    sub = lambda u: th0 * (1.0 - u * u)  # noqa: E731  (th = th0 (1 - u^2) removes the end singularity)
    w = lambda u: 2.0 * th0 * u / math.sqrt(2.0 * (math.sin(th0) - math.sin(sub(u))))  # noqa: E731
    length = quad(w, 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)[0]
    deflection = quad(lambda u: w(u) * math.sin(sub(u)), 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)[0]
    assert length == pytest.approx(math.sqrt(alpha), rel=1e-9)
    assert dy == pytest.approx(deflection / math.sqrt(alpha), rel=1e-8)


def discrete_chain(alpha: float, segments: int) -> float:
    """Tip deflection / L of a chain of ``segments`` rigid bars (length h), every joint its own
    angle, springs 2 EI / h at the root and EI / h inside, under the dead tip load: Newton on the
    gradient of the potential sum k_j th_j^2 / 2 + P y_tip(th), with load stepping."""
    h = L / segments
    k = np.full(segments, EI / h)
    k[0] = 2.0 * EI / h
    th = np.zeros(segments)
    tri = np.tril(np.ones((segments, segments)))  # psi = tri @ th: the bars' angles
    for p in np.linspace(0.0, alpha * EI / L**2, 11)[1:]:
        for _ in range(100):
            psi = tri @ th
            grad = k * th + p * h * (tri.T @ np.cos(psi))  # d/dth of P y_tip = P h sum sin(psi)
            hess = np.diag(k) - p * h * tri.T @ np.diag(np.sin(psi)) @ tri
            step = np.linalg.solve(hess, grad)
            th -= step
            if np.abs(step).max() < 1e-14:
                break
    return float(-h * np.sin(tri @ th).sum() / L)


@pytest.mark.parametrize("alpha", LOADS)
def test_discrete_chain_converges_second_order_to_the_elastica(alpha):
    """The independent chain's error falls ~4x per halving of h (O(h^2)) and is below 0.1 % at 64 bars."""
    _, exact = elastica(alpha)
    err = np.array([discrete_chain(alpha, n) - exact for n in (8, 16, 32, 64)])
    orders = np.log2(np.abs(err[:-1] / err[1:]))
    assert np.all((orders > 1.8) & (orders < 2.2)), orders
    assert abs(err[-1] / exact) < 1e-3


# ---------------------------------------------------------------- the model under a tip load
def _tip_deflection(write_urdf, alpha: float, modes: int, shape: str, segments: int | None) -> tuple[float, float]:
    """(tip deflection / L, total potential energy [J]) of the model's static equilibrium under a
    dead tip load P = alpha EI / L^2 (a tip mass under gravity on a beam 1e5 times lighter), by
    load stepping on gravity (warm starts: the shapes depend on the masses, not on g)."""
    mt = alpha * EI / L**2 / G
    q = None
    steps = 4 if alpha > 5 else 1
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        text = cantilever_urdf(length=L, rho=1e-5 * mt, EI=EI, tip_mass=mt, gravity=(0.0, -G * s, 0.0))
        text = text if segments else text.replace(' segments="8"', "")
        robot = mm.load_robot(write_urdf(text), modes=modes, shape=shape, segments=segments)
        q = robot.static_equilibrium(robot.neutral() if q is None else q, warm=q is not None)
    y = robot.end_effector_position(q, "tip_frame")[1]
    return -y / L, 0.5 * float(q @ robot.stiffness_matrix @ q) + mt * G * y


@pytest.mark.parametrize("alpha", LOADS)
def test_large_deflection_tip_load_clamped_mass(write_urdf, alpha):
    """Three clamped-mass modes at the default segments: tip deflection within 0.5 % of the elastica."""
    _, exact = elastica(alpha)
    y, _ = _tip_deflection(write_urdf, alpha, 3, "clamped-mass", None)
    assert y == pytest.approx(exact, rel=5e-3)


@pytest.mark.parametrize("alpha", LOADS)
def test_large_deflection_tip_load_clamped_free_converges_monotonically(write_urdf, alpha):
    """Clamped-free modes on 32 segments: the total potential energy falls monotonically with the
    modes (nested Ritz subspaces), the tip deflection's error falls monotonically from 1 to 3
    modes, and from 3 modes on it is within 0.5 % of the elastica."""
    _, exact = elastica(alpha)
    runs = {k: _tip_deflection(write_urdf, alpha, k, "clamped-free", 32) for k in (1, 2, 3, 4, 6)}
    energy = [runs[k][1] for k in sorted(runs)]
    assert np.all(np.diff(energy) <= 1e-9 * abs(energy[0])), energy
    err = {k: abs(y / exact - 1.0) for k, (y, _) in runs.items()}
    assert err[1] > err[2] > err[3], err
    assert max(err[k] for k in (3, 4, 6)) < 5e-3, err


# ---------------------------------------------------------------- frequencies, modes 1-10
def _eb_roots(count: int, mu: float, j: float) -> list[float]:
    """The first ``count`` roots b L of the clamped beam with a tip body (mass ratio mu, rotary
    inertia ratio j about the tip), textbook determinant at 40 digits (mpmath), sign changes on
    a grid of step 0.02 refined by bisection-secant (mpmath.findroot, anderson)."""
    mpmath.mp.dps = 40

    def det(lam):
        lam = mpmath.mpf(lam)
        c, s, ch, sh = mpmath.cos(lam), mpmath.sin(lam), mpmath.cosh(lam), mpmath.sinh(lam)
        w0, w1, w2, w3 = (ch - c, sh - s), (sh + s, ch - c), (ch + c, sh + s), (sh - s, ch + c)
        moment = [w2[i] - j * lam**3 * w1[i] for i in range(2)]
        shear = [w3[i] + mu * lam * w0[i] for i in range(2)]
        return (moment[0] * shear[1] - moment[1] * shear[0]) / ch**2

    roots, a = [], 0.01
    fa = det(a)
    while len(roots) < count:
        b = a + 0.02
        fb = det(b)
        if fa * fb < 0:
            roots.append(float(mpmath.findroot(det, (a, b), solver="anderson")))
        a, fa = b, fb
    return roots


def test_euler_bernoulli_frequencies_modes_1_to_10_at_the_default_segments(write_urdf):
    """A cantilever with a tip body (mass ratio 1, radius of gyration 0.2 L): 10 clamped-mass modes
    at the default segment count give the first 10 frequencies within 0.5 %."""
    rho, mu = 2.0, 1.0
    mt = mu * rho * L
    j_com = mt * (0.2 * L) ** 2
    lam = np.array(_eb_roots(10, mu, j_com / (rho * L**3)))
    exact = lam**2 * math.sqrt(EI / (rho * L**4)) / (2.0 * math.pi)
    text = cantilever_urdf(length=L, rho=rho, EI=EI, tip_mass=mt, tip_inertia=j_com).replace(' segments="8"', "")
    robot = mm.load_robot(write_urdf(text), modes=10, shape="clamped-mass")
    f = robot.natural_frequencies(robot.neutral(), locked=True)
    assert np.all(np.abs(f / exact - 1.0) < 5e-3), f / exact - 1.0
    # the stated rule: N = ceil(sqrt(0.09 / 0.005) b_10 L), the chain's error being ~C (b L / N)^2, C <= 0.09
    assert robot.links[0].segments == math.ceil(math.sqrt(0.09 / 0.005) * lam[-1])
    one = mm.load_robot(write_urdf(cantilever_urdf(length=L, rho=rho, EI=EI).replace(' segments="8"', "")), modes=1)
    assert one.links[0].segments == 8  # the paper's default: one clamped-free mode on 8 segments


def test_thirty_clamped_free_modes_on_32_segments_converge_monotonically(write_urdf):
    """1 ... 30 clamped-free modes on 32 segments all build; under a small tip load (linear regime,
    P L^2 / EI = 1e-4) the tip sag approaches P L^3 / (3 EI) from below, its error falling
    monotonically (nested Ritz subspaces of the continuous beam)."""
    alpha = 1e-4
    mt = alpha * EI / L**2 / G
    rho = 1e-9 * mt  # [kg/m] the beam's own weight adds rho g L^4 / (8 EI): 4e-10 of the tip load's sag
    exact = alpha / 3.0 + rho * G * L**3 / (8.0 * EI)  # (P L^3 / (3 EI) + w L^4 / (8 EI)) / L
    text = cantilever_urdf(length=L, rho=rho, EI=EI, tip_mass=mt, gravity=(0.0, -G, 0.0), segments=32)
    path = write_urdf(text)
    err = []
    for k in range(1, 31):
        robot = mm.load_robot(path, modes=k)
        q = robot.static_equilibrium(robot.neutral())
        err.append(exact + robot.end_effector_position(q, "tip_frame")[1] / L)
    err = np.array(err) / exact
    assert np.all(err > -1e-6), err  # from below (to the small-deflection and round-off level)
    assert np.all(np.diff(err) < 0.0), err
    assert err[0] > 0.02 and err[-1] < 2e-3
