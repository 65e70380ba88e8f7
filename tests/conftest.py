"""Shared helpers of the model validation tests: URDF writers and an independent beam theory.

Nothing here calls micromacro: the beam theory (frequency equation, mode shapes, modal integrals)
is a separate implementation that the tests compare the library against. What the session does
once (numba's cache warmed before the workers start, the paper cases run once) is in
tests/shared_runs.py.
"""

from __future__ import annotations

import os

# One BLAS thread per process: the matrices here are small, and under ``pytest -n 2`` on a
# 2-core machine OpenBLAS's spinning worker threads oversubscribe the cores (the suite ran
# 7x slower). Must be set before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import quad  # noqa: E402
from scipy.optimize import brentq  # noqa: E402
from shared_runs import paper_outcome, pytest_configure  # noqa: E402, F401  (the session's shared work)

REPO = Path(__file__).resolve().parents[1]
PAPER_URDF = REPO / "models" / "micro_macro_4link.urdf"
PAPER_GRAVITY = np.array([0.0, -9.81, 0.0])  # [m/s^2] the <gravity> of the paper URDF


def cantilever_urdf(
    *,
    length: float = 1.0,
    rho: float = 2.0,
    EI: float = 100.0,
    tip_mass: float = 0.0,
    tip_inertia: float = 0.0,
    tip_offset: float = 0.0,
    modes: int = 1,
    shape: str = "clamped-free",
    segments: int = 8,
    gravity: tuple[float, float, float] | None = None,
    damping: float = 0.0,
    flexible: bool = True,
) -> str:
    """URDF text of a cantilever: a base, a revolute joint ``shoulder`` about z, a uniform beam
    ``beam`` along x of ``length`` [m] and ``rho`` [kg/m] (rod inertia m L^2 / 12 about its centre,
    bending about z), an end frame ``tip_frame`` at the tip and, when ``tip_mass > 0``, a body
    ``tip_body`` fixed at the tip: mass ``tip_mass`` [kg], centre of mass ``tip_offset`` [m]
    beyond the tip along x, rotary inertia ``tip_inertia`` [kg m^2] about its centre of mass.
    ``flexible=False`` leaves out the ``<flexible>`` element (a plain rigid URDF)."""
    m = rho * length
    i_rod = m * length**2 / 12.0
    tip = ""
    if tip_mass > 0.0:
        tip = f"""
  <joint name="tip_mount" type="fixed">
    <parent link="beam"/><child link="tip_body"/><origin xyz="{length!r} 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip_body">
    <inertial><origin xyz="{tip_offset!r} 0 0" rpy="0 0 0"/><mass value="{tip_mass!r}"/>
      <inertia ixx="{tip_inertia!r}" ixy="0" ixz="0" iyy="{tip_inertia!r}" iyz="0" izz="{tip_inertia!r}"/>
    </inertial>
  </link>"""
    grav = "" if gravity is None else '\n  <gravity xyz="{!r} {!r} {!r}"/>'.format(*map(float, gravity))
    flex = (
        f'\n  <flexible link="beam" EI="{EI!r}" modes="{modes}" shape="{shape}" segments="{segments}" '
        f'damping="{damping!r}"/>'
        if flexible
        else ""
    )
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
  <link name="tip_frame"/>{tip}{grav}{flex}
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
    """Closed-form frequency equation of a uniform clamped beam carrying a tip body at its tip
    (mass ratio ``mu = Mt / (rho L)``, rotary-inertia ratio ``j = Jt / (rho L^3)``, Jt about the
    tip), ``lam = beta L`` (e.g. Laura, Pombo and Susemihl 1974):

        1 + c C + mu lam (c S - s C) - j lam^3 (C s + S c) + mu j lam^4 (1 - c C) = 0

    (c, s = cos, sin lam; C, S = cosh, sinh lam), divided by cosh^2 to stay O(1). It is half the
    determinant of :func:`tip_boundary_determinant` with ``s = 0`` (expanded by hand)."""
    c, s, C, S = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    value = 1 + c * C + mu * lam * (c * S - s * C) - j * lam**3 * (C * s + S * c) + mu * j * lam**4 * (1 - c * C)
    return float(value / C**2)


