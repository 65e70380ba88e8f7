"""Shared helpers of the model validation tests: URDF writers and an independent beam theory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

REPO = Path(__file__).resolve().parents[1]
PAPER_URDF = REPO / "models" / "micro_macro_4link.urdf"


def cantilever_urdf(
    *,
    length: float = 1.0,
    rho: float = 2.0,
    EI: float = 100.0,
    tip_mass: float = 0.0,
    tip_inertia: float = 0.0,
    modes: int = 1,
    shape: str = "clamped-free",
    segments: int = 8,
    gravity: tuple[float, float, float] | None = None,
    damping: float = 0.0,
) -> str:
    """A base, a revolute joint about z, a uniform flexible beam along x of ``length`` [m] and
    ``rho`` [kg/m] (rod inertia m L^2 / 12 about its centre), and, when ``tip_mass > 0``, a tip body
    fixed at the beam's tip (mass ``tip_mass`` [kg], rotary inertia ``tip_inertia`` [kg m^2] about z
    through the tip). The end frame ``tip_frame`` sits at the tip."""
    m = rho * length
    i_rod = m * length**2 / 12.0
    tip = ""
    if tip_mass > 0.0:
        tip = f"""
  <joint name="tip_mount" type="fixed">
    <parent link="beam"/><child link="tip_body"/><origin xyz="{length!r} 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip_body">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{tip_mass!r}"/>
      <inertia ixx="{tip_inertia!r}" ixy="0" ixz="0" iyy="{tip_inertia!r}" iyz="0" izz="{tip_inertia!r}"/>
    </inertial>
  </link>"""
    grav = "" if gravity is None else '\n  <gravity xyz="{} {} {}"/>'.format(*gravity)
    return f"""<?xml version="1.0"?>
<robot name="cantilever">
  <link name="base"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="beam"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="10"/>
  </joint>
  <link name="beam">
    <inertial><origin xyz="{0.5 * length!r} 0 0" rpy="0 0 0"/><mass value="{m!r}"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="{i_rod!r}" iyz="0" izz="{i_rod!r}"/></inertial>
  </link>
  <joint name="tip_frame_mount" type="fixed">
    <parent link="beam"/><child link="tip_frame"/><origin xyz="{length!r} 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip_frame"/>{tip}{grav}
  <flexible link="beam" EI="{EI!r}" modes="{modes}" shape="{shape}" segments="{segments}" damping="{damping!r}"/>
</robot>
"""


@pytest.fixture
def write_urdf(tmp_path):
    """``write_urdf(text, name)`` -> path of a file holding ``text`` in the test's tmp dir."""

    def write(text: str, name: str = "robot.urdf") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


# ---------------------------------------------------------------- independent beam theory
def tip_frequency_equation(lam: float, mu: float, j: float) -> float:
    """Closed-form frequency equation of a uniform clamped beam carrying a tip body (mass ratio
    ``mu = Mt / (rho L)``, rotary-inertia ratio ``j = Jt / (rho L^3)``), ``lam = beta L``:

    1 + c C + mu lam (c S - s C) - j lam^3 (C s + S c) + mu j lam^4 (1 - c C) = 0
    (c, s = cos, sin lam; C, S = cosh, sinh lam), divided by cosh^2 to stay O(1). It is half
    the determinant of :func:`tip_boundary_determinant` (expanded by hand)."""
    c, s, C, S = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    value = 1 + c * C + mu * lam * (c * S - s * C) - j * lam**3 * (C * s + S * c) + mu * j * lam**4 * (1 - c * C)
    return float(value / C**2)


def tip_boundary_determinant(lam: float, mu: float, j: float) -> float:
    """The same equation as the 2x2 determinant of the tip conditions acting on (A, B) in
    w = A (cosh z - cos z) + B (sinh z - sin z), z = lam x / L:
    w_zz = j lam^3 w_z (moment) and w_zzz = -mu lam w (shear) at z = lam."""
    c, s, C, S = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    w0, w1, w2, w3 = (C - c, S - s), (S + s, C - c), (C + c, S + s), (S - s, C + c)
    moment = [w2[i] - j * lam**3 * w1[i] for i in range(2)]
    shear = [w3[i] + mu * lam * w0[i] for i in range(2)]
    return float((moment[0] * shear[1] - moment[1] * shear[0]) / C**2)


def tip_roots(count: int, mu: float, j: float, equation=tip_frequency_equation) -> np.ndarray:
    """The first ``count`` roots lam_k = beta_k L (bracketing on a fine grid, then brentq)."""
    grid = np.linspace(1e-3, np.pi * (count + 1), 4000 * (count + 1))
    vals = np.array([equation(x, mu, j) for x in grid])
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True):
        if fa * fb < 0:
            roots.append(brentq(equation, a, b, args=(mu, j), xtol=1e-14))
            if len(roots) == count:
                return np.array(roots)
    raise AssertionError("not enough roots")


def cantilever_mode(lam: float):
    """Clamped-free mode with beta L = ``lam``, on x in [0, 1], normalised to phi(1) = 1; returns
    (phi, phi'') as functions of x / L (derivatives with respect to x / L)."""
    sig = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))

    def raw(x: float, d: int = 0) -> float:
        z = lam * x
        if d == 0:
            return np.cosh(z) - np.cos(z) - sig * (np.sinh(z) - np.sin(z))
        return lam**2 * (np.cosh(z) + np.cos(z) - sig * (np.sinh(z) + np.sin(z)))

    n = raw(1.0)
    return (lambda x: raw(x) / n), (lambda x: raw(x, 2) / n)


CANTILEVER_LAMBDAS = np.array([1.8751040687119611, 4.6940911329741746, 7.8547574382376126, 10.995540734875467])


def cantilever_modal_matrices(count: int, length: float, rho: float, EI: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact modal mass rho int phi_k phi_l dx and stiffness EI int phi_k'' phi_l'' dx of the
    first ``count`` clamped-free modes (phi(L) = 1), by adaptive quadrature."""
    shapes = [cantilever_mode(lam) for lam in CANTILEVER_LAMBDAS[:count]]
    m = np.zeros((count, count))
    k = np.zeros((count, count))
    for a in range(count):
        for b in range(count):
            m[a, b] = rho * length * quad(lambda x: shapes[a][0](x) * shapes[b][0](x), 0, 1, epsabs=1e-10, limit=200)[0]
            k[a, b] = EI / length**3 * quad(lambda x: shapes[a][1](x) * shapes[b][1](x), 0, 1, epsabs=1e-10, limit=200)[0]
    return m, k
