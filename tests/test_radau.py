"""CompiledRadau against scipy's Radau (the same algorithm: the same steps, counts and solutions
to rounding) and against closed forms, on independent stiff problems and on the closed loop;
its LU kernels against numpy / scipy; its failures and bad-input errors as scipy's."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse
from scipy.integrate import Radau, solve_ivp
from scipy.integrate._ivp.radau import predict_factor as scipy_predict_factor
from scipy.linalg import lu_factor

from micromacro.exceptions import ParameterError
from micromacro.simulation.radau import (
    CompiledRadau,
    lu_complex,
    lu_real,
    lu_solve_complex,
    lu_solve_real,
    predict_factor,
)

METHODS = {"scipy": "Radau", "compiled": CompiledRadau}


# ----------------------------------------------------------------------------- test problems
def robertson(t, y):
    """Robertson's chemical kinetics (Hairer & Wanner II, Sec. IV.1): y1 + y2 + y3 = 1 exactly."""
    y1, y2, y3 = y
    return np.array([-0.04 * y1 + 1e4 * y2 * y3, 0.04 * y1 - 1e4 * y2 * y3 - 3e7 * y2**2, 3e7 * y2**2])


def robertson_jac(t, y):
    _, y2, y3 = y
    return np.array([[-0.04, 1e4 * y3, 1e4 * y2], [0.04, -1e4 * y3 - 6e7 * y2, -1e4 * y2], [0.0, 6e7 * y2, 0.0]])


MU = 1000.0  # van der Pol's stiffness


def van_der_pol(t, y):
    return np.array([y[1], MU * (1 - y[0] ** 2) * y[1] - y[0]])


def van_der_pol_jac(t, y):
    return np.array([[0.0, 1.0], [-2 * MU * y[0] * y[1] - 1.0, MU * (1 - y[0] ** 2)]])


def linear_system(n: int = 8, seed: int = 3):
    """y' = A y, A = Q diag(lam) Q^T with eigenvalues from -1 to -1e4 1/s: y(t) = Q exp(lam t) Q^T y0."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = -np.logspace(0, 4, n)
    A = Q @ np.diag(lam) @ Q.T
    y0 = rng.standard_normal(n)

    def exact(t):
        t = np.atleast_1d(t)
        return Q @ (np.exp(np.outer(lam, t)) * (Q.T @ y0)[:, None])

    return A, y0, exact


def _both(fun, span, y0, **kw):
    return {name: solve_ivp(fun, span, y0, method=m, **kw) for name, m in METHODS.items()}


def _scaled_difference(a, b):
    """max |a - b| per component over the output times, relative to the component's largest |a|."""
    return np.abs(a - b).max(axis=1) / np.abs(a).max(axis=1)


def _same_counts(a, b):
    """The same evaluation, Jacobian and LU counts (equal on this machine), or within a few: a
    rounding difference can flip one step-size decision (another BLAS rounds scipy's differently)."""
    for x, y in ((a.nfev, b.nfev), (a.njev, b.njev), (a.nlu, b.nlu)):
        assert abs(x - y) <= max(2, 0.01 * x), (a.nfev, a.njev, a.nlu, b.nfev, b.njev, b.nlu)


# ----------------------------------------------------------------------------- same results as scipy
@pytest.mark.parametrize("jac", ["analytic", "finite differences"])
def test_robertson_as_scipy_and_conserving_mass(jac):
    t_eval = np.concatenate([[0.0], np.logspace(-6, 5, 120)])
    runs = _both(
        robertson,
        (0.0, 1e5),
        [1.0, 0.0, 0.0],
        jac=robertson_jac if jac == "analytic" else None,
        rtol=1e-6,
        atol=1e-10,
        t_eval=t_eval,
    )
    a, b = runs["scipy"], runs["compiled"]
    assert a.status == b.status == 0
    _same_counts(a, b)
    assert np.all(_scaled_difference(a.y, b.y) < 1e-9)
    # Radau keeps linear invariants exactly (to rounding): y1 + y2 + y3 = 1
    assert np.abs(b.y.sum(axis=0) - 1.0).max() < 1e-12


