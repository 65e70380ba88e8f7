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
    sys.path.insert(0, str(BENCH))
    try:
        import stiff_solvers
    finally:
        sys.path.remove(str(BENCH))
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
    else:  # loop.jacobian: one evaluation per state and one at x
        assert run.evaluations == run.rhs_calls + run.jacobians * (2 * case.plant.nq + 1)
    return run


@pytest.mark.parametrize("name", ["scipy Radau", "scipy BDF", "scipy LSODA", "CompiledRadau"])
def test_scipy_adapters_follow_the_reference(bench, case, reference, name):
    options = {o.name: o for o in bench.options()}
    if name not in options:
        pytest.skip(f"{name} is not importable (micromacro.simulation.radau not merged)")
    _check(bench, case, reference, options[name])


def test_cvode_adapters_follow_the_reference(bench, case, reference):
    pytest.importorskip("sksundae")
    cvode = [o for o in bench.options() if o.kind == "cvode"]
    assert {o.max_order for o in cvode} == {2, 5} and {o.own_jacobian for o in cvode} == {True, False}
    for option in cvode:
        run = _check(bench, case, reference, option)
        assert run.notes["steps_pass_same_rhs_count"], f"{option.name}: the step-counting pass took other steps"


def test_cvode_absent_is_an_error_row_not_a_crash(bench, case, monkeypatch):
    """Without scikit-sundae the CVODE rows carry an "error" entry; the scipy rows still run."""
    monkeypatch.setattr(bench, "CVODE", None)
    monkeypatch.setattr(bench, "SUNDAE_ERROR", "scikit-sundae not installed (test)")
    short = bench.Case(case.name, case.plant, case.controller, case.x0, 0.05, case.description)
    opts = [o for o in bench.options() if o.name in ("scipy Radau", "CVODE BDF5, loop.jacobian")]
    out = bench.compare_case(short, opts, rounds=1)
    assert out["options"]["CVODE BDF5, loop.jacobian"] == {"error": "scikit-sundae not installed (test)"}
    assert out["options"]["scipy Radau"]["ee_error_m"] < 1e-6