def tip_boundary_determinant(lam: float, mu: float, j: float, s1: float = 0.0) -> float:
    """Determinant of the tip conditions acting on (A, B) in
    w = A (cosh z - cos z) + B (sinh z - sin z), z = lam x / L (clamped root), divided by cosh^2.

    With ``s1 = S / (rho L^2)`` the tip body's first moment (S = Mt c) and Jt about the tip, the
    kinetic energy of the body is Mt w'^2/2 + S w' w_x' + Jt w_x'^2/2 and Hamilton's principle
    gives, at z = lam:

        w_zz  = j lam^3 w_z + s1 lam^2 w          (bending moment = body's inertia moment)
        w_zzz = -mu lam w - s1 lam^2 w_z          (shear force = body's inertia force)
    """
    c, s, C, S = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    w0, w1, w2, w3 = (C - c, S - s), (S + s, C - c), (C + c, S + s), (S - s, C + c)
    moment = [w2[i] - j * lam**3 * w1[i] - s1 * lam**2 * w0[i] for i in range(2)]
    shear = [w3[i] + mu * lam * w0[i] + s1 * lam**2 * w1[i] for i in range(2)]
    return float((moment[0] * shear[1] - moment[1] * shear[0]) / C**2)


def tip_roots(count: int, mu: float, j: float, s1: float = 0.0, closed_form: bool = False) -> np.ndarray:
    """The first ``count`` roots lam_k = beta_k L of the frequency equation (sign changes on a
    fine grid, refined with brentq)."""
    if closed_form:
        assert s1 == 0.0

        def eq(x):
            return tip_frequency_equation(x, mu, j)
    else:

        def eq(x):
            return tip_boundary_determinant(x, mu, j, s1)

    grid = np.linspace(1e-3, np.pi * (count + 1), 2000 * (count + 1))
    vals = np.array([eq(x) for x in grid])
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True):
        if fa * fb < 0:
            roots.append(brentq(eq, a, b, xtol=1e-14))
            if len(roots) == count:
                return np.array(roots)
    raise AssertionError(f"found only {len(roots)} roots")


def frequencies_hz(lam: np.ndarray, length: float, rho: float, EI: float) -> np.ndarray:
    """f_k = lam_k^2 sqrt(EI / (rho L^4)) / (2 pi) [Hz]."""
    return np.asarray(lam) ** 2 * np.sqrt(EI / (rho * length**4)) / (2.0 * np.pi)


# the first clamped-free roots of 1 + cos(lam) cosh(lam) = 0
CANTILEVER_LAMBDAS = np.array([1.8751040687119611, 4.6940911329741746, 7.8547574382376126, 10.99554073487547])


def cantilever_mode(lam: float):
    """Clamped-free mode with beta L = ``lam`` as functions of xi = x / L in [0, 1], normalised to
    phi(1) = 1; returns (phi, d^2 phi / d xi^2)."""
    sig = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))

    def raw(x: float, d: int = 0) -> float:
        z = lam * x
        if d == 0:
            return np.cosh(z) - np.cos(z) - sig * (np.sinh(z) - np.sin(z))
        return lam**2 * (np.cosh(z) + np.cos(z) - sig * (np.sinh(z) + np.sin(z)))

    n = raw(1.0)
    return (lambda x: raw(x) / n), (lambda x: raw(x, 2) / n)


def cantilever_modal_matrices(count: int, length: float, rho: float, EI: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact modal mass rho int phi_k phi_l dx and stiffness EI int phi_k'' phi_l'' dx of the
    first ``count`` clamped-free modes (phi(L) = 1), by adaptive quadrature (scipy.quad)."""
    shapes = [cantilever_mode(lam) for lam in CANTILEVER_LAMBDAS[:count]]
    m = np.zeros((count, count))
    k = np.zeros((count, count))
    for a, (phi_a, d2_a) in enumerate(shapes):
        for b, (phi_b, d2_b) in enumerate(shapes):
            m[a, b] = rho * length * quad(lambda x, f=phi_a, g=phi_b: f(x) * g(x), 0, 1, epsabs=1e-12, limit=200)[0]
            k[a, b] = EI / length**3 * quad(lambda x, f=d2_a, g=d2_b: f(x) * g(x), 0, 1, epsabs=1e-10, limit=200)[0]
    return m, k
