"""The spin-up maneuver (Kane, Ryan and Banerjee 1987, J. Guidance 10(2); the beam of Simo and
Vu-Quoc 1986/87) against an independent modal reference (docs/validation-open-plant.md).

A uniform cantilever (L = 10 m, EI = 1.4e4 N m^2, rho A = 1.2 kg/m) on a hub whose angle is
prescribed: it spins up to Ws = 6 rad/s in Ts = 15 s, above the first clamped-free frequency
(3.80 rad/s), so a model without centrifugal stiffening diverges. The reference here is the
textbook linear modal model in the hub frame with the geometric stiffness G (the centrifugal
tension acting on the foreshortening), written from scratch: closed-form clamped-free mode shapes,
Gauss-Legendre mode integrals (checked against ``quad``), ``solve_ivp`` (DOP853). Nothing in the
reference calls micromacro. The library side is ``models/spinup_beam.urdf`` driven by
``PrescribedMotion`` through ``simulate``: the rigid-segment chain's exact kinematics must give the
stiffening by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

Array = NDArray[np.float64]

REPO = Path(__file__).resolve().parents[1]
SPINUP_URDF = REPO / "models" / "spinup_beam.urdf"

LENGTH = 10.0  # [m] L
EI = 1.4e4  # [N m^2]
RHO_A = 1.2  # [kg/m] mass per unit length (12 kg in all)
SPIN_RATE = 6.0  # [rad/s] Ws, the final hub rate
SPIN_UP_TIME = 15.0  # [s] Ts
T_FINAL = 25.0  # [s]
OUTPUT_DT = 0.05  # [s]
GAUSS_POINTS = 200  # Gauss-Legendre points of the mode integrals (quad agrees to 4e-14)
REFERENCE_RTOL, REFERENCE_ATOL = 1e-11, 1e-13  # DOP853 tolerances of the reference [-], [m, m/s]
DIVERGED = 10.0 * LENGTH  # [m] a hub-frame tip deflection beyond this counts as divergence


# ------------------------------------------------------------------------------- the maneuver
def hub_motion(
    t: float, spin_rate: float = SPIN_RATE, spin_up_time: float = SPIN_UP_TIME
) -> tuple[float, float, float]:
    """The prescribed hub angle [rad], rate [rad/s] and acceleration [rad/s^2] at ``t`` [s]:

    theta = (Ws / Ts) [t^2 / 2 + (Ts / 2 pi)^2 (cos(2 pi t / Ts) - 1)]   for t <= Ts,
    theta = Ws t - Ws Ts / 2                                            beyond,

    a smooth spin-up (theta'' = (Ws / Ts)(1 - cos 2 pi t / Ts), zero at both ends) to ``Ws``."""
    if t <= spin_up_time:
        k = 2.0 * math.pi / spin_up_time  # [rad/s]
        c = spin_rate / spin_up_time  # [rad/s^2]
        return (
            c * (0.5 * t * t + (math.cos(k * t) - 1.0) / k**2),
            c * (t - math.sin(k * t) / k),
            c * (1.0 - math.cos(k * t)),
        )
    return spin_rate * t - 0.5 * spin_rate * spin_up_time, spin_rate, 0.0


# ------------------------------------------------------------------- the independent reference
def clamped_free_roots(count: int) -> Array:
    """beta_i L [-] of the clamped-free beam, the roots of 1 + cos(bL) cosh(bL) = 0 (1.8751,
    4.6941, 7.8548, ...), each bracketed around (i - 1/2) pi."""
    roots = [
        brentq(
            lambda z: 1.0 + math.cos(z) * math.cosh(z), (i + 0.5) * math.pi - 1.0, (i + 0.5) * math.pi + 1.0, xtol=1e-15
        )
        for i in range(count)
    ]
    return np.array(roots)


def clamped_free_shape(beta: float, sigma: float, x: Array | float, derivative: int = 0) -> Array:
    """The textbook clamped-free mode phi(x) = cosh bx - cos bx - sigma (sinh bx - sin bx) [-] or
    its ``derivative``-th x-derivative [1/m^derivative]; ``beta`` [1/m], ``sigma`` [-] =
    (cosh bL + cos bL) / (sinh bL + sin bL). Normalised by int_0^L phi^2 dx = L (phi(L) = +-2)."""
    z = beta * np.asarray(x, dtype=float)
    ch, sh, c, s = np.cosh(z), np.sinh(z), np.cos(z), np.sin(z)
    if derivative == 0:
        return ch - c - sigma * (sh - s)
    if derivative == 1:
        return beta * (sh + s - sigma * (ch - c))
    if derivative == 2:
        return beta**2 * (ch + c - sigma * (sh + s))
    raise ValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")


@dataclass(frozen=True)
class RotatingCantilever:
    """The linear modal model of the cantilever in the hub frame (docs/validation-open-plant.md):

        M eta'' + [K + Omega^2 (G - M)] eta = -theta'' f,   w(L, t) = tip . eta

    Attributes (n modes):
        beta: b_i [1/m], shape (n,).
        sigma: the shapes' sigma_i [-], shape (n,).
        mass: M_ij = int rhoA phi_i phi_j dx [kg], shape (n, n).
        stiffness: K_ij = int EI phi_i'' phi_j'' dx [N/m], shape (n, n).
        geometric: G_ij = int T phi_i' phi_j' dx [kg], T = rhoA (L^2 - x^2) / 2 [kg m] (the
            centrifugal tension per unit Omega^2), shape (n, n).
        forcing: f_i = int rhoA x phi_i dx [kg m], shape (n,).
        tip: phi_i(L) [-], shape (n,).
    """

    beta: Array
    sigma: Array
    mass: Array
    stiffness: Array
    geometric: Array
    forcing: Array
    tip: Array


def rotating_cantilever(count: int, points: int = GAUSS_POINTS) -> RotatingCantilever:
    """The modal matrices of ``count`` clamped-free modes by a ``points``-point Gauss-Legendre rule."""
    bl = clamped_free_roots(count)
    beta = bl / LENGTH
    sigma = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
    nodes, weights = np.polynomial.legendre.leggauss(points)
    x, w = 0.5 * LENGTH * (nodes + 1.0), 0.5 * LENGTH * weights  # [m], [m]
    phi, dphi, ddphi = (
        np.array([clamped_free_shape(b, s, x, d) for b, s in zip(beta, sigma, strict=True)]) for d in (0, 1, 2)
    )
    tension = RHO_A * (LENGTH**2 - x**2) / 2.0  # [kg m] per unit Omega^2
    return RotatingCantilever(
        beta=beta,
        sigma=sigma,
        mass=RHO_A * (phi * w) @ phi.T,
        stiffness=EI * (ddphi * w) @ ddphi.T,
        geometric=(dphi * (w * tension)) @ dphi.T,
        forcing=RHO_A * (phi * w) @ x,
        tip=np.array([float(clamped_free_shape(b, s, LENGTH)) for b, s in zip(beta, sigma, strict=True)]),
    )


class SpinupReference(NamedTuple):
    """The reference's response at the output times.

    Fields:
        t: times [s], shape (N,) (shorter than asked when it diverged).
        tip_deflection: w(L, t) in the hub frame [m], shape (N,).
        eta: modal amplitudes [m] (of shapes normalised by int phi^2 dx = L), shape (N, n).
        eta_rate: their rates [m/s], shape (N, n).
        diverged_at: the time [s] |w(L)| passed :data:`DIVERGED`, or ``None``.
        spin_rate: the maneuver's Ws [rad/s].
    """

    t: Array
    tip_deflection: Array
    eta: Array
    eta_rate: Array
    diverged_at: float | None
    spin_rate: float


def modal_acceleration(
    model: RotatingCantilever, t: float, eta: Array, stiffening: bool = True, spin_rate: float = SPIN_RATE
) -> Array:
    """eta'' [m/s^2] of the modal equations at ``t`` [s], ``eta`` [m], in the spin-up to
    ``spin_rate`` [rad/s]; ``stiffening=False`` drops G."""
    _, rate, accel = hub_motion(t, spin_rate)
    geometric = model.geometric if stiffening else 0.0
    stiffness = model.stiffness + rate**2 * (geometric - model.mass)
    return np.linalg.solve(model.mass, -accel * model.forcing - stiffness @ eta)


def spinup_reference(
    modes: int = 3,
    stiffening: bool = True,
    spin_rate: float = SPIN_RATE,
    t_final: float = T_FINAL,
    output_dt: float = OUTPUT_DT,
) -> SpinupReference:
    """Integrate the reference from rest over the spin-up to ``spin_rate`` [rad/s] (DOP853, rtol
    1e-11, atol 1e-13), ``t_final`` [s], output every ``output_dt`` [s], stopping early if the
    tip deflection passes :data:`DIVERGED`."""
    model = rotating_cantilever(modes)
    n = modes
    t_out = np.arange(round(t_final / output_dt) + 1) * output_dt

    def rhs(t: float, y: Array) -> Array:
        return np.concatenate([y[n:], modal_acceleration(model, t, y[:n], stiffening, spin_rate)])

    def blow_up(t: float, y: Array) -> float:
        return abs(float(model.tip @ y[:n])) - DIVERGED

    blow_up.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads the event's attributes
    sol = solve_ivp(
        rhs,
        (0.0, float(t_out[-1])),
        np.zeros(2 * n),
        method="DOP853",
        t_eval=t_out,
        events=blow_up,
        rtol=REFERENCE_RTOL,
        atol=REFERENCE_ATOL,
    )
    if sol.status < 0:
        raise RuntimeError(f"the reference's integration failed: {sol.message}")
    hit = sol.t_events[0]
    eta = sol.y[:n].T
    diverged_at = float(hit[0]) if len(hit) else None
    return SpinupReference(sol.t, eta @ model.tip, eta, sol.y[n:].T, diverged_at, spin_rate)


def reference_hub_torque(ref: SpinupReference) -> Array:
    """The hub torque [N m] of the same Lagrangian, to second order in eta, shape (N,):

    tau = theta'' (J0 + eta^T (M - G) eta) + 2 Omega eta^T (M - G) eta' + f^T eta'',
    J0 = rhoA L^3 / 3 [kg m^2] (docs/validation-open-plant.md)."""
    model = rotating_cantilever(ref.eta.shape[1])
    j0 = RHO_A * LENGTH**3 / 3.0
    soft = model.mass - model.geometric
    out = np.empty(len(ref.t))
    for k, (t, eta, rate_eta) in enumerate(zip(ref.t, ref.eta, ref.eta_rate, strict=True)):
        _, rate, accel = hub_motion(float(t), ref.spin_rate)
        ddeta = modal_acceleration(model, float(t), eta, spin_rate=ref.spin_rate)
        out[k] = accel * (j0 + eta @ soft @ eta) + 2.0 * rate * eta @ soft @ rate_eta + model.forcing @ ddeta
    return out


# ------------------------------------------------------------------------------ the library
class LibrarySpinup(NamedTuple):
    """The library's run: the robot, the result, the hub-frame tip deflection [m], shape (N,), and
    the maneuver's Ws [rad/s]."""

    robot: Any
    result: Any
    tip_deflection: Array
    spin_rate: float


