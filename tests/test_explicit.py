"""The compiled DOP853 (micromacro.simulation.explicit) against scipy's DOP853 and theory: the same
steps (evaluations) and solution to rounding, the exact solution of a harmonic oscillator within
the tolerance, and a failed step reported as scipy reports it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import micromacro as mm
from micromacro.simulation import explicit

OMEGA = np.array([1.0, 7.0, 40.0])  # [rad/s] three uncoupled oscillators


def oscillators(t: float, y: np.ndarray) -> np.ndarray:
    n = OMEGA.size
    return np.concatenate([y[n:], -(OMEGA**2) * y[:n]])


@pytest.mark.parametrize("rtol", [1e-4, 1e-7, 1e-10])
def test_same_steps_and_solution_as_scipy_and_the_exact_one(rtol):
    y0 = np.array([1.0, 0.5, -0.2, 0.0, 1.0, 3.0])
    t_eval = np.linspace(0.0, 3.0, 301)
    ref = solve_ivp(oscillators, (0.0, 3.0), y0, method="DOP853", t_eval=t_eval, rtol=rtol, atol=rtol * 1e-3)
    ours = explicit.integrate(oscillators, 0.0, y0, 3.0, t_eval, rtol=rtol, atol=rtol * 1e-3)
    assert ours.status == 0 and ours.success
    assert ours.nfev == ref.nfev  # the same steps, accepted and rejected
    np.testing.assert_array_equal(ours.t, ref.t)
    assert np.abs(ours.y - ref.y).max() < 1e-12 * max(1.0, np.abs(ref.y).max())
    n = OMEGA.size
    exact = y0[:n, None] * np.cos(OMEGA[:, None] * t_eval) + (y0[n:] / OMEGA)[:, None] * np.sin(OMEGA[:, None] * t_eval)
    assert np.abs(ours.y[:n] - exact).max() < 2e3 * rtol  # within the tolerance's order over 3 s


def test_first_output_is_the_initial_state_and_last_the_end():
    y0 = np.array([0.3, 0.0, 0.0, 1.0, 0.0, 0.0])
    t_eval = np.array([0.0, 0.25, 1.0])
    out = explicit.integrate(oscillators, 0.0, y0, 1.0, t_eval, rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(out.y[:, 0], y0)
    assert out.t.tolist() == t_eval.tolist()


def test_a_step_below_rounding_fails_as_scipy_says():
    def blow_up(t: float, y: np.ndarray) -> np.ndarray:
        return y**2  # y(t) = 1 / (1 - t): a singularity at t = 1

    out = explicit.integrate(blow_up, 0.0, np.array([1.0]), 2.0, np.linspace(0.0, 2.0, 5), rtol=1e-6, atol=1e-9)
    ref = solve_ivp(blow_up, (0.0, 2.0), [1.0], method="DOP853", t_eval=np.linspace(0.0, 2.0, 5), rtol=1e-6, atol=1e-9)
    assert out.status == ref.status == -1
    assert out.message == ref.message


def test_the_plant_free_response_takes_scipys_steps():
    robot = mm.load_robot("models/micro_macro_4link.urdf", gravity=True)
    x0 = np.zeros(2 * robot.nq)
    ours = mm.simulate(robot, t_final=0.5, x0=x0, method="DOP853", rtol=1e-7, atol=1e-9, output_dt=0.01)
    from micromacro.simulation.open_run import compose

    system = compose(robot, mm.ZeroTorque(robot))
    t_eval = np.linspace(0.0, 0.5, 51)
    ref = solve_ivp(system, (0.0, 0.5), x0, method="DOP853", t_eval=t_eval, rtol=1e-7, atol=1e-9)
    assert ours.metadata["integrator"]["nfev"] == ref.nfev
    assert np.abs(np.c_[ours.q, ours.v] - ref.y.T).max() < 1e-10
