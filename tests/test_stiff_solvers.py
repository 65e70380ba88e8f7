"""The stiff-integrator benchmark's adapters (benchmarks/stiff_solvers.py): each integrates the
first 0.5 s of fig6a's compensated motion and follows scipy's Radau at tight tolerances (an
independent integration of the same loop) to 1e-6 m on the end-effector path."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SPAN = 0.5  # [s]


@pytest.fixture(scope="module")
def bench():
    env = dict(os.environ)
    sys.path.insert(0, str(BENCH))  # kept: stiff_solvers imports cvode_ctypes when it runs
    try:
        import stiff_solvers
    finally:
        os.environ.clear()  # the benchmarks' single_thread sets BLAS variables: not for the other tests
        os.environ.update(env)
    return stiff_solvers


@pytest.fixture(scope="module")
def case(bench):
    from micromacro.simulation.integrate import initial_state
    from micromacro.studies.scenarios import Scenario

    plant, _, controller = Scenario.load("fig6a").build()
    ctrl = controller.with_G(bench.compensation_terms(plant, controller))
    return bench.Case("fig6a", plant, ctrl, initial_state(plant, ctrl), SPAN, "fig6a G2")


@pytest.fixture(scope="module")
def reference(bench, case):
    import scipy.integrate

    run = bench.integrate(bench.Option("reference", "scipy", scipy.integrate.Radau), case, 1e-10, (1e-12, 1e-9))
    return bench.end_effector(case.plant, run.y)


def _check(bench, case, reference, option):
    run = bench.integrate(option, case)
    assert run.t[-1] == pytest.approx(SPAN)
    assert run.y.shape == (round(SPAN / bench.OUTPUT_DT) + 1, 2 * case.plant.nq)
    np.testing.assert_array_equal(run.y[0], case.x0)
    err = np.linalg.norm(bench.end_effector(case.plant, run.y) - reference, axis=1).max()
    assert err < 1e-6, f"{option.name}: end-effector {err:.2e} m from the reference"
    assert run.rhs_calls > 0 and run.steps > 0 and run.jacobians > 0
    assert run.evaluations >= run.rhs_calls  # every call of the integrator is one loop evaluation
    if option.own_jacobian:  # CVODE's difference quotients go through the counted right-hand side
        assert run.evaluations == run.rhs_calls
    elif option.structured:  # none where the integrator has just evaluated, one elsewhere
        assert run.rhs_calls <= run.evaluations <= run.rhs_calls + run.jacobians
    else:  # loop.jacobian: one evaluation per state and one at x
        assert run.evaluations == run.rhs_calls + run.jacobians * (2 * case.plant.nq + 1)
    return run


@pytest.mark.parametrize(
    "name",
    [
        "scipy Radau",
        "scipy BDF",
        "scipy LSODA",
        "CompiledRadau",
        "scipy BDF, structured",
        "scipy LSODA, structured",
        "CompiledRadau, structured (the default)",
    ],
)
def test_scipy_adapters_follow_the_reference(bench, case, reference, name):
    options = {o.name: o for o in bench.options()}
    if name not in options:
        pytest.skip(f"{name} is not importable (micromacro.simulation.radau not merged)")
    _check(bench, case, reference, options[name])


def test_cvode_adapters_follow_the_reference(bench, case, reference):
    pytest.importorskip("sksundae")
    cvode = [o for o in bench.options() if o.kind == "cvode"]
    assert {o.max_order for o in cvode} == {2, 5} and {o.own_jacobian for o in cvode} == {True, False}
    assert any(o.stability_limit_detection for o in cvode)
    for option in cvode:
        run = _check(bench, case, reference, option)
        if option.stability_limit_detection:  # CVODE's own counters (ctypes) against the wrapper's
            counts = run.notes["cvode_counters"]
            assert counts["rhs_evaluations"] + counts["dq_jacobian_evaluations"] == run.rhs_calls
            assert counts["jacobians"] == run.jacobians
        else:
            assert run.notes["steps_pass_same_rhs_count"], f"{option.name}: the step-counting pass took other steps"


def test_cvode_ctypes_solves_a_stiff_linear_system_to_its_closed_form(bench):
    """x' = A x, A non-symmetric and stiff (eigenvalues -1e3 and -0.5 +- 6i), against expm(A t) x0;
    with A as the Jacobian (its column-major layout) CVODE takes about the steps of its own
    difference quotients (a transposed Jacobian would stall its Newton iterations)."""
    pytest.importorskip("sksundae")
    import cvode_ctypes
    from scipy.linalg import expm

    a = np.array([[-0.5, 6.0, 0.0], [-6.0, -0.5, 300.0], [0.0, 0.0, -1000.0]])
    x0 = np.array([1.0, 0.0, 1.0])
    t = np.linspace(0.0, 2.0, 21)
    exact = np.array([expm(a * ti) @ x0 for ti in t])
    steps = {}
    for name, jac in (("jac", lambda _t, _x: a), ("dq", None)):
        y, counts = cvode_ctypes.solve(
            lambda _t, x: a @ x, jac, t, x0, rtol=1e-8, atol=np.full(3, 1e-10), first_step=1e-6
        )
        np.testing.assert_allclose(y, exact, atol=1e-6)
        steps[name] = counts["steps"]
        assert counts["jacobians"] > 0 and counts["stability_order_reductions"] >= 0
    assert steps["jac"] <= 1.2 * steps["dq"]


def test_cvode_ctypes_raises_the_right_hand_sides_error(bench):
    pytest.importorskip("sksundae")
    import cvode_ctypes

    def rhs(t, x):
        if t > 0.1:
            raise ValueError("the right-hand side's own error")
        return -x

    with pytest.raises(ValueError, match="own error"):
        cvode_ctypes.solve(rhs, None, np.linspace(0, 1, 5), np.ones(2), rtol=1e-6, atol=np.full(2, 1e-9))


def test_cvode_absent_is_an_error_row_not_a_crash(bench, case, monkeypatch):
    """Without scikit-sundae the CVODE rows carry an "error" entry; the scipy rows still run."""
    monkeypatch.setattr(bench, "CVODE", None)
    monkeypatch.setattr(bench, "SUNDAE_ERROR", "scikit-sundae not installed (test)")
    short = bench.Case(case.name, case.plant, case.controller, case.x0, 0.05, case.description)
    opts = [o for o in bench.options() if o.name in ("scipy Radau", "CVODE BDF5, loop.jacobian")]
    out = bench.compare_case(short, opts, rounds=1)
    assert out["options"]["CVODE BDF5, loop.jacobian"] == {"error": "scikit-sundae not installed (test)"}
    assert out["options"]["scipy Radau"]["ee_error_m"] < 1e-6
