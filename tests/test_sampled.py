"""Sampled-data control ([controller] rate_hz, delay_s): tau = [U; C] computed by the loop's law at
t_k = k T from the state there and held (zero-order hold) until the next sample, optionally applied
d whole samples later.

fig3a (paper gains): the loop's fastest pole at rest is about -2e4 1/s. Measured: 1 kHz and 4 kHz
diverge within a few milliseconds; 10 kHz follows the continuous run to 0.2 % of its peak error.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from micromacro.control.config import ControllerConfig
from micromacro.control.controller import ConstraintController
from micromacro.exceptions import ControlError, ParameterError, ScenarioError, SimulationError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.results.status import Status
from micromacro.simulation.integrate import simulate
from micromacro.simulation.loop import ClosedLoop, is_diverged
from micromacro.studies.scenarios import Scenario, models_dir, run

SPAN = 0.2  # [s] the start of fig3a's motion that the fast-sampling test compares
FAST_HZ = 1e5  # [Hz] |lambda| T = 0.2 against fig3a's fastest pole (-2e4 1/s)
HOLD_HZ = 1e4  # [Hz] stable on fig3a (its stability limit lies between 4 and 10 kHz)


@dataclasses.dataclass
class Fig3a:
    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController

    def sampled(self, rate_hz: float, delay_s: float = 0.0) -> ConstraintController:
        c = self.controller
        cfg = c.config.replace(rate_hz=rate_hz, delay_s=delay_s)
        return ConstraintController(self.nominal, c.path, cfg, reference=c.reference)


@pytest.fixture(scope="module")
def fig3a() -> Fig3a:
    return Fig3a(*Scenario.load("fig3a").build())


@pytest.fixture(scope="module")
def continuous(fig3a: Fig3a) -> SimulationResult:
    return simulate(fig3a.plant, fig3a.controller, t_final=SPAN, output_dt=1e-3)


def _error(r: SimulationResult) -> np.ndarray:
    return np.linalg.norm(r.ee - r.desired, axis=1)  # [m]


@pytest.mark.slow
def test_fast_sampling_follows_the_continuous_loop(fig3a: Fig3a, continuous: SimulationResult) -> None:
    """At |lambda_fastest| T <= 0.2 the sampled loop's end-effector stays within 1 % of the
    continuous run's peak path error of it, on the same output grid."""
    fastest = abs(continuous.metadata["closed_loop_poles"]["fastest_real_1_per_s"])
    assert fastest / FAST_HZ <= 0.2 + 1e-9
    r = simulate(fig3a.plant, fig3a.sampled(FAST_HZ), t_final=SPAN, output_dt=1e-3)
    np.testing.assert_array_equal(r.t, continuous.t)
    peak = _error(continuous).max()
    assert peak > 1e-4  # [m] the motion has started: the comparison means something
    assert np.abs(r.ee - continuous.ee).max() <= 0.01 * peak
    assert r.metadata["control_rate_hz"] == FAST_HZ and r.metadata["delay_s"] == 0.0
    assert continuous.metadata["control_rate_hz"] is None and continuous.metadata["delay_s"] is None


@pytest.mark.slow
def test_fast_sampling_follows_the_continuous_loop_on_fig6a() -> None:
    """fig6a (its controller before compensation, G = 0): at |lambda_fastest| T = 0.2 the sampled
    end-effector stays within 1 % of the continuous run's peak path error of it."""
    plant, nominal, ctrl = Scenario.load("fig6a").build()
    span = 0.1  # [s]
    cont = simulate(plant, ctrl, t_final=span, output_dt=1e-3)
    fastest = abs(cont.metadata["closed_loop_poles"]["fastest_real_1_per_s"])
    rate = fastest / 0.2  # [Hz] about 67 kHz
    cfg = ctrl.config.replace(rate_hz=rate)
    r = simulate(
        plant, ConstraintController(nominal, ctrl.path, cfg, reference=ctrl.reference), t_final=span, output_dt=1e-3
    )
    peak = _error(cont).max()
    assert peak > 1e-4  # [m]
    assert np.abs(r.ee - cont.ee).max() <= 0.01 * peak


def test_held_torque_is_piecewise_constant(fig3a: Fig3a) -> None:
    """On an output grid finer than the samples and not aligned with them, U and C change exactly
    where a sample instant is crossed and nowhere else."""
    t_final = 5e-3  # [s] 50 samples at 10 kHz
    r = simulate(fig3a.plant, fig3a.sampled(HOLD_HZ), t_final=t_final, output_dt=t_final / 389)
    tau = np.hstack([r.U, r.C])
    k = np.floor(r.t * HOLD_HZ + 1e-9).astype(int)  # the sample interval of each output time
    changed = np.any(tau[1:] != tau[:-1], axis=1)
    crossed = k[1:] != k[:-1]
    assert not np.any(changed & ~crossed), "the torque changed between two samples"
    assert np.count_nonzero(changed & crossed) >= 0.9 * np.count_nonzero(crossed)