def library_spinup(segments: int | None = None, spin_rate: float = SPIN_RATE) -> LibrarySpinup:
    """Simulate the spin-up to ``spin_rate`` [rad/s] with micromacro (PrescribedMotion on the hub,
    rtol 1e-8, atol 1e-10), the URDF's segments or ``segments``; the tip's world position rotated
    by -theta(t) about z, its y: w(L, t) in the hub frame [m]."""
    import micromacro as mm

    def motion(t: float) -> tuple[float, float, float]:
        return hub_motion(t, spin_rate)

    robot = mm.load_robot(SPINUP_URDF, gravity=False, segments=segments)
    ctrl = mm.PrescribedMotion(robot, {"hub": motion})
    res = mm.simulate(robot, ctrl, t_final=T_FINAL, output_dt=OUTPUT_DT, frames=["tip"], rtol=1e-8, atol=1e-10)
    theta = np.array([motion(float(t))[0] for t in res.t])
    tip = np.asarray(res.frames["tip"])
    return LibrarySpinup(robot, res, -np.sin(theta) * tip[:, 0] + np.cos(theta) * tip[:, 1], spin_rate)


def inverse_dynamics_hub_torque(robot: Any, result: Any, spin_rate: float = SPIN_RATE) -> Array:
    """The hub row of eq. (1), M q'' + h [N m], at the recorded states, shape (N,): the prescribed
    hub acceleration and the modes' q'' from the free rows (no actuator there), M_ee e'' =
    -(h_e + M_e0 theta''); only the robot's public mass_matrix and nonlinear_effects."""
    out = np.empty(len(result.t))
    for k, (t, q, v) in enumerate(zip(result.t, result.q, result.v, strict=True)):
        m, h = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
        accel = hub_motion(float(t), spin_rate)[2]
        ddq = np.concatenate([[accel], np.linalg.solve(m[1:, 1:], -(h[1:] + m[1:, 0] * accel))])
        out[k] = m[0] @ ddq + h[0]
    return out