def test_van_der_pol_as_scipy():
    """mu = 1000 over [0, 1500]: the slow phase, the fast jump near t = 807 and the next slow phase."""
    runs = _both(
        van_der_pol,
        (0.0, 1500.0),
        [2.0, 0.0],
        jac=van_der_pol_jac,
        rtol=1e-6,
        atol=1e-8,
        t_eval=np.linspace(0, 1500, 1501),
    )
    a, b = runs["scipy"], runs["compiled"]
    assert a.status == b.status == 0
    _same_counts(a, b)
    assert np.all(_scaled_difference(a.y, b.y) < 1e-9)
    assert np.abs(b.y[0]).max() > 1.9 and np.abs(b.y[0, -1]) > 1.0  # it went through a jump: y0 near -2 after


@pytest.mark.parametrize("jac", ["callable", "constant", "finite differences"])
def test_linear_stiff_system_as_scipy_and_as_its_closed_form(jac):
    A, y0, exact = linear_system()
    t_eval = np.linspace(0.0, 5.0, 101)
    jac_arg = {"callable": lambda t, y: A, "constant": A, "finite differences": None}[jac]
    runs = _both(lambda t, y: A @ y, (0.0, 5.0), y0, jac=jac_arg, rtol=1e-8, atol=1e-12, t_eval=t_eval)
    a, b = runs["scipy"], runs["compiled"]
    assert (a.nfev, a.njev, a.nlu) == (b.nfev, b.njev, b.nlu)
    scale = np.abs(y0).max()
    assert np.abs(a.y - b.y).max() < 1e-9 * scale
    ref = exact(t_eval)
    # both within a few times the requested tolerance of the closed form
    for r in (a, b):
        assert np.abs(r.y - ref).max() < 1e-6 * scale


@pytest.mark.parametrize("variant", ["backward in time", "max_step", "vectorized finite differences"])
def test_linear_stiff_system_variants_as_scipy(variant):
    """Backward integration (t_bound < t0, of y' = -A y, which then decays), a max_step that
    binds, and a vectorized right-hand side under finite differences."""
    A, y0, exact = linear_system(n=6, seed=5)
    kw: dict = {"rtol": 1e-8, "atol": 1e-12}
    fun, span = (lambda t, y: A @ y), (0.0, 2.0)
    if variant == "backward in time":
        fun, span, kw["jac"] = (lambda t, y: -A @ y), (2.0, 0.0), -A
    elif variant == "max_step":
        kw.update(jac=A, max_step=0.05)
    else:
        kw.update(jac=None, vectorized=True)
    t_eval = np.linspace(span[0], span[1], 41)
    runs = _both(fun, span, y0, t_eval=t_eval, **kw)
    a, b = runs["scipy"], runs["compiled"]
    assert a.status == b.status == 0
    assert (a.nfev, a.njev, a.nlu) == (b.nfev, b.njev, b.nlu)
    scale = np.abs(y0).max()
    assert np.abs(a.y - b.y).max() < 1e-9 * scale
    ref = exact(np.abs(t_eval - span[0]))  # backward: y(t) = exp(-A (t - 2)) y0 = exp(A |t - 2|) y0
    assert np.abs(b.y - ref).max() < 1e-6 * scale
    if variant == "max_step":
        assert a.nfev > 40 * 4  # at least 2 / 0.05 steps


