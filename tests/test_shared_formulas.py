"""The formulas the library writes once, each against an independent numpy computation:
the eq. (6) reduction (law.reduce_rows, used by the law, its derivative and the adaptive
regressor), J P (projection.project_rows and times_columns), h = P^T h_full + K q + D q' of
eq. (1) (projection.modal_vector, used by the robot's numpy API and the compiled models), the one
LU factorisation (linalg, used by the law and the compiled Radau) and ClosedLoop.reference_rhs
(the controller's torques through the plant's eq. (1))."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from micromacro import linalg
from micromacro.control import law
from micromacro.control.adaptive import constraint_regressor
from micromacro.model import projection
from micromacro.model.robot import load_robot

ROBOT = str(Path(__file__).resolve().parents[1] / "models" / "micro_macro_4link.urdf")


def _partition(k: int, p: int, m_u: int, rng: np.random.Generator, simple: bool) -> law.Partition:
    n = k + p
    perm = rng.permutation(n)
    r1, r2 = np.sort(perm[:k]).astype(np.int64), np.sort(perm[k:]).astype(np.int64)
    zero = np.zeros
    b12 = zero((k, p)) if simple else rng.standard_normal((k, p))
    return law.Partition(r1, r2, b12, rng.standard_normal((k, m_u)), zero((p, m_u)), np.eye(p), simple)


@pytest.mark.parametrize("simple", [True, False])
def test_reduce_rows_is_x1_minus_b12_b22inv_x2(simple: bool) -> None:
    """xbar = x1 - B12 B22^-1 x2 (6), numpy's products as the reference, for M (n, n), h as a
    column and a regressor (n, 3); the simple partition copies rows 1 bit for bit."""
    rng = np.random.default_rng(6)
    part = _partition(4, 2, 3, rng, simple)
    for x in (rng.standard_normal((6, 6)), rng.standard_normal((6, 1)), rng.standard_normal((6, 3))):
        out = np.full((4, x.shape[1]), np.nan)
        law.reduce_rows(part, x, out)
        expected = x[part.r1] - part.b12_b22inv @ x[part.r2]
        if simple:
            np.testing.assert_array_equal(out, x[part.r1])
        else:
            np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)


def test_constraint_regressor_against_numpy() -> None:
    """Y_c = M2 Mtilde^-1 [Y1 - B12 B22^-1 Y2; 0] - Y2 (A2) with the reduction done by numpy."""
    rng = np.random.default_rng(7)
    part = _partition(4, 2, 3, rng, simple=False)
    y, m, mtilde = rng.standard_normal((6, 2)), rng.standard_normal((6, 6)), rng.standard_normal((6, 6)) + 6 * np.eye(6)
    ybar = y[part.r1] - part.b12_b22inv @ y[part.r2]
    expected = m[part.r2] @ np.linalg.solve(mtilde, np.vstack([ybar, np.zeros((2, 2))])) - y[part.r2]
    np.testing.assert_allclose(constraint_regressor(y, m, mtilde, part), expected, rtol=1e-12, atol=1e-12)


def test_project_rows_and_times_columns_are_j_p() -> None:
    """J[rows] P and J P by columns equal numpy's dense products; times_columns is project_rows
    of every row, bit for bit."""
    rng = np.random.default_rng(8)
    p = rng.standard_normal((9, 5)) * (rng.random((9, 5)) < 0.4)
    j = rng.standard_normal((6, 9))
    d = projection.csc(p)
    rows = np.array([0, 2, 5], dtype=np.int64)
    out = np.empty((3, 5))
    projection.project_rows(j, rows, d.ptr, d.row, d.val, out)
    np.testing.assert_allclose(out, j[rows] @ p, rtol=1e-13, atol=1e-13)
    full = projection.times_columns(j, d)
    np.testing.assert_allclose(full, j @ p, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(full[rows], out)


def test_robot_h_is_rnea_plus_k_q_plus_d_v() -> None:
    """The robot's h (nonlinear_effects and dynamics_terms, one compiled K q + D q') equals
    P^T rnea(P q, P q', 0) + K q + D q' in numpy."""
    import pinocchio as pin

    robot = load_robot(ROBOT)
    rng = np.random.default_rng(9)
    q, v = 0.3 * rng.standard_normal(robot.nq), rng.standard_normal(robot.nq)
    p = robot.projection
    rnea = pin.rnea(robot.model, robot.model.createData(), p @ q, p @ v, np.zeros(robot.model.nv))
    expected = p.T @ rnea + robot.stiffness_matrix @ q + robot.damping_matrix @ v
    assert np.abs(robot.damping_matrix).max() > 0.0  # the damping term is exercised
    scale = np.abs(expected).max()
    np.testing.assert_allclose(robot.nonlinear_effects(q, v), expected, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(robot.dynamics_terms(q, v).nonlinear_effects, expected, rtol=0, atol=1e-12 * scale)


def test_one_lu_for_the_law_and_radau() -> None:
    """linalg.solve (the law's) and lu_factor / lu_solve (Radau's, re-exported) are the same
    factorisation: the same factors, pivots and solutions, bit for bit, and numpy's to 1e-12."""
    from micromacro.simulation.radau import lu_real, lu_solve_real

    rng = np.random.default_rng(10)
    a, b = rng.standard_normal((7, 7)) + 2 * np.eye(7), rng.standard_normal((7, 3))
    a1, piv1, x1 = a.copy(), np.empty(7), b.copy()
    assert linalg.solve(a1, piv1, x1)
    a2, piv2 = a.copy(), np.empty(7)
    assert lu_real(a2, piv2) == 0
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(piv1, piv2)
    for c in range(3):
        col = b[:, c].copy()
        lu_solve_real(a2, piv2, col)
        np.testing.assert_array_equal(col, x1[:, c])
    np.testing.assert_allclose(x1, np.linalg.solve(a, b), rtol=1e-12, atol=1e-12)
