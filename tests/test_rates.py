"""The rate study's linear analysis (studies/rates.py): the loop at rest split into plant and law,
its ZOH discretisation with delay, and the stability limit against simulated sampled runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from scipy.integrate import solve_ivp

from micromacro.control.controller import ConstraintController
from micromacro.exceptions import Diverged, ParameterError
from micromacro.simulation.integrate import simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies import rates
from micromacro.studies.scenarios import Scenario


def _build(values: dict[str, float]) -> tuple[object, ConstraintController]:
    sc = Scenario.load("fig3a")
    plant, _, ctrl = (sc.with_values(values) if values else sc).build()
    return plant, ctrl


@pytest.fixture(scope="module")
def heavy() -> tuple[object, ConstraintController, rates.Linearised]:
    """fig3a with 5 kg m^2 rotor inertia on every rigid joint (fastest pole about -310 1/s)."""
    plant, ctrl = _build({"armature": 5.0})
    return plant, ctrl, rates.linearise(plant, ctrl)


def test_plant_and_law_make_the_closed_loop_jacobian(heavy) -> None:  # type: ignore[no-untyped-def]
    """A + B K (plant Jacobian at fixed torque, torque input, law gain) is the closed loop's own
    Jacobian at rest (ClosedLoop.central_jacobian, an evaluation of the whole loop)."""
    plant, ctrl, lin = heavy
    full = ClosedLoop(plant, ctrl, ctrl.path).central_jacobian(0.0, lin.x0)
    np.testing.assert_allclose(lin.closed, full, rtol=0, atol=1e-6 * np.abs(full).max())


def test_zoh_transition_is_scipys(heavy) -> None:  # type: ignore[no-untyped-def]
    """Without delay the transition is Phi + Gamma K with scipy.signal's own ZOH discretisation."""
    _, _, lin = heavy
    rate = 400.0
    nx, m = lin.B.shape
    phi, gamma, *_ = scipy.signal.cont2discrete((lin.A, lin.B, np.eye(nx), np.zeros((nx, m))), 1.0 / rate, "zoh")
    np.testing.assert_allclose(rates.transition(lin, rate), phi + gamma @ lin.K, rtol=0, atol=1e-9)


def test_fractional_delay_transition_matches_direct_integration(heavy) -> None:  # type: ignore[no-untyped-def]
    """One period of the linear sampled loop with delay 1.4 T, integrated directly (solve_ivp of
    x' = A x + B u in two pieces: u_{k-2} until t_k + 0.4 T, then u_{k-1}) from a random state and
    history, equals the transition matrix's step."""
    _, _, lin = heavy
    rate, frac = 400.0, 0.4
    period = 1.0 / rate
    t = rates.transition(lin, rate, (1 + frac) * period)
    nx, m = lin.B.shape
    assert t.shape == (nx + 2 * m, nx + 2 * m)  # x, u_{k-1}, u_{k-2}
    rng = np.random.default_rng(0)
    x, u1, u2 = 1e-3 * rng.standard_normal(nx), rng.standard_normal(m), rng.standard_normal(m)

    def piece(x0: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        s = solve_ivp(lambda _t, y: lin.A @ y + lin.B @ u, (0.0, h), x0, method="Radau", rtol=1e-12, atol=1e-15)
        return s.y[:, -1]

    x_next = piece(piece(x, u2, frac * period), u1, (1 - frac) * period)
    z = t @ np.concatenate([x, u1, u2])
    np.testing.assert_allclose(z[:nx], x_next, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(z[nx : nx + m], lin.K @ x, rtol=1e-12)  # the new u_k
    np.testing.assert_allclose(z[nx + m :], u1, rtol=0)  # shifted history


def test_fast_sampling_recovers_the_continuous_poles(heavy) -> None:  # type: ignore[no-untyped-def]
    """At 1 MHz the transition's eigenvalues are exp(lambda T) of the continuous poles."""
    _, _, lin = heavy
    rate = 1e6
    z = np.linalg.eigvals(rates.transition(lin, rate))
    lam = np.log(z.astype(complex)) * rate
    cont = np.linalg.eigvals(lin.closed)
    for p in cont:
        assert np.abs(lam - p).min() < 1e-3 * max(1.0, abs(p))


def test_limit_separates_diverging_from_holding_runs(heavy) -> None:  # type: ignore[no-untyped-def]
    """Below the linear analysis' stability limit the simulated sampled loop diverges, above it it
    follows the motion."""
    plant, ctrl, lin = heavy
    limit = rates.stability_limit(lin)
    assert 100.0 < limit < 250.0  # [Hz] about |lambda_fastest| / 2 for a pole of -310 1/s
    slow = 0.8 * limit
    rho = rates.spectral_radius(lin, slow)
    assert rho > 1.0
    span = min(ctrl.path.motion_time, 30.0 * math.log(10.0) / math.log(rho) / slow)  # 30 decades of growth
    with pytest.raises(Diverged):
        simulate(plant, rates._with(ctrl, rate_hz=slow), t_final=span, output_dt=1e-3)
    r = simulate(plant, rates._with(ctrl, rate_hz=1.25 * limit), t_final=span, output_dt=1e-3)
    assert np.abs(r.v).max() < 10.0  # [rad/s, m/s] bounded


def test_paper_gains_need_about_10_khz() -> None:
    """fig3a with the paper's gains: the limit lies between 9 kHz and 10 kHz, where the simulated
    runs of tests/test_sampled.py diverge (9 kHz, measured) and hold (10 kHz, HOLD_HZ); one sample
    of delay about doubles it."""
    plant, ctrl = _build({})
    lin = rates.linearise(plant, ctrl)
    assert 9e3 < rates.stability_limit(lin, lo=1e3, hi=1e5, points=40) < 1e4
    assert 1.5e4 < rates.stability_limit(lin, 1.0, lo=1e3, hi=1e5, points=40) < 2.5e4


def test_markdown_table_has_a_row_per_variant() -> None:
    rows = [{"case": "x", "variant": "v", "fastest_pole_1_per_s": -1.0, "limit_hz": 10.0, "limit_delay1_hz": math.inf}]
    table = rates.markdown(rows).splitlines()
    assert len(table) == 3 and "| x | v |" in table[2] and "unstable" in table[2]
    assert table[0].count("|") == table[1].count("|") == table[2].count("|")
    failed = rates.markdown([{"case": "x", "variant": "w", "error": "OutOfReach: no rest state"}]).splitlines()[2]
    assert "OutOfReach" in failed and failed.count("|") == table[0].count("|")


def test_bad_rate_is_refused(heavy) -> None:  # type: ignore[no-untyped-def]
    _, _, lin = heavy
    with pytest.raises(ParameterError, match="rate_hz must be > 0") as err:
        rates.transition(lin, 0.0)
    assert "\n" not in str(err.value)