def test_step_by_step_as_scipy():
    """The solver objects stepped by hand (as the sampled-data loop steps them): the same counts
    after every step; the same t, step size and next step size h_abs to rounding (amplified in
    the step-size controller: the error estimate is the difference of nearly equal values); the
    same solution (each step's dense output at scipy's step end) and dense output."""
    kw = {"rtol": 1e-6, "atol": 1e-10, "jac": robertson_jac, "first_step": 1e-6}
    a = Radau(robertson, 0.0, [1.0, 0.0, 0.0], 1e3, **kw)
    b = CompiledRadau(robertson, 0.0, [1.0, 0.0, 0.0], 1e3, **kw)
    steps = 0
    while a.status == "running":
        a.step()
        b.step()
        steps += 1
        assert b.status == a.status
        assert (b.nfev, b.njev, b.nlu) == (a.nfev, a.njev, a.nlu)
        # (measured: 4e-6 at most; scipy's own h_abs moves by 15 % when y0 moves by one ulp)
        assert b.t == pytest.approx(a.t, rel=1e-4)
        assert b.step_size == pytest.approx(a.step_size, rel=1e-4)
        assert b.h_abs == pytest.approx(a.h_abs, rel=1e-4)
        db = b.dense_output()
        np.testing.assert_allclose(db(a.t), a.y, rtol=1e-9, atol=1e-12)  # y's scale: 1
        if steps % 7 == 0:
            da = a.dense_output()
            ts = np.linspace(max(a.t_old, b.t_old), min(a.t, b.t), 5)
            np.testing.assert_allclose(db(ts), da(ts), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(db(ts[2]), da(ts[2]), rtol=1e-9, atol=1e-12)
            assert db(ts[2]).shape == (3,)  # a scalar time: (n,)
    assert steps > 50 and b.status == "finished" and b.t == a.t == 1e3


def test_dense_output_as_scipy():
    runs = _both(van_der_pol, (0.0, 900.0), [2.0, 0.0], jac=van_der_pol_jac, rtol=1e-6, atol=1e-8, dense_output=True)
    a, b = runs["scipy"], runs["compiled"]
    ts = np.sort(np.random.default_rng(1).uniform(0, 900, 400))
    assert np.all(_scaled_difference(a.sol(ts), b.sol(ts)) < 1e-9)
    np.testing.assert_allclose(b.sol(450.0), a.sol(450.0), rtol=1e-9, atol=1e-12)
    # the dense output interpolates the steps' own values
    np.testing.assert_allclose(b.sol(b.t), b.y, rtol=1e-12, atol=1e-15)


def test_closed_loop_as_scipy():
    """fig6a's loop from its rest state over [0, 3] s, as ``simulate`` integrates it."""
    from micromacro.simulation.integrate import initial_state
    from micromacro.simulation.loop import ClosedLoop
    from micromacro.studies.scenarios import Scenario

    plant, _, ctrl = Scenario.load("fig6a").build()
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    x0 = initial_state(plant, ctrl)
    n = plant.nq
    atol = np.concatenate([np.full(n, 1e-9), np.full(n, 1e-7)])
    t_eval = np.linspace(0.0, 3.0, 301)
    runs = _both(loop, (0.0, 3.0), x0, jac=loop.jacobian, rtol=1e-6, atol=atol, t_eval=t_eval, first_step=1e-4)
    a, b = runs["scipy"], runs["compiled"]
    assert a.status == b.status == 0
    assert abs(b.nfev - a.nfev) <= 0.03 * a.nfev
    assert abs(b.njev - a.njev) <= 0.03 * a.njev + 1
    assert np.abs(a.y - b.y).max() < 1e-9  # [m, rad; m/s, rad/s]
    assert np.abs(b.y[:n] - x0[:n, None]).max() > 1e-3  # the arm moved along the path


# ----------------------------------------------------------------------------- failures as scipy's
def test_nan_stages_handled_as_scipy():
    """A right-hand side that is nan at one of a step's stage times (a point where it is
    undefined): that step's Newton iteration fails, the step is halved and the integration goes
    on, with the same steps as scipy's."""

    def clean(t, y):
        return np.array([y[1], -100.0 * y[0] - 20.0 * y[1]])

    times = []
    ref = solve_ivp(
        lambda t, y: times.append(t) or clean(t, y), (0.0, 1.0), [1.0, 0.0], method="Radau", rtol=1e-6, atol=1e-9
    )
    bad = times[len(times) // 3]  # a stage time of a step in the middle of the run
    calls = {"nan": 0}

    def fun(t, y):
        if abs(t - bad) < 1e-7:  # [s] (the two solvers' stage times agree to rounding, ~1e-10 s here)
            calls["nan"] += 1
            return np.full(2, np.nan)
        return clean(t, y)

    runs = _both(fun, (0.0, 1.0), [1.0, 0.0], rtol=1e-6, atol=1e-9, t_eval=np.linspace(0.0, 1.0, 101))
    a, b = runs["scipy"], runs["compiled"]
    assert calls["nan"] >= 2  # once in each run at least
    assert a.status == b.status == 0
    _same_counts(a, b)
    assert b.nlu > ref.nlu  # the failed attempt: a halved step, new LU factorisations
    assert np.all(_scaled_difference(a.y, b.y) < 1e-9)


def test_raising_right_hand_side_propagates_as_scipy():
    class Stop(Exception):
        pass

    def fun(t, y):
        if t > 0.5:
            raise Stop(f"t = {t}")
        return -y

    for m in METHODS.values():
        with pytest.raises(Stop):
            solve_ivp(fun, (0.0, 1.0), [1.0], method=m)


def test_non_finite_jacobian_raises_as_scipy():
    calls = {"n": 0}

    def jac(t, y):
        calls["n"] += 1
        return np.array([[np.nan if calls["n"] > 1 else -1.0]])

    messages = []
    for m in METHODS.values():
        calls["n"] = 0
        with pytest.raises(ValueError) as err:
            solve_ivp(lambda t, y: -(y**3) - 1e3 * y, (0.0, 10.0), [1.0], method=m, jac=jac)
        messages.append(str(err.value))
    assert messages[0] == messages[1] == "array must not contain infs or NaNs"


def test_too_small_step_fails_as_scipy():
    """A right-hand side that is nan beyond t = 0.5 s: both solvers give up with scipy's message."""

    def fun(t, y):
        return -y if t <= 0.5 else np.full(1, np.nan)

    runs = _both(fun, (0.0, 1.0), [1.0])
    a, b = runs["scipy"], runs["compiled"]
    assert a.status == b.status == -1
    assert a.message == b.message
    assert a.t[-1] == pytest.approx(b.t[-1], rel=1e-12)


# ----------------------------------------------------------------------------- bad input as scipy's
BAD = {
    "y0 not 1-D": ({"y0": [[1.0, 2.0]]}, ValueError),
    "complex y0": ({"y0": [1.0 + 1j, 0.0]}, ValueError),
    "y0 not finite": ({"y0": [np.inf, 0.0]}, ValueError),
    "atol's shape": ({"atol": [1e-6, 1e-6, 1e-6]}, ValueError),
    "negative atol": ({"atol": -1e-6}, ValueError),
    "first_step not > 0": ({"first_step": 0.0}, ValueError),
    "first_step beyond the span": ({"first_step": 5.0}, ValueError),
    "max_step not > 0": ({"max_step": -1.0}, ValueError),
    "jac's shape (array)": ({"jac": np.eye(3)}, ValueError),
    "jac's shape (callable)": ({"jac": lambda t, y: np.eye(3)}, ValueError),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_raises_as_scipy(case):
    changes, error = BAD[case]
    args = {"fun": lambda t, y: -y, "t0": 0.0, "y0": [1.0, 2.0], "t_bound": 1.0} | changes
    messages = []
    for cls in (Radau, CompiledRadau):
        with pytest.raises(error) as err:
            cls(**args)
        messages.append(str(err.value))
    assert messages[0] == messages[1]


def test_small_rtol_and_extraneous_arguments_warn_as_scipy():
    for cls in (Radau, CompiledRadau):
        with pytest.warns(UserWarning, match="rtol"):
            cls(lambda t, y: -y, 0.0, [1.0], 1.0, rtol=1e-20)
        with pytest.warns(UserWarning, match="no effect"):
            cls(lambda t, y: -y, 0.0, [1.0], 1.0, bogus=1)


@pytest.mark.parametrize("what", ["jac", "jac_sparsity", "jac returning"])
def test_sparse_jacobians_are_refused(what):
    sparse = scipy.sparse.csc_matrix(-np.eye(2))
    kw = {"jac": sparse} if what == "jac" else {"jac_sparsity": sparse} if what == "jac_sparsity" else {}
    if what == "jac returning":
        kw = {"jac": lambda t, y: sparse}
    with pytest.raises(ParameterError, match=r"sparse .*scipy's Radau"):
        CompiledRadau(lambda t, y: -y, 0.0, [1.0, 2.0], 1.0, **kw)


def test_empty_state_and_zero_span_as_scipy():
    for cls in (Radau, CompiledRadau):
        s = cls(lambda t, y: -y, 0.0, np.zeros(0), 1.0, first_step=0.5)
        s.step()
        assert s.status == "finished" and s.t == 1.0
    a, b = (solve_ivp(lambda t, y: -y, (0.0, 0.0), [1.0], method=m) for m in METHODS.values())
    assert a.status == b.status == 0
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)


# ----------------------------------------------------------------------------- the compiled pieces
@pytest.mark.parametrize("n", [1, 2, 5, 12, 30])
def test_lu_kernels_solve_as_numpy_and_pivot_as_lapack(n):
    rng = np.random.default_rng(n)
    a = rng.standard_normal((n, n))
    a[0, 0] = 1e-12  # pivoting needed
    b = rng.standard_normal(n)
    lu, piv = a.copy(), np.zeros(n)
    assert lu_real(lu, piv) == 0
    np.testing.assert_array_equal(piv.astype(int), lu_factor(a)[1])
    x = b.copy()
    lu_solve_real(lu, piv, x)
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)

    ac = a + 1j * rng.standard_normal((n, n))
    bc = b + 1j * rng.standard_normal(n)
    luc, pivc = ac.copy(), np.zeros(n)
    assert lu_complex(luc, pivc) == 0
    np.testing.assert_array_equal(pivc.astype(int), lu_factor(ac)[1])
    xc = bc.copy()
    lu_solve_complex(luc, pivc, xc)
    np.testing.assert_allclose(xc, np.linalg.solve(ac, bc), rtol=1e-9, atol=1e-12)


def test_lu_kernel_reports_a_zero_pivot_as_lapack():
    a = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [1.0, 0.0, 1.0]])  # rank 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, _ = lu_factor(a)
    lu, piv = a.copy(), np.zeros(3)
    assert lu_real(lu, piv) == 3  # LAPACK's info: U[2, 2] is exactly zero