# ------------------------------------------------------------------------ tests: the reference
class TestReference:
    """The reference on its own: its mode integrals, its convergence, the stiffening's role."""

    def test_mode_integrals_against_closed_forms_and_quad(self) -> None:
        """The Gauss rule against closed forms: M = rhoA L I, K = EI b^4 L I, f_i = 2 rhoA / b_i^2
        (int x phi'''' dx by parts), |phi_i(L)| = 2; and G, which has none, against scipy's
        adaptive quad to 1e-10 relative (measured 4e-14 of the largest entry)."""
        n = 4
        model = rotating_cantilever(n)
        b = model.beta
        np.testing.assert_allclose(model.mass, RHO_A * LENGTH * np.eye(n), rtol=0, atol=1e-10 * RHO_A * LENGTH)
        k_diag = EI * b**4 * LENGTH
        np.testing.assert_allclose(model.stiffness, np.diag(k_diag), rtol=0, atol=1e-10 * k_diag.max())
        np.testing.assert_allclose(model.forcing, 2.0 * RHO_A / b**2, rtol=1e-10)
        np.testing.assert_allclose(np.abs(model.tip), 2.0, rtol=1e-11)

        def by_quad(f: Any) -> float:
            return quad(f, 0.0, LENGTH, epsabs=0.0, epsrel=1e-12, limit=200)[0]

        for i in range(n):
            for j in range(i, n):
                bi, si, bj, sj = b[i], model.sigma[i], b[j], model.sigma[j]

                def g(x: float, bi: float = bi, si: float = si, bj: float = bj, sj: float = sj) -> float:
                    tension = RHO_A * (LENGTH**2 - x * x) / 2.0
                    return tension * float(clamped_free_shape(bi, si, x, 1) * clamped_free_shape(bj, sj, x, 1))

                assert model.geometric[i, j] == pytest.approx(by_quad(g), rel=1e-10, abs=1e-10)
                assert model.geometric[j, i] == pytest.approx(model.geometric[i, j], rel=1e-13)

    def test_stiffening_keeps_the_stiffness_positive_definite(self) -> None:
        """K - Omega^2 M is indefinite once Omega > omega_1 = 3.80 rad/s (so at Ws = 6 rad/s);
        K + Omega^2 (G - M) stays positive definite over the whole maneuver (G - M > 0 here)."""
        model = rotating_cantilever(3)
        omega1 = clamped_free_roots(1)[0] ** 2 * math.sqrt(EI / (RHO_A * LENGTH**4))
        assert omega1 == pytest.approx(3.7977, abs=1e-4)
        for rate in np.linspace(0.0, SPIN_RATE, 61):
            soft = np.linalg.eigvalsh(model.stiffness - rate**2 * model.mass).min()
            stiff = np.linalg.eigvalsh(model.stiffness + rate**2 * (model.geometric - model.mass)).min()
            assert (soft > 0) == (rate < omega1)
            assert stiff > 0

    def test_converges_with_the_mode_count(self) -> None:
        """3 and 4 modes agree within 0.1 % of the peak |w(L)| at every output time (measured
        0.027 %); the peak is about 0.57 m, at t = 6.75 s."""
        three, four = spinup_reference(3), spinup_reference(4)
        peak = np.abs(four.tip_deflection).max()
        assert 0.5 < peak < 0.65
        assert np.abs(three.tip_deflection - four.tip_deflection).max() < 1e-3 * peak

    def test_diverges_without_stiffening(self) -> None:
        """Without G the first mode's stiffness turns negative above omega_1: the tip deflection
        passes 10 L = 100 m (measured at t = 10.1 s; the hub passes omega_1 at 8.5 s and turns at
        4.9 rad/s at 10.1 s); with G it stays below 1 m over the 25 s."""
        soft = spinup_reference(3, stiffening=False)
        assert soft.diverged_at is not None and soft.diverged_at < T_FINAL
        stiff = spinup_reference(3)
        assert stiff.diverged_at is None and len(stiff.t) == round(T_FINAL / OUTPUT_DT) + 1
        assert np.abs(stiff.tip_deflection).max() < 1.0