def test_one_sample_delay_shifts_the_torque(fig3a: Fig3a) -> None:
    """delay_s = T: the torque held on [t_k, t_{k+1}) is the law's at t_{k-1} from the state there
    (the rest torque on the first interval); from the same start the undelayed and delayed runs
    share x(t_1), so the delayed torque trace is the undelayed one shifted by one sample there,
    and the runs then part."""
    period = 1.0 / HOLD_HZ
    t_final, per = 3e-3, 4  # [s] 30 samples, 4 output points each (the sample instants among them)
    opts = {"t_final": t_final, "output_dt": period / per}
    ctrl_d = fig3a.sampled(HOLD_HZ, delay_s=period)
    plain = simulate(fig3a.plant, fig3a.sampled(HOLD_HZ), **opts)
    delayed = simulate(fig3a.plant, ctrl_d, **opts)
    assert delayed.metadata["delay_s"] == period
    tau_u, tau_d = np.hstack([plain.U, plain.C]), np.hstack([delayed.U, delayed.C])
    # the first samples, where both runs are still in the same states
    np.testing.assert_array_equal(delayed.q[: per + 1], plain.q[: per + 1])  # x(t_1) shared
    np.testing.assert_array_equal(tau_d[per], tau_u[0])  # interval 1 delayed = interval 0 undelayed
    np.testing.assert_array_equal(tau_d[2 * per], tau_u[per])  # interval 2 delayed = interval 1 undelayed
    np.testing.assert_array_equal(tau_d[0], tau_u[0])  # the rest torque = the law at the rest state
    # everywhere: the law at the previous sample's state, evaluated independently
    loop = ClosedLoop(fig3a.plant, ctrl_d, ctrl_d.path)
    x_d = np.hstack([delayed.q, delayed.v])
    for k in range(1, round(t_final * HOLD_HZ)):
        i = (k - 1) * per  # the output index of t_{k-1}
        loop.evaluate(delayed.t[i], x_d[i], diagnose=False)
        expected = np.concatenate([loop.U, loop.C])
        np.testing.assert_allclose(tau_d[k * per], expected, rtol=1e-9, atol=1e-9)
    assert np.abs(tau_d - tau_u).max() > 1e-6 * np.abs(tau_u).max()
    assert np.abs(delayed.q[-1] - plain.q[-1]).max() > 0.0


def test_fractional_delay_switches_inside_the_hold(fig3a: Fig3a) -> None:
    """delay_s = 1.4 T: on [t_k, t_k + 0.4 T) the torque is the law's at t_{k-2}, on
    [t_k + 0.4 T, t_{k+1}) the law's at t_{k-1}, each from the state there (evaluated
    independently by the loop); the run lies between the whole-sample delays."""
    period = 1.0 / HOLD_HZ
    t_final, per = 3e-3, 5  # [s] 30 samples, 5 output points each: 0, 0.2, 0.4, 0.6, 0.8 T
    ctrl = fig3a.sampled(HOLD_HZ, delay_s=1.4 * period)
    assert ctrl.config.delay_split[0] == 1 and abs(ctrl.config.delay_split[1] - 0.4 * period) < 1e-15
    r = simulate(fig3a.plant, ctrl, t_final=t_final, output_dt=period / per)
    tau = np.hstack([r.U, r.C])
    loop = ClosedLoop(fig3a.plant, ctrl, ctrl.path)
    x = np.hstack([r.q, r.v])

    def law_at(k: int) -> np.ndarray:
        loop.evaluate(r.t[k * per], x[k * per], diagnose=False)
        return np.concatenate([loop.U, loop.C])

    for k in range(2, round(t_final * HOLD_HZ)):
        old, new = law_at(k - 2), law_at(k - 1)
        for j in (0, 1):  # t_k, t_k + 0.2 T: before the switch
            np.testing.assert_allclose(tau[k * per + j], old, rtol=1e-9, atol=1e-9)
        for j in (3, 4):  # t_k + 0.6 T, t_k + 0.8 T: after it (0.4 T is the switch itself)
            np.testing.assert_allclose(tau[k * per + j], new, rtol=1e-9, atol=1e-9)
    assert np.abs(law_at(5) - law_at(4)).max() > 1e-6 * np.abs(tau).max()  # the two torques differ


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": -100.0}, "rate_hz"),
        ({"rate_hz": float("nan")}, "rate_hz"),
        ({"rate_hz": 1000.0, "delay_s": -1e-3}, "delay_s"),
        ({"delay_s": 1e-3}, "delay_s.*needs rate_hz"),
    ],
)
def test_bad_sampling_settings_are_one_line_errors(changes: dict[str, float], match: str) -> None:
    with pytest.raises(ControlError, match=match) as err:
        ControllerConfig().replace(**changes)
    assert "\n" not in str(err.value)