@pytest.mark.parametrize(
    "args",
    [
        (0.1, None, 0.5, None),
        (0.1, 0.05, 0.5, 0.8),
        (0.1, 0.05, 0.0, 0.8),
        (0.2, 0.1, 3.0, 0.1),
        (1e-3, 2e-3, 1e-8, 2.0),
    ],
)
def test_step_controller_as_scipys(args):
    with np.errstate(divide="ignore"):  # scipy's norms are numpy floats: 0 ** -0.25 = inf
        expected = float(scipy_predict_factor(*(None if a is None else np.float64(a) for a in args)))
    assert predict_factor(*args) == expected


# ----------------------------------------------------------------------------- CompiledRadau.integrate
def _integrate(fun, span, y0, t_eval, **kw):
    return CompiledRadau(fun, span[0], y0, span[1], **kw).integrate(t_eval)


def _same_result(a, b):
    """``a`` (solve_ivp with t_eval) and ``b`` (integrate) bit for bit: the same steps and the same
    collocation polynomial at the same times."""
    assert (b.status, b.message, b.success) == (a.status, a.message, a.success)
    assert (b.nfev, b.njev, b.nlu) == (a.nfev, a.njev, a.nlu)
    assert np.array_equal(b.t, a.t) and np.array_equal(b.y, a.y)
    assert b.sol is None and b.t_events is None and b.y_events is None


