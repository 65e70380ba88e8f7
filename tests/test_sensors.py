"""The measurement model of the sampled-data controller (simulation/sensors.py, [sensors]).

The runs use fig3a with 5 kg m^2 of rotor inertia on every rigid joint: its fastest pole at rest
is about -310 1/s, so 1 kHz holds (the paper's gains need 10 kHz: tests/test_rates.py).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from micromacro.control.config import ControllerConfig, SensorConfig
from micromacro.control.controller import ConstraintController
from micromacro.control.paths import kinematics
from micromacro.exceptions import ControlError, ScenarioError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.simulation.equilibrium import closed_loop_equilibrium
from micromacro.simulation.integrate import simulate
from micromacro.simulation.sensors import Sensors, rest_speed
from micromacro.studies.compensation import DEFAULT_REST_VELOCITY, run_to_rest
from micromacro.studies.scenarios import Scenario, models_dir

RATE = 1000.0  # [Hz]
SPAN = 0.3  # [s]
NOISE = SensorConfig(
    encoder_noise=1e-5, rate_noise=1e-3, elastic_noise=1e-6, elastic_rate_noise=1e-4,
    endpoint_noise=1e-5, endpoint_rate_noise=1e-4, seed=7,
)  # fmt: skip


@dataclasses.dataclass
class Arm:
    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController

    def with_sensors(self, sensors: SensorConfig | None, **changes: object) -> ConstraintController:
        c = self.controller
        cfg = c.config.replace(sensors=sensors, **changes)
        return ConstraintController(self.nominal, c.path, cfg, reference=c.reference)

    def run(self, sensors: SensorConfig | None, t_final: float = SPAN, **changes: object) -> SimulationResult:
        return simulate(self.plant, self.with_sensors(sensors, **changes), t_final=t_final, output_dt=1e-3)


@pytest.fixture(scope="module")
def arm() -> Arm:
    sc = Scenario.load("fig3a").with_values({"armature": 5.0, "rate_hz": RATE})
    return Arm(*sc.build())


@pytest.fixture(scope="module")
def ideal(arm: Arm) -> SimulationResult:
    return arm.run(None)


@pytest.fixture(scope="module")
def noisy(arm: Arm) -> SimulationResult:
    return arm.run(NOISE)


def _state(r: SimulationResult) -> np.ndarray:
    return np.hstack([r.q, r.v, r.U, r.C])


def test_same_seed_same_run_bit_for_bit(arm: Arm, noisy: SimulationResult) -> None:
    again = arm.run(NOISE)
    np.testing.assert_array_equal(_state(again), _state(noisy))
    assert noisy.metadata["sensors"] == NOISE.to_dict()


def test_different_seed_different_run(arm: Arm, noisy: SimulationResult, ideal: SimulationResult) -> None:
    other = arm.run(dataclasses.replace(NOISE, seed=8))
    assert np.abs(other.q - noisy.q).max() > 0.0
    # the noise moves the torques, not the motion's character: the end-effector stays near the noiseless one
    assert np.abs(noisy.ee - ideal.ee).max() < 0.05 * np.linalg.norm(ideal.ee - ideal.desired, axis=1).max()
    assert np.abs(np.hstack([noisy.U, noisy.C]) - np.hstack([ideal.U, ideal.C])).max() > 0.0


def test_zero_noise_is_the_noiseless_run_exactly(arm: Arm, ideal: SimulationResult) -> None:
    zero = SensorConfig(seed=123)  # every standard deviation 0, no quantisation, the endpoint at the control rate
    assert zero.ideal
    np.testing.assert_array_equal(_state(arm.run(zero)), _state(ideal))


def test_measured_law_at_the_true_state_is_the_kernel_law(arm: Arm, ideal: SimulationResult) -> None:
    """The sensor path (controller.torques at the measured values) with nothing to measure but the
    truth (zero noise, the endpoint sensor named at the control rate: not "ideal", so modelled)
    reproduces the kernel's run to rounding: the law and the measurement plumbing agree."""
    cfg = SensorConfig(endpoint_rate_hz=RATE)
    assert not cfg.ideal
    r = arm.run(cfg)
    scale = np.abs(np.hstack([ideal.U, ideal.C])).max()
    np.testing.assert_allclose(np.hstack([r.U, r.C]), np.hstack([ideal.U, ideal.C]), rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(r.ee, ideal.ee, rtol=0, atol=1e-9)


def test_noise_has_the_configured_spread(arm: Arm) -> None:
    """The joint-space draws have the configured standard deviations (4000 samples: within 5 %)."""
    s = Sensors(NOISE, arm.plant, arm.controller, RATE)
    x = np.zeros(2 * arm.plant.nq)
    draws = np.array([s.joints(x) for _ in range(4000)])
    want = s.sigma_x
    assert np.all(want > 0)
    np.testing.assert_allclose(draws.std(axis=0), want, rtol=0.05)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=4 * 5 * want.max() / math.sqrt(4000))