def test_delay_longer_than_the_motion_is_refused(fig3a: Fig3a) -> None:
    ctrl = fig3a.sampled(10.0, delay_s=3.0)  # [Hz, s] 30 samples; fig3a moves for 2 s
    with pytest.raises(ParameterError, match=r"delay_s = 3 s is longer than the motion \(2 s\)") as err:
        simulate(fig3a.plant, ctrl, t_final=5.0)
    assert "\n" not in str(err.value)


def _scenario_file(tmp_path: Path, controller: str) -> Path:
    robot = (models_dir() / "micro_macro_4link.urdf").as_posix()
    text = (models_dir() / "fig3a.toml").read_text().replace('"micro_macro_4link.urdf"', f'"{robot}"')
    assert "[controller]" in text
    path = tmp_path / "sampled.toml"
    path.write_text(text.replace("[controller]", f"[controller]\n{controller}", 1))
    return path


def test_scenario_refuses_a_bad_rate(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"\[controller\] rate_hz") as err:
        Scenario.load(str(_scenario_file(tmp_path, "rate_hz = 0.0")))
    assert "\n" not in str(err.value)


def test_config_round_trip_keeps_continuous_dicts_unchanged() -> None:
    assert "rate_hz" not in ControllerConfig().to_dict()
    cfg = ControllerConfig().replace(rate_hz=2000.0, delay_s=1e-3)
    assert ControllerConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.delay_samples == 2


def test_too_slow_a_rate_diverges_with_its_time(fig3a: Fig3a, tmp_path: Path) -> None:
    """1 kHz against a -2e4 1/s pole (|lambda| T = 20): the held torque overshoots each sample
    and the loop diverges within milliseconds; the run says so, with the time."""
    with pytest.raises(SimulationError, match=r"diverged.* at t = 0\.0\d+ s") as err:
        simulate(fig3a.plant, fig3a.sampled(1000.0), t_final=1.0)
    assert is_diverged(err.value.state)
    assert err.value.time is not None and 0.0 < err.value.time < 0.1
    outcome = run(Scenario.load(str(_scenario_file(tmp_path, "rate_hz = 1000.0"))))
    assert outcome.status == Status.DIVERGED
    assert "diverged" in outcome.message and "t = 0.0" in outcome.message


@pytest.mark.slow
def test_a_loop_slowed_by_rotor_inertia_runs_to_rest_at_1_khz() -> None:
    """5 kg m^2 of rotor inertia on every joint slows fig3a's fastest pole to about -310 1/s
    (|lambda| T = 0.3 at 1 kHz): the sampled case runs to rest, ok, and its summary names the rate."""
    data = tomllib.loads((models_dir() / "fig3a.toml").read_text())
    armature = dict.fromkeys(("joint1", "joint2", "joint3", "joint4"), 5.0)  # [kg m^2]
    data["plant"]["armature"] = data["nominal"]["armature"] = armature
    data["controller"]["rate_hz"] = 1000.0
    outcome = run(Scenario(name="fig3a-armature-1khz", data=data, source=models_dir() / "fig3a.toml"))
    assert outcome.status == Status.OK, outcome.message
    assert outcome.summary["control_rate_hz"] == 1000.0
    assert abs(outcome.summary["fastest_pole_1_per_s"]) * 1e-3 < 1.0  # type: ignore[operator]


def test_plant_alone_under_the_laws_torque_is_the_closed_loop(fig3a: Fig3a, continuous: SimulationResult) -> None:
    """The plant-only right-hand side under the torque the law computed at (t, x) is the closed
    loop's right-hand side there, bit for bit (the one eq. (1) solve), at states of a moving run;
    another torque gives another acceleration."""
    loop = ClosedLoop(fig3a.plant, fig3a.controller, fig3a.controller.path)
    x = np.hstack([continuous.q, continuous.v])
    for i in (0, len(continuous.t) // 2, len(continuous.t) - 1):
        f = loop.evaluate(continuous.t[i], x[i], diagnose=False)
        tau = loop.applied_torques()
        np.testing.assert_array_equal(loop.plant_rhs(continuous.t[i], x[i], tau), f)
        assert not np.array_equal(loop.plant_rhs(continuous.t[i], x[i], tau + 1.0), f)
