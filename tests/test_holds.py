"""The sampled-data loop between its samples (micromacro.simulation.holds): one integrator state
carried across the holds, against the scheme it replaced (one solve_ivp per hold, "restart") and
against theory (the methods' stability functions, eq. (1) under a changed torque)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from micromacro.control.controller import ConstraintController
from micromacro.exceptions import ParameterError, SimulationError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.simulation import explicit
from micromacro.simulation.holds import (
    TABLEAUX,
    CarriedHolds,
    LoopSide,
    choose_hold_method,
    stability_function,
    switch_torque,
)
from micromacro.simulation.integrate import MAX_HOLDS, initial_state, simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.simulation.sampled import integrate_sampled
from micromacro.studies.scenarios import Scenario


@dataclasses.dataclass
class Case:
    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController

    def at(self, rate_hz: float, delay_s: float = 0.0) -> ConstraintController:
        c = self.controller
        return ConstraintController(
            self.nominal, c.path, c.config.replace(rate_hz=rate_hz, delay_s=delay_s), reference=c.reference
        )


@pytest.fixture(scope="module")
def fig3a() -> Case:
    return Case(*Scenario.load("fig3a").build())


@pytest.fixture(scope="module")
def fig3a_inertia() -> Case:
    """fig3a with 5 kg m^2 of rotor inertia per joint: stable at 1 kHz (fastest pole ~ -310 1/s)."""
    return Case(*Scenario.load("fig3a").with_values({"armature": 5.0}).build())


def _errors(r: SimulationResult) -> tuple[float, float]:
    e = np.linalg.norm(r.ee - r.desired, axis=1)
    return float(e.max()), float(e[-1])


def _agree(a: float, b: float) -> bool:
    """The issue's agreement: within 1e-9 m, or 1e-6 of the value."""
    return abs(a - b) <= max(1e-9, 1e-6 * abs(b))


# ----------------------------------------------------------------------------- theory
def test_rk23_and_rk45_stability_functions_are_their_polynomials() -> None:
    """A 3-stage method of order 3: R(z) = 1 + z + z^2 / 2 + z^3 / 6; Dormand-Prince 5(4)'s six
    stages: the degree-5 Taylor polynomial + z^6 / 600 (Hairer, Norsett & Wanner I, II.4)."""
    rk23, rk45 = TABLEAUX["RK23"], TABLEAUX["RK45"]
    for z in (0.3, -1.7, 0.5j, -0.2 + 1.1j, -2.5):
        assert abs(stability_function(rk23.a, rk23.b, z) - (1 + z + z**2 / 2 + z**3 / 6)) < 1e-14
        taylor5 = sum(z**k / math.factorial(k) for k in range(6))
        assert abs(stability_function(rk45.a[:6, :6], rk45.b, z) - (taylor5 + z**6 / 600)) < 1e-13


def test_dop853_stability_function_matches_the_exponential_to_order_8() -> None:
    """|R(z) - e^z| = O(z^9): halving z divides the gap by about 2^9."""
    s = explicit.N_STAGES
    a, b = explicit.A[:s, :s], explicit.B
    gaps = [abs(stability_function(a, b, z) - np.exp(z)) for z in (-0.8 + 0.4j, -0.4 + 0.2j)]
    assert 2**8.5 < gaps[0] / gaps[1] < 2**9.5


def test_the_hold_method_follows_the_plants_stiffness_over_one_hold() -> None:
    """A lightly damped mode of 200 rad/s: RK23 for a hold short against it, RK45 and DOP853 for
    longer ones inside their stability regions, the implicit method beyond them; a growing mode
    (gravity's rigid-body one) does not count against stability."""
    lam = np.array([-2.0 + 200j, -2.0 - 200j, 3.0, -3.0])
    assert choose_hold_method(1e-5, lam) == "RK23"
    assert choose_hold_method(1e-3, lam) == "RK45"
    assert choose_hold_method(5e-3, lam) == "DOP853"
    assert choose_hold_method(0.1, lam) == "Radau"
    # the borders are the stability functions': DOP853 holds where |R(T lambda)| <= 1
    s = explicit.N_STAGES
    for period in (1e-3, 0.01, 0.02, 0.03):
        inside = all(abs(stability_function(explicit.A[:s, :s], explicit.B, period * z)) <= 1 for z in lam[:2])
        assert (choose_hold_method(period, lam) != "Radau") == inside