# -------------------------------------------------------------------------- tests: the model
class TestModel:
    """models/spinup_beam.urdf as the library loads it."""

    robot: Any

    @classmethod
    def setup_class(cls) -> None:
        import micromacro as mm

        cls.robot = mm.load_robot(SPINUP_URDF, gravity=False)

    def test_coordinates_and_tip_frame(self) -> None:
        """The hub, then three modes; the tip at x = L on the straight beam."""
        assert self.robot.coordinate_names == ["hub", "beam:mode1", "beam:mode2", "beam:mode3"]
        q = self.robot.neutral()
        q[0] = 0.3  # [rad]
        np.testing.assert_allclose(
            self.robot.end_effector_position(q, "tip"),
            [LENGTH * math.cos(0.3), LENGTH * math.sin(0.3), 0.0],
            atol=1e-12,
        )

    def test_mass_uniform_along_the_segments(self) -> None:
        """Every segment carries rhoA h at its centre: the hub inertia is rhoA L^3 / 3 exactly, and
        the modal mass terms approach the continuum's (the library's modes are normalised to
        phi(L) = 1): M_0i -> int rhoA x phi_i dx / phi_i(L), M_ij -> int rhoA phi_i phi_j dx /
        (phi_i(L) phi_j(L)), with the chain's O(1/N^2) error (the segments' centres on the chords).
        With the URDF's 40 segments within 0.15 % of M_01 = 34.13 kg m and of rhoA L / 4 = 3 kg
        (measured 0.13 %, 0.48 %: mode 3 is the worst); doubling N divides the errors by 4."""
        import micromacro as mm

        ref = rotating_cantilever(3)
        coupling = ref.forcing / ref.tip  # [kg m]
        modal = ref.mass / np.outer(ref.tip, ref.tip)  # [kg]
        errors = []
        for robot in (self.robot, mm.load_robot(SPINUP_URDF, gravity=False, segments=80)):
            m = robot.mass_matrix(robot.neutral())
            assert m[0, 0] == pytest.approx(RHO_A * LENGTH**3 / 3.0, rel=1e-12)
            errors.append(np.concatenate([m[0, 1:] - coupling, (m[1:, 1:] - modal).ravel()]))
        assert np.abs(errors[0][:3]).max() < 1.5e-3 * coupling[0]
        assert np.abs(errors[0][3:]).max() < 5e-3 * modal[0, 0]
        np.testing.assert_allclose(errors[0] / errors[1], 4.0, rtol=0.02)

    def test_frequencies_against_euler_bernoulli(self) -> None:
        """Locked-hub frequencies against omega_i = (b_i L)^2 sqrt(EI / (rhoA L^4)) = 3.798,
        23.80, 66.64 rad/s: with 40 segments -0.004 %, +0.07 %, +0.24 % (the chain's
        C (b L / N)^2 error, C ~ 1/12); asserted within 0.01 %, 0.1 %, 0.3 %."""
        omega = 2.0 * math.pi * self.robot.natural_frequencies(self.robot.neutral(), locked=True)  # [rad/s]
        theory = clamped_free_roots(3) ** 2 * math.sqrt(EI / (RHO_A * LENGTH**4))
        np.testing.assert_array_less(np.abs(omega / theory - 1.0), [1e-4, 1e-3, 3e-3])