def test_encoder_quantisation(arm: Arm) -> None:
    """With counts per revolution and no noise, the rigid joints read the nearest count; the
    elastic coordinates and the rates are untouched."""
    counts = 4096
    s = Sensors(SensorConfig(encoder_counts=counts), arm.plant, arm.controller, RATE)
    rng = np.random.default_rng(0)
    x = rng.uniform(-2.0, 2.0, 2 * arm.plant.nq)
    xm = s.joints(x)
    nr, step = arm.plant.n_rigid, 2 * math.pi / counts
    np.testing.assert_allclose(xm[:nr] / step, np.round(xm[:nr] / step), atol=1e-9)
    assert np.abs(xm[:nr] - x[:nr]).max() <= step / 2 + 1e-15
    assert np.abs(xm[:nr] - x[:nr]).max() > 0.0
    np.testing.assert_array_equal(xm[nr:], x[nr:])


def test_endpoint_rate_and_latency(arm: Arm) -> None:
    """Endpoint every 4 control samples, 3 samples old: delta_m at sample k is the plant's true
    end-effector at the newest sample j (a multiple of 4) with j <= k - 3, minus the path at t_k."""
    every, lag = 4, 3
    cfg = SensorConfig(endpoint_rate_hz=RATE / every, endpoint_latency_s=lag / RATE)
    s = Sensors(cfg, arm.plant, arm.controller, RATE)
    rng = np.random.default_rng(1)
    x0 = np.concatenate([arm.controller.reference.configuration(0.0), np.zeros(arm.plant.nq)])
    states = [x0 + 1e-3 * rng.standard_normal(x0.size) for _ in range(20)]
    ax = list(arm.controller.ax)
    for k, x in enumerate(states):
        t = k / RATE
        _, _, delta, ddelta = s.measure(k, t, x)
        due = [j for j in range(0, k + 1, every) if j <= k - lag]
        j = due[-1] if due else 0
        qj, vj = states[j][: arm.plant.nq], states[j][arm.plant.nq :]
        rows = kinematics(arm.controller.path, t)
        p = arm.plant.end_effector_position(qj)
        dp = arm.plant.end_effector_jacobian(qj) @ vj
        np.testing.assert_allclose(delta, (p - rows[0])[ax], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ddelta, (dp[:3] - rows[1])[ax], rtol=0, atol=1e-12)


def test_rest_test_terminates_with_noise(arm: Arm) -> None:
    """With noise the true joint rates jitter above the rest tolerance for good; the rest test on
    the path error's windowed mean (sensors.rest_speed) still ends, at a rest error that matches
    the closed loop's static equilibrium (an independent solve) to the noise level."""
    ctrl = arm.with_sensors(NOISE)
    r = run_to_rest(arm.plant, ctrl, settle=4.0, max_settle=8.0)
    assert rest_speed(r, NOISE) < DEFAULT_REST_VELOCITY
    assert np.abs(r.v[-1]).max() > DEFAULT_REST_VELOCITY  # the joint-rate test would not end
    _, d_static = closed_loop_equilibrium(arm.plant, arm.controller, q_guess=r.q[-1])
    assert np.abs(r.delta[-1] - d_static).max() < 1e-5  # [m]


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("sensors", "match"),
    [
        ({"encoder_noise": -1e-5}, r"\[sensors\] encoder_noise.*>= 0"),
        ({"endpoint_noise": "big"}, r"\[sensors\] endpoint_noise"),
        ({"seed": 1.5}, r"\[sensors\] seed.*integer"),
        ({"encoder_counts": 0}, r"\[sensors\] encoder_counts"),
        ({"endpoint_rate_hz": 0.0}, r"\[sensors\] endpoint_rate_hz"),
        ({"endpoint_latency_s": -1.0}, r"\[sensors\] endpoint_latency_s"),
        ({"colour": 1}, r"unknown key.*'colour'.*\[sensors\]"),
    ],
)
def test_bad_sensor_settings_are_one_line_errors(tmp_path: Path, sensors: dict[str, object], match: str) -> None:
    data = tomllib.loads((models_dir() / "fig3a.toml").read_text())
    data["robot"] = str(models_dir() / "micro_macro_4link.urdf")
    data["controller"]["rate_hz"] = RATE
    data["sensors"] = sensors
    with pytest.raises(ScenarioError, match=match) as err:
        Scenario(name="bad", data=data, source=tmp_path / "bad.toml")._validate()
    assert "\n" not in str(err.value)


def test_sensors_need_a_sampled_controller(tmp_path: Path) -> None:
    data = tomllib.loads((models_dir() / "fig3a.toml").read_text())
    data["robot"] = str(models_dir() / "micro_macro_4link.urdf")
    data["sensors"] = {"encoder_noise": 1e-5}
    with pytest.raises(ScenarioError, match=r"\[sensors\] needs \[controller\] rate_hz") as err:
        Scenario(name="bad", data=data, source=tmp_path / "bad.toml")._validate()
    assert "\n" not in str(err.value)
    with pytest.raises(ControlError, match="sensors needs rate_hz") as err2:
        ControllerConfig().replace(sensors={"encoder_noise": 1e-5})
    assert "\n" not in str(err2.value)