def test_a_changed_torque_moves_the_accelerations_by_m_inverse_b(fig3a: Case) -> None:
    """f(x, tau_b) from f(x, tau_a) and M's factor at x equals eq. (1) evaluated at tau_b."""
    loop = ClosedLoop(fig3a.plant, fig3a.controller, fig3a.controller.path)
    x = initial_state(fig3a.plant, fig3a.controller, loop=loop)
    x = x + 0.01 * np.sin(np.arange(x.size))  # a state away from rest
    m = fig3a.plant.actuation_matrix.shape[1]
    tau_a, tau_b = np.linspace(-3.0, 5.0, m), np.linspace(2.0, -1.0, m)
    f = loop.plant_rhs(0.1, x, tau_a)
    chol = np.array(loop.data.m_plant)
    tau_from = tau_a.copy()
    assert switch_torque(chol, np.ascontiguousarray(fig3a.plant.actuation_matrix), tau_from, tau_b, f)
    np.testing.assert_allclose(f, loop.plant_rhs(0.1, x, tau_b), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(tau_from, tau_b)


# ----------------------------------------------------------------------------- against the scheme before
@pytest.mark.parametrize(
    ("rate", "span", "delay_periods"),
    [(1e4, 0.05, 0.0), (1e5, 0.01, 0.0), (3e4, 0.03, 1.0), (3e4, 0.03, 1.4)],
)
def test_carried_holds_agree_with_the_restarted_ones(
    fig3a: Case, rate: float, span: float, delay_periods: float
) -> None:
    """fig3a with the paper's gains at 10 and 100 kHz, at 30 kHz with a whole and a fractional sample of
    delay: peak and final path errors within 1e-9 m (or 1e-6 of them), the output states and the
    held torques those of the restarted scheme within the integrators' tolerance."""
    ctrl = fig3a.at(rate, delay_s=delay_periods / rate)
    opts = {"t_final": span, "output_dt": span / 97}  # outputs between the samples: the interpolants
    new = simulate(fig3a.plant, ctrl, **opts)
    old = simulate(fig3a.plant, ctrl, holds="restart", **opts)
    assert new.metadata["integrator"]["holds"]["scheme"] == "carried"
    assert old.metadata["integrator"]["holds"]["scheme"] == "restart"
    for a, b in zip(_errors(new), _errors(old), strict=True):
        assert _agree(a, b), (a, b)
    np.testing.assert_allclose(new.q, old.q, atol=1e-7)
    tau_new, tau_old = np.hstack([new.U, new.C]), np.hstack([old.U, old.C])
    # the high-gain law amplifies the two integrators' differences (rtol 1e-6) into its torques
    np.testing.assert_allclose(tau_new, tau_old, rtol=0, atol=1e-5 * np.abs(tau_old).max())


def test_one_rk23_step_per_hold_at_high_rates(fig3a: Case) -> None:
    """At 100 kHz the hold is far shorter than the plant's accurate step: one RK23 step per hold,
    the law once per sample, two plant evaluations per step (its last stage is the law's)."""
    r = simulate(fig3a.plant, fig3a.at(1e5), t_final=0.005, output_dt=1e-3)
    h = r.metadata["integrator"]["holds"]
    assert h["method"] == "RK23"
    assert h["steps"] == 500 and h["rejected_steps"] == 0 and h["law_evaluations"] == 500
    # the start's plant Jacobian (one evaluation) and the last hold's final stage (no law after it)
    assert r.metadata["integrator"]["nfev"] == 2 * 500 + 2


@pytest.mark.parametrize("method", ["RK23", "RK45", "DOP853", "Radau"])
def test_the_three_hold_methods_agree(fig3a_inertia: Case, method: str) -> None:
    """Each hold method on fig3a with rotor inertia at 1 kHz over 0.3 s gives the restarted
    scheme's peak and final errors (1e-9 m, or 1e-6 of them)."""
    case = fig3a_inertia
    ctrl = case.at(1e3)
    loop = ClosedLoop(case.plant, ctrl, ctrl.path)
    x0 = initial_state(case.plant, ctrl, loop=loop)
    loop.evaluate(0.0, x0, diagnose=False)
    tau_rest = loop.applied_torques()
    t_eval = np.linspace(0.0, 0.3, 301)
    atol = np.concatenate([np.full(case.plant.nq, 1e-9), np.full(case.plant.nq, 1e-7)])
    runs = {}
    for holds, hm in (("carried", method), ("restart", None)):
        loop = ClosedLoop(case.plant, ctrl, ctrl.path)
        sol, _ = integrate_sampled(
            loop, x0, t_eval, 1e3, 0, tau_rest, method="DOP853", rtol=1e-6, atol=atol, holds=holds, hold_method=hm
        )
        p = np.array([case.plant.end_effector_position(y[: case.plant.nq]) for y in sol.y.T])
        d = np.array([ctrl.path.position(t) for t in t_eval])
        e = np.linalg.norm(p - d, axis=1)
        runs[holds] = (float(e.max()), float(e[-1]), sol)
    assert runs["carried"][2].holds["method"] == method
    for a, b in zip(runs["carried"][:2], runs["restart"][:2], strict=True):
        assert _agree(a, b), (method, a, b)


def test_divergence_below_the_limit_is_found_at_the_same_sample(fig3a: Case) -> None:
    """1 kHz with the paper's gains (limit ~9.7 kHz): both schemes stop in the same hold, at the
    state where a rate crosses the divergence limit (an explicit stage's prediction beyond it
    shortens the step instead)."""
    times = []
    for holds in ("carried", "restart"):
        with pytest.raises(SimulationError, match="diverged") as err:
            simulate(fig3a.plant, fig3a.at(1e3), t_final=0.1, holds=holds)
        times.append(err.value.time)
        n = fig3a.plant.nq
        assert 1e4 <= np.abs(err.value.state[n:]).max() < 1.01e4  # [rad/s] just over the limit
    assert math.floor(times[0] * 1e3) == math.floor(times[1] * 1e3)
    assert abs(times[0] - times[1]) < 1e-5  # [s]


def test_a_run_beyond_the_hold_budget_is_refused_before_it_starts(fig3a: Case) -> None:
    with pytest.raises(ParameterError, match=r"rate_hz = 1e\+09 Hz over 1 s is 1e\+09 control samples") as err:
        simulate(fig3a.plant, fig3a.at(1e9), t_final=1.0)
    assert "\n" not in str(err.value) and f"{MAX_HOLDS:.3g}" in str(err.value)
    with pytest.raises(ParameterError, match="max_holds"):
        simulate(fig3a.plant, fig3a.at(1e4), t_final=1.0, max_holds=5000)


def test_an_unknown_scheme_is_refused(fig3a: Case) -> None:
    with pytest.raises(ParameterError, match="holds must be one of carried, restart"):
        simulate(fig3a.plant, fig3a.at(1e4), t_final=0.01, holds="fast")


def test_carried_holds_refuse_an_unknown_method(fig3a: Case) -> None:
    loop = ClosedLoop(fig3a.plant, fig3a.controller, fig3a.controller.path)
    x = initial_state(fig3a.plant, fig3a.controller, loop=loop)
    with pytest.raises(ParameterError, match="hold method must be one of RK23, RK45, DOP853, Radau, got 'BDF'"):
        CarriedHolds(LoopSide(loop), x, np.linspace(0, 1e-3, 2), method="BDF", rtol=1e-6, atol=np.full(x.size, 1e-9),
                     first_step=1e-4)  # fmt: skip
