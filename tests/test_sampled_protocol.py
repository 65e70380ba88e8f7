"""A controller of the protocol as a sampled-data controller (``simulate(..., rate_hz=, delay_s=)``):
on the paper arm at small amplitude (zero gravity, linear to O(amplitude^2)) the run at the samples
is the exact zero-order-hold discretisation of the plant linearised at rest, x_{k+1} = Phi x_k +
Gamma tau_k with Phi = e^{A T}, Gamma = int_0^T e^{A s} ds B (scipy's expm of the augmented
matrix), tau_k the PD's torque at the delayed sample: an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import micromacro as mm
from micromacro.control.pd import JointPD
from micromacro.exceptions import ParameterError
from micromacro.model.robot import FlexibleRobot
from micromacro.simulation.integrate import simulate
from micromacro.studies.scenarios import Scenario

AMPLITUDE = 1e-6  # [rad] the setpoint: linear to about 1e-12 relative
RATE = 1000.0  # [Hz] (stable with the gains below and a sample of delay: spectral radius 0.9999, the beams)
KP, KD = 400.0, 30.0  # [N m/rad, N m s/rad]


@pytest.fixture(scope="module")
def plant() -> FlexibleRobot:
    plant, _, _ = Scenario.load("fig3a").build()  # no gravity: x = 0 is the rest state under zero torque
    return plant


def _discrete(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Gamma of the zero-order hold over ``period`` [s] (expm of [[A, B], [0, 0]] T)."""
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = scipy.linalg.expm(big * period)
    return e[:n, :n], e[:n, n:]


def _linear_run(plant: FlexibleRobot, pd: JointPD, samples: int, delay: float) -> np.ndarray:
    """x at the samples 0..samples of the linearised plant under the held, delayed PD torques."""
    model = mm.Plant(plant)
    data = model.create_data()
    n2, m = 2 * plant.nq, plant.actuation_matrix.shape[1]
    fx, fu = model.calc_diff(data, np.zeros(n2), np.zeros(m))
    a, b = np.array(fx), np.array(fu)
    period = 1.0 / RATE
    d = int(np.floor(delay * RATE + 1e-9))
    frac = delay - d * period
    full = _discrete(a, b, period)
    first, second = _discrete(a, b, frac), _discrete(a, b, period - frac)
    cdata = pd.create_data()
    x = np.zeros(n2)
    taus = [np.array(pd.calc(cdata, 0.0, x))] * (d + 1)  # before the first computed torque: the one at the start
    out = [x.copy()]
    for k in range(samples):
        taus.append(np.array(pd.calc(cdata, k * period, x)))
        if frac > 0:
            x = first[0] @ x + first[1] @ taus[0]
            x = second[0] @ x + second[1] @ taus[1]
        else:
            x = full[0] @ x + full[1] @ taus[1]
        taus.pop(0)
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("delay_periods", [0.0, 1.0, 1.5])
def test_a_sampled_pd_is_the_zero_order_hold_of_the_linear_plant(plant: FlexibleRobot, delay_periods: float) -> None:
    pd = JointPD(plant, kp=KP, kd=KD, setpoint=np.full(4, AMPLITUDE))
    samples = 100  # 0.1 s
    delay = delay_periods / RATE
    r = simulate(plant, pd, t_final=samples / RATE, output_dt=1.0 / RATE, rate_hz=RATE, delay_s=delay)
    assert r.metadata["control_rate_hz"] == RATE and r.metadata["delay_s"] == delay
    x = np.hstack([r.q, r.v])
    ref = _linear_run(plant, pd, samples, delay)
    assert np.abs(ref[:, :4]).max() > 0.3 * AMPLITUDE  # the joints moved
    scale = np.abs(ref).max(axis=0) + 1e-30
    assert np.max(np.abs(x - ref) / scale) < 1e-6  # the tolerance (rtol); measured 7.8e-8 (RK45, one step a hold)
    # the torques: held between the samples, the PD's at the (delayed) sample
    tau = r.U
    d = round(delay_periods) if delay_periods == int(delay_periods) else None
    if d is not None:
        cdata = pd.create_data()
        for k in range(d + 1, samples):
            expected = pd.calc(cdata, (k - d) / RATE, x[k - d])
            np.testing.assert_allclose(tau[k], expected, rtol=1e-12, atol=1e-15)


def test_a_sampled_pd_at_a_high_rate_follows_the_continuous_one(plant: FlexibleRobot) -> None:
    """At 20 kHz (|lambda| T << 1 for the PD's and the beams' modes) the sampled PD's joint angles
    stay within 1 % of the continuous run's motion."""
    pd = JointPD(plant, kp=KP, kd=KD, setpoint=np.full(4, 0.01))
    cont = simulate(plant, pd, t_final=0.3, output_dt=1e-3)
    samp = simulate(plant, pd, t_final=0.3, output_dt=1e-3, rate_hz=2e4)
    assert samp.metadata["integrator"]["holds"]["method"] == "RK23"
    assert np.abs(samp.q - cont.q).max() <= 0.01 * np.abs(cont.q).max()


def test_sampling_settings_are_checked_before_the_run(plant: FlexibleRobot) -> None:
    pd = JointPD(plant, kp=KP, kd=KD, setpoint=np.zeros(4))
    with pytest.raises(ParameterError, match=r"rate_hz must be > 0 \[Hz\], got -5"):
        simulate(plant, pd, t_final=0.1, rate_hz=-5.0)
    with pytest.raises(ParameterError, match=r"delay_s = 0\.001 s needs rate_hz"):
        simulate(plant, pd, t_final=0.1, delay_s=1e-3)
    with pytest.raises(ParameterError, match="more than the budget"):
        simulate(plant, pd, t_final=10.0, rate_hz=1e9)
    _, _, ctrl = Scenario.load("fig3a").build()
    with pytest.raises(ParameterError, match="constraint controller's rate and delay are its config's"):
        simulate(plant, ctrl, t_final=0.1, rate_hz=1000.0)


def test_a_run_shorter_than_half_an_output_interval_ends_at_its_end(plant: FlexibleRobot) -> None:
    """t_final - t0 < output_dt / 2: the output grid is [t0, t_final], not [t0] alone (the end
    was lost), continuous and sampled, the free response and the paper's controller."""
    pd = JointPD(plant, kp=KP, kd=KD, setpoint=np.full(4, AMPLITUDE))
    for r in (
        simulate(plant, pd, t_final=2e-3, output_dt=0.01),
        simulate(plant, pd, t_final=2e-3, output_dt=0.01, rate_hz=RATE),
        simulate(plant, None, t_final=2e-3, output_dt=0.01),
    ):
        np.testing.assert_array_equal(r.t, [0.0, 2e-3])
    _, _, ctrl = Scenario.load("fig3a").build()
    r = simulate(plant, ctrl, t_final=2e-3, output_dt=0.01)
    np.testing.assert_array_equal(r.t, [0.0, 2e-3])
    assert np.abs(r.q[-1] - r.q[0]).max() > 0.0  # the end is the state after the motion's start