@pytest.mark.parametrize(
    ("sensors", "match"),
    [
        ({"endpoint_rate_hz": 300.0}, "endpoint_rate_hz = 300 Hz must be the control rate"),
        ({"endpoint_rate_hz": 2000.0}, "endpoint_rate_hz = 2000 Hz must be the control rate"),
        ({"endpoint_latency_s": 1.5e-3}, "endpoint_latency_s = 0.0015 s is 1.5 control periods"),
    ],
)
def test_endpoint_timing_must_fit_the_control_rate(sensors: dict[str, object], match: str) -> None:
    with pytest.raises(ControlError, match=match) as err:
        ControllerConfig().replace(rate_hz=RATE, sensors=sensors)
    assert "\n" not in str(err.value)


def test_sensor_config_round_trip() -> None:
    cfg = ControllerConfig().replace(rate_hz=RATE, sensors=NOISE)
    again = ControllerConfig.from_dict(cfg.to_dict())
    assert again == cfg and again.sensors == NOISE
    assert "sensors" not in ControllerConfig().to_dict()  # continuous results unchanged


def test_noise_levels_are_sweep_parameters() -> None:
    sc = Scenario.load("fig3a")
    names = sc.parameter_names
    for name in ("rate_hz", "delay_s", "armature", "encoder_noise", "endpoint_noise", "torque_scale"):
        assert name in names
    swept = sc.with_values({"rate_hz": 2000.0, "delay_s": 5e-4, "endpoint_noise": 2e-5, "armature": 0.5})
    cfg = swept.controller_config()
    assert cfg.rate_hz == 2000.0 and cfg.delay_s == 5e-4 and cfg.sensors is not None
    assert cfg.sensors.endpoint_noise == 2e-5
    plant, nominal, _ = swept.build()
    for robot in (plant, nominal):  # the rotor inertia of every rigid joint, in both models
        for joint in robot.coordinate_names[: robot.n_rigid]:
            assert robot.model.armature[robot.model.joints[robot.model.getJointId(joint)].idx_v] == 0.5
    with pytest.raises(ScenarioError, match="endpoint_noise") as err:
        sc.with_values({"rate_hz": 2000.0, "endpoint_noise": -1.0})
    assert "\n" not in str(err.value)
    with pytest.raises(ScenarioError, match="sensor noise needs a sampled-data controller") as err:
        sc.with_values({"endpoint_noise": 1e-5})
    assert "\n" not in str(err.value)
    with pytest.raises(ScenarioError, match="rate_hz") as err:
        sc.with_values({"rate_hz": 0.0})
    assert "\n" not in str(err.value)


def test_sweep_validates_the_new_parameters() -> None:
    """``micromacro sweep --vary`` accepts rate_hz, delay_s, armature and the noise levels, and refuses
    values the scenario refuses, before any point runs."""
    from micromacro.exceptions import SweepError
    from micromacro.studies.sweep.spec import parse_ranges, validate

    sc = Scenario.load("fig3a")
    validate(sc, parse_ranges(["rate_hz=500:1000:2", "armature=0:5:2", "endpoint_noise=0:1e-5:2"]), None)
    validate(sc.with_values({"rate_hz": RATE}), parse_ranges(["delay_s=0:2e-3:3", "rate_noise=0:1e-3:2"]), None)
    for vary, match in (
        ("rate_hz=0:1000:2", "rate_hz"),
        ("encoder_noise=0:1e-5:2", "needs a sampled-data controller"),
        ("armature=-1:1:2", "armature must be >= 0"),
    ):
        with pytest.raises(SweepError, match=match) as err:
            validate(sc, parse_ranges([vary]), None)
        assert "\n" not in str(err.value)


def test_measured_law_on_a_converged_plant_maps_to_the_controllers_coordinates(arm: Arm) -> None:
    """On a plant whose structure differs from the controller's model (the converged plant, the
    tip measurement), the sensor path hands the law q_nom = T q_m (M1): with nothing to measure but
    the truth it reproduces the kernel's sampled run, which maps the state through T itself."""
    plant = arm.plant.converged()
    assert plant.nq != arm.nominal.nq
    ctrl = arm.with_sensors(None)
    kernel = simulate(plant, ctrl, t_final=0.05, output_dt=1e-3)
    measured = simulate(plant, arm.with_sensors(SensorConfig(endpoint_rate_hz=RATE)), t_final=0.05, output_dt=1e-3)
    scale = np.abs(np.hstack([kernel.U, kernel.C])).max()
    np.testing.assert_allclose(np.hstack([measured.U, measured.C]), np.hstack([kernel.U, kernel.C]), atol=1e-7 * scale)
    np.testing.assert_allclose(measured.ee, kernel.ee, rtol=0, atol=1e-9)