@pytest.mark.parametrize("problem", ["robertson", "van der pol", "linear, finite differences", "linear, inner times"])
def test_integrate_as_solve_ivp_to_the_bit(problem):
    if problem == "robertson":
        fun, span, y0, kw = robertson, (0.0, 1e3), [1.0, 0.0, 0.0], {"jac": robertson_jac, "atol": 1e-10}
        t_eval = np.linspace(0.0, 1e3, 57)
    elif problem == "van der pol":
        fun, span, y0, kw = van_der_pol, (0.0, 900.0), [2.0, 0.0], {"jac": van_der_pol_jac, "atol": 1e-8}
        t_eval = np.linspace(0.0, 900.0, 901)
    else:
        A, y0, _ = linear_system()
        fun, span, kw = (lambda t, y: A @ y), (0.0, 2.0), {"atol": 1e-9}
        # output times off the span's ends (and one at a step's end: the span's end)
        t_eval = np.linspace(0.0, 2.0, 41) if problem.endswith("differences") else np.array([0.013, 0.5, 1.99, 2.0])
    a = solve_ivp(fun, span, y0, method=CompiledRadau, t_eval=t_eval, rtol=1e-6, **kw)
    b = _integrate(fun, span, y0, t_eval, rtol=1e-6, **kw)
    _same_result(a, b)
    assert a.status == 0 and b.t.shape == (len(t_eval),) and b.y.shape == (len(y0), len(t_eval))


def test_integrate_closed_loop_as_solve_ivp_to_the_bit():
    """fig6a's loop from its rest state over [0, 1] s as ``simulate`` integrates it (the structured
    Jacobian), and the rest state held: the states at the output times bit for bit."""
    from micromacro.simulation.integrate import initial_state
    from micromacro.simulation.loop import ClosedLoop
    from micromacro.studies.scenarios import Scenario

    plant, _, ctrl = Scenario.load("fig6a").build()
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    x0 = initial_state(plant, ctrl)
    n = plant.nq
    kw = {
        "rtol": 1e-6,
        "atol": np.concatenate([np.full(n, 1e-9), np.full(n, 1e-7)]),
        "first_step": 1e-4,
        "jac": loop.structured_jacobian,
    }
    t_eval = np.linspace(0.0, 1.0, 101)
    a = solve_ivp(loop, (0.0, 1.0), x0, method=CompiledRadau, t_eval=t_eval, **kw)
    b = _integrate(loop, (0.0, 1.0), x0, t_eval, **kw)
    _same_result(a, b)
    assert a.status == 0 and np.abs(b.y[:n, -1] - x0[:n]).max() > 1e-4  # the arm moved


