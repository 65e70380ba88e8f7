"""The compiled closed loop (:mod:`micromacro.simulation.kernels`) against a numpy oracle.

The oracle (``tests/oracle.py``) writes eqs. (1), (2), (6)-(17) and the macro law out in numpy
from the robots' separate public passes; the library has one implementation of the law
(:mod:`micromacro.control.law`), which the kernels and ``ConstraintController.torques`` share.

- The right-hand side ``ClosedLoop.__call__`` (numba kernels around Pinocchio) equals the oracle's
  to a relative 1e-9 (max abs difference / max abs value) on random states near the reference,
  before, during and after the motion, for: exact and uncertain models, gravity, a nonzero G (17),
  the nominal-kinematics measurement, other constraint joints, a coupled actuation matrix
  (B21 != 0, B22 != I) and the 3D UR5 (p = 3, a line).
- ``ClosedLoop.accelerations`` agrees with the oracle's torques and measurement (1e-9); the public
  API (``ConstraintController.torques``, ``ClosedLoop.reference_rhs``, ``ClosedLoop.measure``)
  does too.
- A path the kernel cannot evaluate itself (a subclass or a wrapper of the library's paths) gives
  the same right-hand side as the path itself (1e-12); the compiled path rows equal eq. (20) and
  the line written out in numpy (1e-14 absolute).
- The kernels' linear algebra against numpy (1e-10 relative) and their failure flags.
- Error paths: divergence, out of reach, near singularity (exact for p = 2, the Frobenius bound
  then Python for p = 3); no evaluation returns non-finite values.
- The loop's finite-difference Jacobian against central differences of the oracle (1e-4).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
import oracle
import pytest
from numpy.typing import NDArray

from micromacro import jit, linalg
from micromacro.control import ConstraintController, law
from micromacro.control import paths as paths_module
from micromacro.control.paths import ArcPath, LinePath, Path, compiled_path, kinematics
from micromacro.exceptions import ControlError, MicromacroError, OutOfReach, SimulationError
from micromacro.model import projection
from micromacro.model.robot import FlexibleRobot
from micromacro.simulation import engine, kernels, plant
from micromacro.simulation.loop import DIVERGENCE_LIMIT, ClosedLoop
from micromacro.studies.scenarios import Scenario

Array = NDArray[np.float64]

RHS_RTOL = 1e-9  # kernel vs oracle form, relative to the largest entry
PATH_RTOL = 1e-12  # compiled path vs the same path evaluated in Python
LINALG_RTOL = 1e-10  # linalg.solve / cholesky_solve vs numpy on well-conditioned systems
JAC_RTOL = 1e-4  # forward-difference Jacobian vs central differences of the oracle


# ----------------------------------------------------------------------------- helpers
@dataclass(frozen=True)
class Case:
    """A closed loop with what it was built from."""

    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController
    loop: ClosedLoop


def relative_difference(a: Array, b: Array) -> float:
    """max |a - b| / max |b| (b: the oracle)."""
    scale = float(np.abs(b).max())
    return float(np.abs(a - b).max()) / max(scale, 1e-300)


def sample_times(path: Path, controller: ConstraintController) -> list[float]:
    """Before the motion, its boundaries, inside it (on and between the reference's knots), after it."""
    T = path.motion_time
    knots = controller.macro_law.knots
    return [-0.5, 0.0, 0.137 * T, float(knots[len(knots) // 3]), 0.61 * T, T, T + 1.0]


def near_reference_state(
    controller: ConstraintController,
    t: float,
    rng: np.random.Generator,
    joint: float = 0.02,
    elastic: float = 5e-3,
    rate: float = 0.2,
) -> Array:
    """x = [q; q']: the reference configuration at t plus uniform perturbations of the joints
    [rad] and elastic coordinates, and random rates [rad/s, m/s] of the given sizes."""
    q = controller.reference.configuration(t)
    nr = controller.nominal.n_rigid
    dq = np.concatenate([rng.uniform(-joint, joint, nr), rng.uniform(-elastic, elastic, q.size - nr)])
    return np.concatenate([q + dq, rng.uniform(-rate, rate, q.size)])


def variant(case: Case, path: Path | None = None, **config: object) -> Case:
    """The case's loop with a modified controller config (same reference) and/or another path."""
    ctrl = case.controller
    cfg = dataclasses.replace(ctrl.config, **config)  # type: ignore[arg-type]
    new = ConstraintController(case.nominal, path or ctrl.path, cfg, reference=ctrl.reference)
    return Case(case.plant, case.nominal, new, ClosedLoop(case.plant, new, new.path))


def assert_matches_reference(case: Case, seed: int, states_per_time: int = 3) -> None:
    """Kernel rhs == oracle rhs to RHS_RTOL at random states near the reference."""
    rng = np.random.default_rng(seed)
    loop, ctrl = case.loop, case.controller
    for t in sample_times(ctrl.path, ctrl):
        for _ in range(states_per_time):
            x = near_reference_state(ctrl, t, rng)
            fast, slow = loop(t, x), oracle.rhs(loop, t, x)
            assert np.isfinite(fast).all()
            err = relative_difference(fast, slow)
            assert err < RHS_RTOL, f"t = {t}: kernel vs oracle {err:.3g} at x = {x.tolist()}"


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def scenario() -> Callable[[str], Case]:
    """``scenario(name)``: the shipped scenario's closed loop, built once for the module."""
    cache: dict[str, Case] = {}

    def get(name: str) -> Case:
        if name not in cache:
            plant, nominal, controller = Scenario.load(name).build()
            cache[name] = Case(plant, nominal, controller, ClosedLoop(plant, controller, controller.path))
        return cache[name]

    return get


G_FIG6 = np.array([4.0, -15.0])  # [N m] a nonzero gravity-compensation term (17)


def with_g(base: Case) -> Case:
    """The case's controller with G = G_FIG6 (same reference)."""
    ctrl = base.controller.with_G(G_FIG6)
    return Case(base.plant, base.nominal, ctrl, ClosedLoop(base.plant, ctrl, ctrl.path))


def joints_2_3(base: Case) -> Case:
    """Constraint joints joint2, joint3 (macro joints 1 and 4): a reference solved anew (coarse grid)."""
    cfg = dataclasses.replace(
        base.controller.config, constraint_joints=("joint2", "joint3"), micro_angles=(0.8, -1.2), reference_grid=60
    )
    ctrl = ConstraintController(base.nominal, base.controller.path, cfg)
    return Case(base.plant, base.nominal, ctrl, ClosedLoop(base.plant, ctrl, ctrl.path))


def coupled_actuation(base: Case) -> Case:
    """fig3a with a coupled actuation matrix: the joint2 actuator also drives joint3's coordinate
    (B21 != 0: the kernel's non-simple branch), joint4's actuator also joint3's (B22 != I) and
    joint2's also joint1's (Bbar != I). Fresh robots: the shared fixture stays untouched."""
    sc = Scenario.load("fig3a")
    nominal = sc.nominal_robot()
    plant = sc.plant_robot(nominal)
    b = nominal.actuation_matrix.copy()
    b[2, 1], b[2, 3], b[0, 1] = 0.4, -0.3, 0.2
    nominal, plant = nominal.with_actuation(b), plant.with_actuation(b)
    ref = base.controller
    ctrl = ConstraintController(nominal, ref.path, ref.config, reference=ref.reference)
    assert not ctrl.simple and np.any(ctrl.B21) and not np.allclose(ctrl.B22, np.eye(2))
    return Case(plant, nominal, ctrl, ClosedLoop(plant, ctrl, ctrl.path))


Builder = Callable[[Callable[[str], Case]], Case]
VARIANTS: dict[str, Builder] = {
    "fig3a": lambda s: s("fig3a"),
    "fig4a": lambda s: s("fig4a"),  # plant differs from nominal (payload), gravity
    "fig6a-G": lambda s: with_g(s("fig6a")),
    "ur5-flex": lambda s: s("ur5-flex"),  # p = 3, LinePath, 3D
    "fig4b-nominal-kinematics": lambda s: variant(s("fig4b"), measurement="nominal-kinematics"),
    "fig3a-joints-4-3": lambda s: variant(  # C in reverse order: B22 a permutation
        s("fig3a"), constraint_joints=("joint4", "joint3"), micro_angles=(math.radians(110.0), math.radians(-70.0))
    ),
    "fig3a-joints-2-3": lambda s: joints_2_3(s("fig3a")),
    "fig3a-coupled-B": lambda s: coupled_actuation(s("fig3a")),
}


@pytest.fixture(scope="module")
def variants(scenario: Callable[[str], Case]) -> Callable[[str], Case]:
    """``variants(name)``: the closed loops of :data:`VARIANTS`, built once for the module."""
    cache: dict[str, Case] = {}

    def get(name: str) -> Case:
        if name not in cache:
            cache[name] = VARIANTS[name](scenario)
        return cache[name]

    return get


# ----------------------------------------------------------------------------- 1. kernel vs oracle
@pytest.mark.parametrize("name", list(VARIANTS))
def test_kernel_matches_readable_form(variants: Callable[[str], Case], name: str) -> None:
    """loop(t, x) == oracle.rhs(loop, t, x) to a relative 1e-9, 3 random states at each of 7
    times (t < 0, t = 0, inside on and off a knot, t = motion_time, after)."""
    assert_matches_reference(variants(name), seed=sum(map(ord, name)))


def test_variants_really_differ(variants: Callable[[str], Case]) -> None:
    """The variants change the right-hand side far beyond 1e-9 (else a constant the kernel
    ignores would go unnoticed): G, the measurement, the actuation coupling."""
    rng = np.random.default_rng(7)
    for name, base in (("fig6a-G", "fig4a"), ("fig4b-nominal-kinematics", None), ("fig3a-coupled-B", "fig3a")):
        case = variants(name)
        t = 0.4 * case.controller.path.motion_time
        x = near_reference_state(case.controller, t, rng)
        if base is None:  # the measurement: the plant's longer link1 moves the true end-effector
            n = case.plant.nq
            endpoint = case.plant.end_effector_position(x[:n])[case.controller.ax]
            nominal = case.nominal.end_effector_position(x[:n])[case.controller.ax]
            assert np.abs(endpoint - nominal).max() > 1e-2  # [m]
            other = ClosedLoop(case.plant, variant(case, measurement="endpoint").controller, case.controller.path)
        else:
            other = variants(base).loop
        assert relative_difference(case.loop(t, x), other(t, x)) > 1e-4


# ----------------------------------------------------------------------------- 2. accelerations
@pytest.mark.parametrize("name", ["fig4a", "fig6a-G", "ur5-flex", "fig4b-nominal-kinematics", "fig3a-joints-4-3"])
def test_accelerations_consistent_with_torques(variants: Callable[[str], Case], name: str) -> None:
    """loop.accelerations(t, q, v) -> (q'', tau, M', delta): tau and M' equal the oracle's torques
    at the oracle's (delta, delta'), delta equals the oracle's, q'' the oracle's rhs (all 1e-9
    relative); the returned arrays are copies (a later evaluation leaves them unchanged)."""
    case = variants(name)
    loop, ctrl, n = case.loop, case.controller, case.plant.nq
    rng = np.random.default_rng(11)
    for t in (-0.3, 0.45 * ctrl.path.motion_time, ctrl.path.motion_time + 0.5):
        x = near_reference_state(ctrl, t, rng)
        q, v = x[:n], x[n:]
        qdd, tau, m_prime, delta = loop.accelerations(t, q, v)
        d_ref, dd_ref = oracle.measure(loop, t, q, v)
        tau_ref, u_ref, c_ref, mp_ref = oracle.torques(ctrl, t, q, v, d_ref, dd_ref)
        assert relative_difference(delta, d_ref) < RHS_RTOL
        assert relative_difference(tau, tau_ref) < RHS_RTOL
        assert relative_difference(tau[ctrl.u_idx], u_ref) < RHS_RTOL
        assert relative_difference(tau[ctrl.c_idx], c_ref) < RHS_RTOL
        assert relative_difference(m_prime, mp_ref) < RHS_RTOL
        assert relative_difference(qdd, oracle.rhs(loop, t, x)[n:]) < RHS_RTOL
        kept = (qdd.copy(), tau.copy(), m_prime.copy(), delta.copy())
        loop(t + 0.01, near_reference_state(ctrl, t + 0.01, rng))
        for a, b in zip((qdd, tau, m_prime, delta), kept, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", list(VARIANTS))
def test_public_api_matches_oracle(variants: Callable[[str], Case], name: str) -> None:
    """The public readable API on the compiled law (ConstraintController.torques from one
    dynamics_terms pass, ClosedLoop.measure, ClosedLoop.reference_rhs) equals the oracle to a
    relative 1e-9 at states before, during and after the motion; effective_inertia at rest
    equals the oracle's M' at zero rates."""
    case = variants(name)
    loop, ctrl, n = case.loop, case.controller, case.plant.nq
    rng = np.random.default_rng(sum(map(ord, name)) + 1)
    for t in (-0.3, 0.45 * ctrl.path.motion_time, ctrl.path.motion_time + 0.5):
        x = near_reference_state(ctrl, t, rng)
        q, v = x[:n], x[n:]
        d_ref, dd_ref = oracle.measure(loop, t, q, v)
        for got, ref in zip(loop.measure(t, q, v), (d_ref, dd_ref), strict=True):
            assert relative_difference(got, ref) < RHS_RTOL
        for got, ref in zip(
            ctrl.torques(t, q, v, d_ref, dd_ref), oracle.torques(ctrl, t, q, v, d_ref, dd_ref), strict=True
        ):
            assert relative_difference(got, ref) < RHS_RTOL
        assert relative_difference(loop.reference_rhs(t, x), oracle.rhs(loop, t, x)) < RHS_RTOL
        zero = np.zeros(ctrl.p)
        mp_ref = oracle.torques(ctrl, t, q, np.zeros(n), zero, zero)[3]
        assert relative_difference(ctrl.effective_inertia(q), mp_ref) < RHS_RTOL


# ----------------------------------------------------------------------------- 3. paths
class ShiftedArc(ArcPath):
    """An ArcPath subclass: not exactly the library's type, so the kernel leaves it to Python."""


class Delegating:
    """A path wrapper with only the protocol's methods (no ``kinematics``)."""

    def __init__(self, inner: Path) -> None:
        self.inner = inner
        self.motion_time = inner.motion_time

    def position(self, t: float) -> Array:
        return self.inner.position(t)

    def velocity(self, t: float) -> Array:
        return self.inner.velocity(t)

    def acceleration(self, t: float) -> Array:
        return self.inner.acceleration(t)


def test_compiled_path_kinds() -> None:
    """Exactly ArcPath and LinePath are compiled; subclasses and wrappers fall back to Python."""
    arc, line = ArcPath(), LinePath((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    assert compiled_path(arc)[0] == paths_module.PATH_ARC
    assert compiled_path(line)[0] == paths_module.PATH_LINE
    for p in (ShiftedArc(), Delegating(arc), Delegating(line)):
        assert compiled_path(p)[0] == paths_module.PATH_PYTHON


def _python_path_of(path: Path, kind: str) -> Path:
    if kind == "delegating":
        return Delegating(path)
    assert isinstance(path, ArcPath)
    return ShiftedArc(**dataclasses.asdict(path))


@pytest.mark.parametrize(("name", "kind"), [("fig3a", "subclass"), ("fig3a", "delegating"), ("ur5-flex", "delegating")])
def test_python_path_matches_compiled_path(scenario: Callable[[str], Case], name: str, kind: str) -> None:
    """A loop on a path the kernel cannot evaluate (PATH_PYTHON) equals the loop on the compiled
    path (same reference) to a relative 1e-12, before, during and after the motion, and keeps
    matching when times repeat (the Python path's cache of rows by t)."""
    case = scenario(name)
    python_path = _python_path_of(case.controller.path, kind)
    slow = variant(case, path=python_path)
    assert not slow.loop.path_compiled  # PATH_PYTHON
    assert case.loop.path_compiled
    rng = np.random.default_rng(5)
    times = sample_times(case.controller.path, case.controller)
    for t in times + times[::-1]:
        x = near_reference_state(case.controller, t, rng)
        err = relative_difference(slow.loop(t, x), case.loop(t, x))
        assert err < PATH_RTOL, f"t = {t}: python path vs compiled {err:.3g}"
        assert relative_difference(oracle.rhs(slow.loop, t, x), oracle.rhs(case.loop, t, x)) < PATH_RTOL


PATHS = [
    ArcPath(),
    ArcPath(radius=1.7, theta_f=-0.9, w=0.5 * math.pi, phi0=0.4, centre=(0.2, -0.1, 0.3)),
    LinePath((0.70, 0.12, -0.02), (0.45, 0.42, 0.18)),
    LinePath((2.0, 0.0, 0.0), (1.5, 1.0, 0.0), w=0.5 * math.pi),
]


def eq20_rows(path: ArcPath | LinePath, t: float) -> Array:
    """p_d, p_d', p_d'' of the arc (20) or the line written out in numpy (independent of the library)."""
    if 0.0 < t < math.pi / path.w:
        c = math.cos(path.w * t)
        s, ds, dds = 0.5 * (1.0 - c), 0.5 * path.w * math.sin(path.w * t), 0.5 * path.w**2 * c
    else:
        s, ds, dds = (0.0 if t <= 0.0 else 1.0), 0.0, 0.0
    if isinstance(path, LinePath):
        a, b = np.array(path.start), np.array(path.end)
        return np.array([a + s * (b - a), ds * (b - a), dds * (b - a)])
    phi, dphi, ddphi = path.phi0 + path.theta_f * s, path.theta_f * ds, path.theta_f * dds
    e, de = np.array([math.cos(phi), math.sin(phi), 0.0]), np.array([-math.sin(phi), math.cos(phi), 0.0])
    r = path.radius
    return np.array([np.array(path.centre) + r * e, r * dphi * de, r * (ddphi * de - dphi**2 * e)])


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
def test_path_rows(path: ArcPath | LinePath) -> None:
    """paths.kinematics(path, t), the paths' position, velocity, acceleration and the kernel's own
    rows (paths.path_rows with the path's model, compiled_path) equal eq. (20) / the line in
    numpy to 1e-14 absolute, at t < 0, t = 0, inside, t = motion_time and after; at rest outside
    the motion."""
    T = path.motion_time
    for t in (-1.0, 0.0, 1e-3 * T, 0.3 * T, 0.5 * T, 0.999 * T, T, T + 2.0):
        expected = eq20_rows(path, t)
        np.testing.assert_allclose(kinematics(path, t), expected, rtol=0, atol=1e-14)
        methods = np.array([path.position(t), path.velocity(t), path.acceleration(t)])
        np.testing.assert_allclose(methods, expected, rtol=0, atol=1e-14)
        rows = np.full((3, 3), np.nan)
        paths_module.path_rows(compiled_path(path), float(t), rows)
        np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-14)
        if t <= 0.0 or t >= T:
            np.testing.assert_array_equal(expected[1:], 0.0)


# ----------------------------------------------------------------------------- 4. linear algebra
def _well_conditioned(n: int, rng: np.random.Generator) -> Array:
    """A random (n, n) matrix with singular values in [1, 10] (condition number <= 10)."""
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    v, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (u * rng.uniform(1.0, 10.0, n)) @ v.T


@pytest.mark.parametrize("n", range(1, 13))
def test_lu_solve_matches_numpy(n: int) -> None:
    """linalg.solve(a, piv, b) solves a X = b (1, 2 and 5 right-hand sides) to a relative 1e-10 of
    numpy.linalg.solve, including a matrix whose first pivot is zero (needs the row swap)."""
    rng = np.random.default_rng(100 + n)
    mats = [_well_conditioned(n, rng) for _ in range(3)]
    if n > 1:
        perm = np.roll(np.eye(n), 1, axis=0) @ _well_conditioned(n, rng)
        perm[0, 0] = 0.0
        mats.append(perm)
    for a in mats:
        for r in (1, 2, 5):
            b = rng.standard_normal((n, r))
            expected = np.linalg.solve(a, b)
            a_work, x = a.copy(), b.copy()
            assert linalg.solve(a_work, np.empty(n), x)
            assert relative_difference(x, expected) < LINALG_RTOL


@pytest.mark.parametrize("n", [1, 2, 5, 9])
def test_lu_solve_flags_singular(n: int) -> None:
    """An exactly singular matrix (a zero column, a zero row) or a NaN entry: False, and the
    right-hand side holds no NaN or infinity (nothing is divided by the zero pivot)."""
    rng = np.random.default_rng(200 + n)
    for spoil in ("column", "row", "nan"):
        for where in range(n):
            a = _well_conditioned(n, rng)
            if spoil == "column":
                a[:, where] = 0.0
            elif spoil == "row":
                a[where] = 0.0
            else:
                a[where, (where + 1) % n] = np.nan
            b = rng.standard_normal((n, 2))
            assert not linalg.solve(a, np.empty(n), b), (spoil, where)
            if spoil != "nan":
                assert np.isfinite(b).all()


def _cholesky_solve(a: Array, b: Array) -> bool:
    """a x = b in place by the plant's compiled factorisation and solve (a overwritten by L)."""
    return bool(plant.cholesky(a)) and bool(plant.cholesky_solve(a, b))


@pytest.mark.parametrize("n", range(1, 13))
def test_cholesky_solve_matches_numpy(n: int) -> None:
    """plant.cholesky and plant.cholesky_solve (eq. 1's one solve) solve a x = b for SPD a
    (condition <= 100) to a relative 1e-10."""
    rng = np.random.default_rng(300 + n)
    for _ in range(3):
        u, _ = np.linalg.qr(rng.standard_normal((n, n)))
        a = (u * rng.uniform(0.1, 10.0, n)) @ u.T
        a = 0.5 * (a + a.T)
        b = rng.standard_normal(n)
        expected = np.linalg.solve(a, b)
        x = b.copy()
        assert _cholesky_solve(a.copy(), x)
        assert relative_difference(x, expected) < LINALG_RTOL


@pytest.mark.parametrize("n", [1, 2, 6, 10])
def test_cholesky_solve_flags_not_positive_definite(n: int) -> None:
    """Symmetric with one negative or zero eigenvalue, or a NaN on the diagonal: False."""
    rng = np.random.default_rng(400 + n)
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    for bad in (-1.0, 0.0):
        lam = rng.uniform(1.0, 5.0, n)
        lam[rng.integers(n)] = bad
        a = (u * lam) @ u.T
        a = 0.5 * (a + a.T)
        if bad == 0.0:  # exactly semidefinite: a zero row and column
            a = np.diag(lam)
        assert not _cholesky_solve(a, rng.standard_normal(n))
    a = np.eye(n)
    a[n - 1, n - 1] = np.nan
    assert not _cholesky_solve(a, np.ones(n))


def _dense_from_csc(ptr: NDArray[np.int64], rows: NDArray[np.int64], vals: Array, shape: tuple[int, int]) -> Array:
    out = np.zeros(shape)
    for col in range(shape[1]):
        for e in range(ptr[col], ptr[col + 1]):
            out[rows[e], col] += vals[e]
    return out


def test_csc_reconstructs_projection(scenario: Callable[[str], Case]) -> None:
    """csc(P) holds exactly P's nonzeros, by columns with ascending rows: the robots' projections
    (rigid joints one entry, modes one per segment joint) and a random matrix with an empty column."""
    rng = np.random.default_rng(9)
    rand = rng.standard_normal((7, 5)) * (rng.random((7, 5)) < 0.4)
    rand[:, 2] = 0.0
    mats = [scenario(s).plant.projection for s in ("fig3a", "ur5-flex")] + [scenario("fig4b").nominal.projection, rand]
    for p in mats:
        ptr, rows, vals = projection.csc(p)
        assert ptr[0] == 0 and ptr[-1] == len(rows) == len(vals) == np.count_nonzero(p)
        assert np.all(np.diff(ptr) >= 0)
        for col in range(p.shape[1]):
            assert np.all(np.diff(rows[ptr[col] : ptr[col + 1]]) > 0)
        np.testing.assert_array_equal(_dense_from_csc(ptr, rows, vals, p.shape), p)


# ----------------------------------------------------------------------------- 5. error paths
@pytest.mark.parametrize(
    "spoil",
    ["nan-position", "nan-rate", "inf-position", "rate-above-limit", "negative-rate-above-limit"],
)
def test_divergence_raises_with_time(scenario: Callable[[str], Case], spoil: str) -> None:
    """A non-finite state or a rate beyond DIVERGENCE_LIMIT: SimulationError saying "diverged"
    and "t = <t> s", with .time = t and .state = x."""
    case = scenario("fig3a")
    n, t = case.plant.nq, 0.8123
    x = near_reference_state(case.controller, t, np.random.default_rng(1))
    if spoil == "nan-position":
        x[4] = np.nan
    elif spoil == "nan-rate":
        x[n + 1] = np.nan
    elif spoil == "inf-position":
        x[0] = np.inf
    elif spoil == "rate-above-limit":
        x[n + 2] = 1.01 * DIVERGENCE_LIMIT
    else:
        x[-1] = -1.5 * DIVERGENCE_LIMIT
    with pytest.raises(SimulationError, match=r"diverged.*t = 0\.8123 s") as err:
        case.loop(t, x)
    assert err.value.time == t
    np.testing.assert_array_equal(err.value.state, x)


def test_rate_below_divergence_limit_evaluates(scenario: Callable[[str], Case]) -> None:
    """A rate just below DIVERGENCE_LIMIT is evaluated (finite, equal to the oracle)."""
    case = scenario("fig3a")
    n, t = case.plant.nq, 0.5
    x = near_reference_state(case.controller, t, np.random.default_rng(2))
    x[n + 2] = 0.99 * DIVERGENCE_LIMIT
    out = case.loop(t, x)
    assert np.isfinite(out).all()
    assert relative_difference(out, oracle.rhs(case.loop, t, x)) < RHS_RTOL


@pytest.mark.parametrize(("name", "offset"), [("fig3a", 0.4), ("fig4a", -0.3), ("ur5-flex", -0.5)])
def test_out_of_reach_raises(scenario: Callable[[str], Case], name: str, offset: float) -> None:
    """The first macro joint far off its reference puts the path point beyond the micro arm's
    reach: OutOfReach naming the reach and t; the loop then evaluates a good state correctly
    (no stale buffers)."""
    case = scenario(name)
    ctrl, t = case.controller, 0.3 * case.controller.path.motion_time
    x = near_reference_state(ctrl, t, np.random.default_rng(3))
    good = x.copy()
    x[ctrl.macro_law.macro[0]] += offset  # [rad]
    assert ctrl.reach_fraction(t, x[: case.plant.nq]) > ctrl.config.reach_ratio
    with pytest.raises(OutOfReach, match=rf"reach at t = {t:.3f} s") as err:
        case.loop(t, x)
    assert err.value.time == t and err.value.joint in ctrl.nominal.rigid_joints
    assert relative_difference(case.loop(t, good), oracle.rhs(case.loop, t, good)) < RHS_RTOL
    # accelerations() serves the rest-state solve, whose iterates may pass out of reach: no reach test
    n = case.plant.nq
    qdd, *_ = case.loop.accelerations(t, x[:n], x[n:])
    assert relative_difference(qdd, oracle.rhs(case.loop, t, x)[n:]) < RHS_RTOL


@pytest.mark.parametrize(
    ("name", "ratio", "raises"),
    [("fig3a", 0.97, False), ("fig3a", 1.03, True), ("ur5-flex", 0.97, False), ("ur5-flex", 1.03, True)],
)
def test_singularity_threshold(scenario: Callable[[str], Case], name: str, ratio: float, raises: bool) -> None:
    """At the reference's start configuration (t < 0, at rest) the mobility 1 / sigma_max(M')
    equals mobility0: a singularity_ratio of 0.97 passes, 1.03 raises OutOfReach ("singularity").
    For p = 2 the kernel's sigma_max is exact; for p = 3 a ratio of 0.97 makes its Frobenius bound
    inconclusive (checked here) and Python decides, and the rhs still equals the oracle."""
    case = variant(scenario(name), singularity_ratio=ratio)
    ctrl, t = case.controller, -0.2
    x = np.concatenate([ctrl.reference.configuration(t), np.zeros(case.plant.nq)])
    mob_min = ratio * ctrl.mobility0
    m_prime = ctrl.effective_inertia(x[: case.plant.nq])
    if ctrl.p == 3 and not raises:
        assert np.linalg.norm(m_prime) * mob_min > 1.0  # the kernel returns CHECK_MOBILITY here
    if raises:
        with pytest.raises(OutOfReach, match=r"singularity at t = -0\.200 s"):
            case.loop(t, x)
    else:
        out = case.loop(t, x)
        assert relative_difference(out, oracle.rhs(case.loop, t, x)) < RHS_RTOL


def test_evaluations_never_silently_non_finite(scenario: Callable[[str], Case]) -> None:
    """Hostile states (large joint offsets, rates up to 0.9 DIVERGENCE_LIMIT, large elastic
    coordinates): each evaluation either raises a MicromacroError or returns finite values equal
    to the oracle (1e-9); both outcomes occur."""
    rng = np.random.default_rng(13)
    returned = raised = 0
    for name in ("fig3a", "ur5-flex"):
        case = scenario(name)
        ctrl, n, nr = case.controller, case.plant.nq, case.plant.n_rigid
        for _ in range(25):
            t = float(rng.uniform(-1.0, ctrl.path.motion_time + 1.0))
            q = ctrl.reference.configuration(t)
            q[:nr] += rng.uniform(-0.3, 0.3, nr) * rng.random()
            q[nr:] += rng.uniform(-0.2, 0.2, n - nr) * rng.random()
            v = rng.standard_normal(n) * 10 ** rng.uniform(-2, math.log10(0.9 * DIVERGENCE_LIMIT / 3))
            x = np.concatenate([q, v])
            try:
                out = case.loop(t, x)
            except MicromacroError:
                raised += 1
                continue
            returned += 1
            assert np.isfinite(out).all(), x.tolist()
            assert relative_difference(out, oracle.rhs(case.loop, t, x)) < RHS_RTOL
    assert returned > 5 and raised > 5, (returned, raised)


def test_straight_micro_arm_is_evaluated_or_refused(scenario: Callable[[str], Case]) -> None:
    """joint4 folded straight (0 rad): a ControlError or a finite rhs equal to the oracle."""
    case = scenario("fig3a")
    t = 0.5
    x = near_reference_state(case.controller, t, np.random.default_rng(17))
    x[3] = 0.0
    try:
        out = case.loop(t, x)
    except ControlError:
        return
    assert np.isfinite(out).all()
    assert relative_difference(out, oracle.rhs(case.loop, t, x)) < RHS_RTOL


# ----------------------------------------------------------------------------- 6. Jacobian
def _central(f: Callable[[Array], Array], x: Array) -> Array:
    """df/dx by central differences (step 1e-6 max(1, |x_i|))."""
    central = np.empty((x.size, x.size))
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        central[:, i] = (f(xp) - f(xm)) / (2 * h)
    return central


def _central_oracle(loop: ClosedLoop, t: float, x: Array) -> Array:
    """df/dx by central differences of the oracle's rhs."""
    return _central(lambda xi: oracle.rhs(loop, t, xi), x)


def test_jacobian_matches_central_differences(scenario: Callable[[str], Case]) -> None:
    """loop.jacobian(t, x) (forward differences of the kernel rhs) equals central differences of
    the oracle's rhs (step 1e-6 max(1, |x_i|)) to a relative 1e-4 of its largest entry on a fig3a
    state mid-motion; it costs 2 n + 1 evaluations (x.size + 1)."""
    case = scenario("fig3a")
    loop, t = case.loop, 0.7
    x = near_reference_state(case.controller, t, np.random.default_rng(19))
    before = loop.evaluations
    jac = loop.jacobian(t, x)
    assert loop.evaluations - before == x.size + 1
    central = _central_oracle(loop, t, x)
    assert np.isfinite(jac).all()
    assert relative_difference(jac, central) < JAC_RTOL


@pytest.mark.parametrize("name", list(VARIANTS))
def test_structured_jacobian_matches_central_differences(variants: Callable[[str], Case], name: str) -> None:
    """loop.structured_jacobian(t, x) (the law and eq. 1 differentiated in closed form) equals
    central differences of the oracle's rhs to a relative 1e-7 of its largest entry (tighter than
    forward differences of whole evaluations reach: it is exact up to rounding, the bound is the
    central differences' own error) at two states mid-motion on every variant (plant differing from
    the model, 3D, nominal kinematics, reversed and other constraint joints, coupled actuation); it
    makes one evaluation when the loop's last was elsewhere and none when it was at (t, x)."""
    case = variants(name)
    loop = case.loop
    rng = np.random.default_rng(23)
    for t in (0.4, 0.5 * case.controller.path.motion_time):
        x = near_reference_state(case.controller, t, rng)
        central = _central_oracle(loop, t, x)
        loop.evaluate(t + 1.0, x, diagnose=False)  # elsewhere
        before = loop.evaluations
        jac = loop.structured_jacobian(t, x)
        assert loop.evaluations - before == 1
        assert np.isfinite(jac).all()
        assert relative_difference(jac, central) < 1e-7, f"{name} at t = {t} s"
        loop.evaluate(t, x, diagnose=False)
        before = loop.evaluations
        again = loop.structured_jacobian(t, x)
        assert loop.evaluations == before
        np.testing.assert_array_equal(again, jac)


@pytest.mark.parametrize("name", ["fig4a", "ur5-flex", "fig3a-coupled-B"])
def test_plant_structured_jacobian_matches_central_differences(variants: Callable[[str], Case], name: str) -> None:
    """The plant alone under held torques (the sampled loop's hold intervals): plant_structured_jacobian
    (Pinocchio's RNEA derivatives at the plant's acceleration) equals central differences of
    plant_rhs to a relative 1e-6 of its largest entry, for two evaluations."""
    case = variants(name)
    loop = case.loop
    x = near_reference_state(case.controller, 0.5, np.random.default_rng(37))
    tau = np.random.default_rng(41).uniform(-20.0, 20.0, loop.B.shape[1])
    central = _central(lambda xi: loop.plant_rhs(0.5, xi, tau), x)
    before = loop.evaluations
    jac = loop.plant_structured_jacobian(0.5, x, tau)
    assert loop.evaluations - before == 1
    assert relative_difference(jac, central) < 1e-6


def test_structured_jacobian_on_the_converged_plant(scenario: Callable[[str], Case]) -> None:
    """On the converged plant under the paper model's controller (T != I, eq. M1: the nominal
    model's passes move along P_nom T), structured_jacobian equals central differences of the
    oracle to a relative 1e-7, and leaves the loop's diagnostics at (t, x)."""
    case = scenario("fig6a")
    plant = case.plant.converged()
    loop = ClosedLoop(plant, case.controller, case.controller.path)
    rng = np.random.default_rng(29)
    t = 0.6
    q = plant.static_equilibrium(loop.plant_configuration(case.controller.reference.configuration(t)))
    x = np.concatenate([q + rng.uniform(-1e-3, 1e-3, q.size), rng.uniform(-0.2, 0.2, q.size)])
    central = _central_oracle(loop, t, x)
    jac = loop.structured_jacobian(t, x)
    assert jac.shape == (2 * plant.nq, 2 * plant.nq)
    assert relative_difference(jac, central) < 1e-7
    c_after = loop.C.copy()
    loop.evaluate(t, x, diagnose=False)
    np.testing.assert_array_equal(c_after, loop.C)


def test_structured_jacobian_with_torques_at_their_limits(scenario: Callable[[str], Case]) -> None:
    """With one U and one C actuator held at their effort limits (half their torque at the state),
    the clamped torques do not move with the state: structured_jacobian still equals central
    differences of the oracle (which clips tau itself) to a relative 1e-7, and differs from the
    unlimited loop's Jacobian."""
    base = scenario("fig4a")
    t = 0.8
    x = near_reference_state(base.controller, t, np.random.default_rng(43))
    base.loop.evaluate(t, x, diagnose=False)
    tau = base.loop.applied_torques()
    limits = np.full(tau.size, np.inf)
    u0, c0 = int(base.controller.u_idx[0]), int(base.controller.c_idx[0])
    limits[[u0, c0]] = 0.5 * np.abs(tau[[u0, c0]])
    case = variant(base, torque_limits=tuple(limits))
    loop = case.loop
    central = _central_oracle(loop, t, x)
    jac = loop.structured_jacobian(t, x)
    np.testing.assert_array_equal(np.abs(loop.applied_torques()[[u0, c0]]), limits[[u0, c0]])
    assert relative_difference(jac, central) < 1e-7
    assert relative_difference(jac, base.loop.structured_jacobian(t, x)) > 1e-3


def test_structured_jacobian_falls_back_for_the_augmented_loop(scenario: Callable[[str], Case]) -> None:
    """With integral action the state carries z: structured_jacobian is the forward-difference
    Jacobian of the whole (augmented) state, 2 n + p + 1 evaluations."""
    case = variant(with_g(scenario("fig6a")), integral_gain=50.0)
    loop = case.loop
    x = np.concatenate(
        [near_reference_state(case.controller, 0.5, np.random.default_rng(31)), np.zeros(loop.size - 2 * loop.n)]
    )
    before = loop.evaluations
    jac = loop.structured_jacobian(0.5, x)
    assert jac.shape == (loop.size, loop.size)
    assert loop.evaluations - before == loop.size + 1
    np.testing.assert_allclose(jac, loop.jacobian(0.5, x), rtol=0, atol=1e-12 * np.abs(jac).max())


def test_macro_tip_is_the_first_constraint_joint_along_the_chain(variants: Callable[[str], Case]) -> None:
    """Listing the constraint joints in reverse (joint4, joint3) names the same macro tip (joint3) and
    gives the same reach fraction as (joint3, joint4): reach is measured from the micro arm's base."""
    straight, reverse = variants("fig3a"), variants("fig3a-joints-4-3")
    assert straight.controller.macro_tip_frame == reverse.controller.macro_tip_frame == "joint3"
    for t in (0.0, 1.3, 4.0):
        q = straight.controller.reference.configuration(t)
        a, b = straight.controller.reach_fraction(t, q), reverse.controller.reach_fraction(t, q)
        assert abs(a - b) < 1e-12, f"t = {t}: reach fraction {a} vs {b} with the joints reversed"


# ----------------------------------------------------------------------------- review findings
@dataclass(frozen=True)
class LiftedArc(ArcPath):
    """An arc whose position alone is overridden (raised 5 cm in y): its inherited ``kinematics``
    would ignore that; the loop must use the overriding methods."""

    def position(self, t: float) -> NDArray[np.float64]:
        return super().position(t) + np.array([0.0, 0.05, 0.0])


class SharedBuffer:
    """A path whose ``kinematics`` fills one buffer it keeps (the loop must copy what it caches)."""

    def __init__(self, path: ArcPath) -> None:
        self.path, self.motion_time, self.buf = path, path.motion_time, np.zeros((3, 3))

    def position(self, t: float) -> NDArray[np.float64]:
        return self.path.position(t)

    def velocity(self, t: float) -> NDArray[np.float64]:
        return self.path.velocity(t)

    def acceleration(self, t: float) -> NDArray[np.float64]:
        return self.path.acceleration(t)

    def kinematics(self, t: float) -> NDArray[np.float64]:
        self.buf[:] = kinematics(self.path, t)
        return self.buf


def _on_path(case: Case, path: Path) -> ClosedLoop:
    ctrl = ConstraintController(case.nominal, path, case.controller.config, reference=case.controller.reference)
    return ClosedLoop(case.plant, ctrl, path)


def test_a_subclass_overriding_position_is_tracked_as_overridden(scenario: Callable[[str], Case]) -> None:
    """kinematics() of a subclass that overrides position() uses the override; the loop's error
    then equals measure() (0.05 m off in y) and the rhs equals the oracle."""
    base = scenario("fig3a")
    lifted = LiftedArc(**dataclasses.asdict(base.controller.path))
    np.testing.assert_allclose(kinematics(lifted, 1.0)[0], lifted.position(1.0), rtol=0, atol=1e-15)
    loop = _on_path(base, lifted)
    x = near_reference_state(base.controller, 1.0, np.random.default_rng(11))
    n = base.plant.nq
    _, _, _, delta = loop.accelerations(1.0, x[:n], x[n:])
    np.testing.assert_allclose(delta, loop.measure(1.0, x[:n], x[n:])[0], rtol=0, atol=1e-12)
    assert relative_difference(loop(1.0, x), oracle.rhs(loop, 1.0, x)) < RHS_RTOL


def test_cached_path_rows_are_copies(scenario: Callable[[str], Case]) -> None:
    """Evaluations at t = 1, 1.05, then 1 again: the third equals the first although the path
    reuses one buffer for every t."""
    base = scenario("fig3a")
    loop = _on_path(base, SharedBuffer(base.controller.path))
    x = near_reference_state(base.controller, 1.0, np.random.default_rng(12))
    first = loop(1.0, x)
    assert np.abs(loop(1.05, x) - first).max() > 1e-3 * np.abs(first).max()  # another t, another rhs
    np.testing.assert_array_equal(loop(1.0, x), first)
    assert relative_difference(first, oracle.rhs(loop, 1.0, x)) < RHS_RTOL


def test_malformed_state_or_time_is_refused_or_converted(scenario: Callable[[str], Case]) -> None:
    """A state of the wrong length is a StateError naming the shape; a list, a float32 array, a
    strided view and an integer time give the float64 result."""
    from micromacro.exceptions import StateError

    case = scenario("fig3a")
    x = near_reference_state(case.controller, 1.0, np.random.default_rng(13))
    for bad in (x[:6], np.concatenate([x, [0.0]])):
        with pytest.raises(StateError, match=rf"shape \(12,\), got \({bad.size},\)"):
            case.loop(1.0, bad)
    expected = case.loop(1.0, x)
    strided = np.zeros((2, x.size))
    strided[0] = x
    for same in (x.tolist(), strided.T[:, 0]):
        np.testing.assert_array_equal(case.loop(1, same), expected)
    assert relative_difference(case.loop(1.0, x.astype(np.float32)), expected) < 1e-5  # float32 input rounding


def test_non_finite_inputs_are_named(scenario: Callable[[str], Case]) -> None:
    """A non-finite G is refused when the controller is built; a non-finite time or path value
    gives a SimulationError that says so (no NaN right-hand side)."""
    case = scenario("fig3a")
    with pytest.raises(ControlError, match=r"G must be finite"):
        case.controller.with_G([math.nan, 0.0])
    x = near_reference_state(case.controller, 1.0, np.random.default_rng(14))
    with pytest.raises(SimulationError, match=r"non-finite right-hand side from a finite state.*check the path"):
        case.loop(math.nan, x)
    assert not case.controller.G.flags.writeable  # the loop copied it: changing it needs with_G


def test_actuators_must_match_between_plant_and_controller(scenario: Callable[[str], Case]) -> None:
    """A plant with an extra actuator column (on a modal coordinate) is refused with the shapes."""
    case = scenario("fig3a")
    plant = Scenario.load("fig3a").build()[0]
    plant = plant.with_actuation(np.hstack([plant.actuation_matrix, np.eye(plant.nq)[:, [plant.n_rigid]]]))
    with pytest.raises(ControlError, match=r"actuation matrix B has shape \(6, 5\), the controller's model \(6, 4\)"):
        ClosedLoop(plant, case.controller, case.controller.path)


def test_kernels_compile_uncached_with_a_warning_when_no_cache_is_writable(monkeypatch: pytest.MonkeyPatch) -> None:
    """numba refuses cache=True when no cache location is writable (RuntimeError at decoration):
    the kernel is then compiled without a cache, with one RuntimeWarning saying what to set."""
    import numba

    real = numba.njit

    def refusing(*args: object, **kwargs: object) -> object:
        if kwargs.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'kernels.py'")
        return real(*args, **kwargs)

    monkeypatch.setattr(numba, "njit", refusing)
    monkeypatch.setattr(kernels.njit, "warned", False, raising=False)

    def twice(a: float) -> float:
        return 2.0 * a

    with pytest.warns(RuntimeWarning, match=r"cannot cache its kernels .* set NUMBA_CACHE_DIR"):
        compiled = kernels.njit(twice)
    assert compiled(1.5) == 3.0 and hasattr(compiled, "py_func")


def test_a_slow_first_evaluation_is_announced(
    scenario: Callable[[str], Case], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """The first loop of a process evaluates once when built; when that takes over half a second
    (numba compiling) the 'micromacro' logger says so, and only then."""
    import time

    import micromacro.simulation.loop as simulation

    case = scenario("fig3a")
    real = kernels.prepare

    def slow(*args: object) -> int:
        time.sleep(0.8)
        return real(*args)

    for delay, announced in ((slow, True), (real, False)):
        monkeypatch.setattr(simulation, "_warmed", False)
        monkeypatch.setattr(kernels, "prepare", delay)
        caplog.clear()
        with caplog.at_level("INFO", logger="micromacro"):
            ClosedLoop(case.plant, case.controller, case.controller.path)
        assert any("compiling the closed loop's kernels" in r.getMessage() for r in caplog.records) == announced
        assert simulation._warmed


def test_a_failing_first_evaluation_stops_the_second_process(
    scenario: Callable[[str], Case], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first loop's warm-up waits for the second compiling process only when it succeeds: when
    it fails, the error is raised at once and the second process is stopped, not waited for."""
    import micromacro.simulation.loop as simulation
    from micromacro.simulation import precompile

    case = scenario("fig3a")
    second = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])

    def broken(*args: object) -> int:
        raise RuntimeError("a broken kernel")

    monkeypatch.setattr(simulation, "_warmed", False)
    monkeypatch.setattr(precompile, "wanted", lambda: True)
    monkeypatch.setattr(precompile, "start", lambda loop: second)
    monkeypatch.setattr(kernels, "prepare", broken)
    try:
        with pytest.raises(RuntimeError, match="a broken kernel"):
            ClosedLoop(case.plant, case.controller, case.controller.path)
        assert second.poll() is not None  # stopped (a wait would have taken two minutes)
    finally:
        second.kill()
        second.wait()


# ----------------------------------------------------------------------------- the models and data
def test_loop_models_hold_their_modules_values(scenario: Callable[[str], Case]) -> None:
    """The loop's models are its parts' own (each built by the module that owns the quantity):
    the plant's P (by columns), [K D] and B; the nominal model's P_nom T, P_nom and [K T, D T];
    the macro law's spline, gains and macro joints; the path's parameters; the controller's law
    model (gains, G, axes, partition, torque limits, reach thresholds); all read-only."""
    for name in ("fig3a", "ur5-flex", "fig4b"):
        case = scenario(name)
        ctrl, law_u, robot, loop = case.controller, case.controller.macro_law, case.plant, case.loop
        model = loop.model
        pp, pn = (np.asarray(p) for p in loop.engine.projections)
        t_map = loop.T
        expected = {
            "plant.projection": _dense_from_csc(*model.plant.projection, pp.shape) - pp,
            "plant.kd": model.plant.kd - np.hstack([robot.stiffness_matrix, robot.damping_matrix]),
            "plant.b": model.plant.b - robot.actuation_matrix,
            "nominal.lift": _dense_from_csc(*model.nominal.lift, (pn.shape[0], robot.nq)) - pn @ t_map,
            "nominal.projection": _dense_from_csc(*model.nominal.projection, pn.shape) - pn,
            "nominal.kd": model.nominal.kd
            - np.hstack([case.nominal.stiffness_matrix @ t_map, case.nominal.damping_matrix @ t_map]),
        }
        for key, diff in expected.items():
            np.testing.assert_allclose(diff, 0.0, rtol=0, atol=1e-12, err_msg=f"{name}: {key}")
        assert model.plant.n == robot.nq and model.plant.divergence == DIVERGENCE_LIMIT
        for got, want in (
            (model.macro.knots, law_u.knots),
            (model.macro.pieces, law_u.pieces),
            (model.macro.rest, law_u.rest_feedforward),
            (model.macro.kp, law_u.joint_kp),
            (model.macro.kd, law_u.joint_kd),
            (model.macro.macro, law_u.macro),
            (model.path.params, compiled_path(ctrl.path).params),
            (model.law.g, ctrl.G),
            (model.law.ax, ctrl.ax),
            (model.law.partition.r1, ctrl.r1),
            (model.law.partition.r2, ctrl.r2),
            (model.law.partition.b12_b22inv, ctrl.B12_B22inv),
            (model.law.partition.bbar, ctrl.Bbar),
            (model.law.partition.b21, ctrl.B21),
            (model.law.partition.b22inv, ctrl.B22_inv),
            (model.law.tau_limit, ctrl.torque_limits),
            (model.law.u_idx, ctrl.u_idx),
            (model.law.c_idx, ctrl.c_idx),
        ):
            np.testing.assert_array_equal(got, want)
        assert model.path.kind == compiled_path(ctrl.path).kind
        assert (model.law.kp, model.law.kv, model.law.ki) == (ctrl.gains.kp, ctrl.gains.kv, ctrl.ki)
        assert (model.law.reach_limit, model.law.mobility_min) == (ctrl.reach_limit, ctrl.mobility_min)
        assert model.law.partition.simple == ctrl.simple and not model.law.estimate
        sensor = model.nominal.lift if loop.nominal_kinematics else model.plant.projection
        assert model.sensor is sensor
        arrays = [a for part in model for a in _arrays(part)]
        assert arrays and not any(a.flags.writeable for a in arrays)


def _arrays(value: object) -> list[NDArray[np.generic]]:
    """The arrays of a (nested) NamedTuple."""
    if isinstance(value, np.ndarray):
        return [value]
    if isinstance(value, tuple):
        return [a for v in value for a in _arrays(v)]
    return []


def test_loop_data_buffers_are_distinct(scenario: Callable[[str], Case]) -> None:
    """The loop's data are named arrays of their documented shapes sharing no memory (a write
    to one leaves every other unchanged)."""
    loop = scenario("ur5-flex").loop
    data, n, p = loop.data, loop.n, loop.controller.p
    nn, m = loop.controller.nominal.nq, loop.B.shape[1]
    nv_plant, nv_nom = (np.asarray(q).shape[0] for q in loop.engine.projections)
    shapes = {
        "q_plant": (nv_plant,), "q_nom": (nv_nom,), "path_rows": (3, 3), "x_eval": (2 * n + 1,),
        "u": (m - p,), "c": (p,), "m_prime": (p, p), "f_eval": (2 * n,), "m_nom": (nn, nn),
        "tmp_nom": (nn, nv_nom), "m_plant": (n, n), "tmp_plant": (n, nv_plant), "a_rows": (p, nn), "tau": (m,),
    }  # fmt: skip
    for key, shape in shapes.items():
        assert getattr(data, key).shape == shape, key
    arrays = _arrays(data)
    assert len(arrays) == len(data) - 1 + len(data.law)
    for i, a in enumerate(arrays):
        for b in arrays[i + 1 :]:
            assert not np.shares_memory(a, b)


@numba.njit
def _through_the_loop(loop: kernels.Loop, value: float) -> tuple[float, float, int]:
    """Writes ``value`` into the data's z through the compiled loop; reads back its model."""
    model, data = kernels.borrowed(loop)
    data.z[0] = value
    return model.law.kp, data.m_plant[0, 0], model.plant.n


def test_the_compiled_loop_refers_to_the_models_and_data(scenario: Callable[[str], Case]) -> None:
    """The kernels' one argument (kernels.Loop, a structref) refers to the loop's own model and
    data (no copies): compiled code reading them through kernels.borrowed sees the Python-side
    values, its writes are seen from Python; the loop stays valid after evaluations."""
    case = scenario("fig3a")
    loop = ClosedLoop(case.plant, case.controller, case.controller.path)
    x = near_reference_state(case.controller, 0.5, np.random.default_rng(8))
    loop(0.5, x)
    kp, m00, n = _through_the_loop(loop.compiled_loop, 0.25)
    assert (kp, n) == (case.controller.gains.kp, case.plant.nq)
    assert m00 == loop.data.m_plant[0, 0] != 0.0  # the plant's Cholesky factor of that evaluation
    assert loop.data.z[0] == 0.25


def test_engine_passes_are_the_kernels_arguments() -> None:
    """The engine's outputs (engine.PASSES) are closed_loop's arguments after the loop and x, in
    that order."""
    params = list(inspect.signature(kernels.closed_loop.py_func).parameters)
    assert params[:2] == ["loop", "x"]
    assert params[2 : 2 + len(engine.PASSES)] == list(engine.PASSES)


def test_kernel_caches_are_keyed_on_every_compiled_module_and_load_in_another_process(
    scenario: Callable[[str], Case],
) -> None:
    """numba keys a cache on the function's own file; the library's njit adds the digest of every
    module that holds compiled code (the law, paths, macro law, projections, the plant, the
    kernels), so that editing law.py recompiles the kernels that inline it. A second process
    loads the compiled loop from the disk cache (cache hits, no miss)."""
    names = {p.relative_to(jit.PACKAGE).as_posix() for p in jit.compiled_sources()}
    assert {"control/law.py", "control/paths.py", "control/macro.py", "model/projection.py"} <= names
    assert {"simulation/plant.py", "simulation/kernels.py"} <= names
    for fn in (kernels.closed_loop, kernels.prepare, law.constraint_law, paths_module.path_rows):
        assert fn._cache._cache_file._source_stamp[1] == jit.compiled_sources_digest(), fn
    scenario("fig3a").loop(0.5, near_reference_state(scenario("fig3a").controller, 0.5, np.random.default_rng(0)))
    script = (
        "import numpy as np\n"
        "from micromacro.simulation import kernels\n"
        "from micromacro.simulation.loop import ClosedLoop\n"
        "from micromacro.studies.scenarios import Scenario\n"
        "plant, _, ctrl = Scenario.load('fig3a').build()\n"
        "ClosedLoop(plant, ctrl, ctrl.path)\n"
        "stats = [kernels.prepare.stats, kernels.closed_loop.stats]\n"
        "print(sum(sum(s.cache_hits.values()) for s in stats), sum(sum(s.cache_misses.values()) for s in stats))\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, check=True)
    hits, misses = map(int, run.stdout.split())
    assert hits == 2 and misses == 0, run.stdout + run.stderr


def test_macro_feedforward_equals_the_reference(scenario: Callable[[str], Case]) -> None:
    """The macro law's compiled spline pieces q_r'' + Kp q_r + Kd q_r' equal the same sum of the
    reference's own spline and its derivatives (1e-9 relative), on and between knots and at rest
    outside the grid; its acceleration subtracts Kp theta + Kd theta'."""
    ctrl = scenario("fig4a").controller
    law_u, ref = ctrl.macro_law, ctrl.reference
    kp, kd = np.zeros(ctrl.nominal.n_rigid), np.zeros(ctrl.nominal.n_rigid)
    kp[law_u.macro], kd[law_u.macro] = law_u.gains.kp, law_u.gains.kd
    rng = np.random.default_rng(4)
    for t in (-1.0, 0.0, float(law_u.knots[7]), 0.37, 2.5, ctrl.path.motion_time, 9.0):
        qr, dqr, ddqr = ref(t)
        expected = ddqr + kp * qr + kd * dqr
        assert relative_difference(law_u.feedforward(t), expected) < RHS_RTOL, t
        theta, dtheta = qr + rng.uniform(-0.1, 0.1, qr.size), rng.uniform(-1, 1, qr.size)
        acc = law_u.acceleration(t, theta, dtheta)
        assert relative_difference(acc, expected - kp * theta - kd * dtheta) < RHS_RTOL, t


class CountingEngine:
    """An engine of its own (the Engine protocol): Pinocchio's passes, counted."""

    def __init__(self, inner: engine.PinocchioEngine) -> None:
        self.inner, self.projections, self.calls = inner, inner.projections, 0

    def evaluate(self, *inputs: Array) -> engine.Passes:
        self.calls += 1
        return self.inner.evaluate(*inputs)


def test_a_plugged_in_engine_is_what_the_loop_evaluates(scenario: Callable[[str], Case]) -> None:
    """ClosedLoop(..., engine=e) calls e.evaluate once per evaluation and gives the default
    engine's right-hand side bit for bit (fig4a and the nominal-kinematics measurement)."""
    rng = np.random.default_rng(21)
    for case in (scenario("fig4a"), variant(scenario("fig4b"), measurement="nominal-kinematics")):
        ctrl = case.controller
        counting = CountingEngine(engine.PinocchioEngine(case.plant, ctrl))
        loop = ClosedLoop(case.plant, ctrl, ctrl.path, engine=counting)
        assert loop.engine is counting
        for t in (0.0, 0.3 * ctrl.path.motion_time, ctrl.path.motion_time + 1.0):
            x = near_reference_state(ctrl, t, rng)
            before = counting.calls
            np.testing.assert_array_equal(loop(t, x), case.loop(t, x))
            assert counting.calls == before + 1