# ------------------------------------------------------------------------ tests: the library
@pytest.fixture(scope="module")
def library() -> LibrarySpinup:
    return library_spinup()


@pytest.fixture(scope="module")
def reference() -> SpinupReference:
    return spinup_reference(3)


def test_library_tip_deflection_matches_the_reference(library: LibrarySpinup, reference: SpinupReference) -> None:
    """The hub-frame tip deflection within 1 % of the reference's peak |w| at every output time
    over the 25 s (measured 0.09 % with 40 segments: the chain is geometrically exact, the
    reference linear in eta, and their gap shrinks as (peak / L)^2 at slower spin-ups)."""
    res = library.result
    np.testing.assert_allclose(res.t, reference.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.q[:, 0], [hub_motion(float(t))[0] for t in res.t], rtol=0, atol=1e-9)
    peak = np.abs(reference.tip_deflection).max()
    assert np.abs(library.tip_deflection - reference.tip_deflection).max() < 1e-2 * peak


def test_library_hub_torque_is_the_inverse_dynamics(library: LibrarySpinup, reference: SpinupReference) -> None:
    """res.tau is the hub row of M q'' + h at the recorded states (:func:`inverse_dynamics_hub_torque`).
    Both sides evaluate eq. (1) at the same states (the library in its compiled plant, the test
    through Pinocchio's CRBA and RNEA), so only round-off separates them: 1e-10 of the peak torque
    (measured 1e-15). The peak is the rigid rod's J0 max theta'' = (rhoA L^3 / 3)(2 Ws / Ts) = 320 N m
    within 1 % (the beam's lag adds 0.2 %). And the torque is the physical one: the reference's
    second-order hub equation agrees within 0.1 % of the peak (measured 0.012 %)."""
    res = library.result
    tau = np.asarray(res.tau)
    assert tau.shape == (len(res.t), 1)
    inverse = inverse_dynamics_hub_torque(library.robot, res)
    peak = np.abs(inverse).max()
    assert peak == pytest.approx(RHO_A * LENGTH**3 / 3.0 * 2.0 * SPIN_RATE / SPIN_UP_TIME, rel=1e-2)
    assert np.abs(tau[:, 0] - inverse).max() < 1e-10 * peak
    assert np.abs(tau[:, 0] - reference_hub_torque(reference)).max() < 1e-3 * peak


def test_the_gap_left_is_the_references_linearisation() -> None:
    """The 0.1 % left is the reference's approximation, not the library's: the chain is
    geometrically exact, the reference keeps the energy to second order in eta (its equations are
    linear), so their gap grows as the square of the deflection. On 80 segments (within 0.005 %
    of the peak of 160 segments: the discretisation is out of the way), the gap in % of the peak
    at Ws = 3 rad/s (peak 0.31 m) over the gap at 6 rad/s (0.57 m) is the square of the peaks'
    ratio within 15 % (measured 1.03; the gap is 0.30-0.33 (peak / L)^2 at 2, 3, 4 and 6 rad/s)."""
    gaps, peaks = [], []
    for rate in (SPIN_RATE, 3.0):
        ref = spinup_reference(3, spin_rate=rate)
        lib = library_spinup(segments=80, spin_rate=rate)
        peak = np.abs(ref.tip_deflection).max()
        gaps.append(np.abs(lib.tip_deflection - ref.tip_deflection).max() / peak)
        peaks.append(peak)
    assert gaps[0] < 2e-3
    assert gaps[1] / gaps[0] == pytest.approx((peaks[1] / peaks[0]) ** 2, rel=0.15)