def test_integrate_failure_as_solve_ivp():
    """The too-small-step failure: the same status, message and outputs up to the failure."""

    def fun(t, y):
        return -y if t <= 0.5 else np.full(1, np.nan)

    t_eval = np.linspace(0.0, 1.0, 11)
    a = solve_ivp(fun, (0.0, 1.0), [1.0], method=CompiledRadau, t_eval=t_eval)
    b = _integrate(fun, (0.0, 1.0), [1.0], t_eval)
    assert a.status == -1
    _same_result(a, b)
    assert 0 < b.t.size < t_eval.size  # stopped between 0.5 and 1


def test_integrate_corner_cases_as_solve_ivp():
    """No output times; a zero span (the state at t0: solve_ivp's backward-span bookkeeping for
    t0 == t_bound drops that output time); an empty state."""
    a = solve_ivp(lambda t, y: -y, (0.0, 1.0), [1.0], method=CompiledRadau, t_eval=[])
    b = _integrate(lambda t, y: -y, (0.0, 1.0), [1.0], [])
    assert b.status == a.status == 0 and b.t.size == 0 and b.y.shape == (1, 0) and b.nfev == a.nfev
    b = _integrate(lambda t, y: -y, (1.0, 1.0), [1.0, 2.0], [1.0])
    assert b.status == 0 and np.array_equal(b.t, [1.0]) and np.array_equal(b.y, [[1.0], [2.0]])
    a = solve_ivp(lambda t, y: y, (0.0, 1.0), np.empty(0), method=CompiledRadau, t_eval=[0.0, 0.5, 1.0])
    _same_result(a, _integrate(lambda t, y: y, (0.0, 1.0), np.empty(0), [0.0, 0.5, 1.0]))


@pytest.mark.parametrize(
    ("span", "t_eval", "match"),
    [
        ((0.0, 1.0), [[0.0, 1.0]], "1-D"),
        ((0.0, 1.0), [0.0, np.nan], "finite"),
        ((0.0, 1.0), [0.0, 1.5], r"within \[0.0, 1.0\]"),
        ((0.0, 1.0), [-0.1, 0.5], "within"),
        ((0.0, 1.0), [0.5, 0.5], "strictly increasing"),
        ((1.0, 0.0), [0.5], "forward only"),
    ],
)
def test_integrate_bad_output_times_raise(span, t_eval, match):
    solver = CompiledRadau(lambda t, y: -y, span[0], [1.0], span[1])
    with pytest.raises(ParameterError, match=match):
        solver.integrate(t_eval)


# ----------------------------------------------------------------------------- the calls to fun
@pytest.mark.parametrize("vectorized", [False, True])
def test_nfev_counts_every_call_and_fun_may_keep_its_arguments(vectorized):
    """The solver calls fun itself (not through OdeSolver's wrappers): with an analytic Jacobian
    nfev is exactly the number of calls fun saw; the states fun got are never changed afterwards
    (fun may keep them); the counts and results as scipy's Radau's."""
    calls = []

    def fun(t, y):
        calls.append((y, y.copy()))
        return robertson(t, y) if not vectorized else np.stack([robertson(t, c) for c in y.T], axis=1)

    kw = {"rtol": 1e-6, "atol": 1e-10, "jac": robertson_jac, "vectorized": vectorized}
    kw["t_eval"] = np.linspace(0.0, 100.0, 11)
    b = solve_ivp(fun, (0.0, 100.0), [1.0, 0.0, 0.0], method=CompiledRadau, **kw)
    assert b.status == 0 and b.nfev == len(calls) > 100
    assert all(np.array_equal(kept, copy) for kept, copy in calls)
    a = solve_ivp(fun, (0.0, 100.0), [1.0, 0.0, 0.0], method="Radau", **kw)
    _same_counts(a, b)
    assert np.all(_scaled_difference(a.y, b.y) < 1e-9)
