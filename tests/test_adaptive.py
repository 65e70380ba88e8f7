"""Adaptive gravity compensation: G_hat = Y_c(q) (theta_hat - theta_0), theta_hat' = gamma b^T s (A1)-(A3).

Checked independently: the regressor (A1) against Pinocchio's joint-torque regressor and against
the difference of the plant's and the model's gravity; the estimate on the exact model started at
the true values (no drift); the fig6a estimate of the 13 kg payload; bounded, physical estimates at
a pure rest and at the projection's floor; one-line errors for bad settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from micromacro.control.adaptive import GravityEstimate
from micromacro.control.controller import ConstraintController
from micromacro.exceptions import ControlError, ScenarioError
from micromacro.simulation.integrate import initial_state, simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario, models_dir, run


@pytest.fixture(scope="module")
def fig6a() -> tuple:
    return Scenario.load("fig6a-adaptive").build()


def test_regressor_is_pinocchios_joint_torque_regressor(fig6a: tuple) -> None:
    _, nominal, controller = fig6a
    est = GravityEstimate(nominal, ("payload_mass", "payload_com"), 1.0, 10.0, 0.1)
    model, data = nominal.model, nominal.model.createData()
    for t in (0.0, 2.5, 5.0):
        q = controller.reference.configuration(t)
        qf = nominal.projection @ q
        zero = np.zeros(model.nv)
        y_full = pin.computeJointTorqueRegressor(model, data, qf, zero, zero)
        cols = slice(10 * (est.joint - 1), 10 * (est.joint - 1) + 4)  # m, m c of the payload's joint
        expected = nominal.projection.T @ y_full[:, cols]
        assert np.abs(est.regressor(q) - expected).max() < 1e-10 * np.abs(expected).max()


def test_regressor_times_the_parameter_error_is_the_gravity_mismatch(fig6a: tuple) -> None:
    """fig6a's plant carries 13 kg where the model has 10 kg: Y (theta_true - theta_0) is the
    difference of their gravity vectors (modal coordinates), at any configuration."""
    plant, nominal, controller = fig6a
    est = GravityEstimate(nominal, ("payload_mass", "payload_com"), 1.0, 10.0, 0.1)
    offset = est.pi_nominal[1:] / est.pi_nominal[0]
    theta_true = np.concatenate([[13.0], 13.0 * offset])
    for t in (0.0, 3.0):
        q = controller.reference.configuration(t)
        q = q + 0.01 * np.arange(q.size)  # away from the reference, links bent
        mismatch = plant.gravity_vector(q) - nominal.gravity_vector(q)
        assert np.abs(est.mismatch(q, theta_true) - mismatch).max() < 1e-9 * np.abs(mismatch).max()


@pytest.mark.slow
def test_exact_model_started_at_the_true_values_stays_there(fig6a: tuple) -> None:
    _, nominal, controller = fig6a
    x0 = initial_state(nominal, controller)
    n = nominal.nq
    loop = ClosedLoop(nominal, controller, controller.path)
    theta0 = loop.rest_extra
    assert np.abs(x0[2 * n :] - theta0).max() <= 1e-12 * np.abs(theta0).max()
    r = simulate(nominal, controller, t_final=7.0, x0=x0, rtol=1e-8, atol=(1e-11, 1e-9))
    theta = np.array(r.metadata["controller_states"]["values"])
    scale = np.abs(theta0).max()
    assert np.abs(theta - theta0).max() < 1e-9 * scale
    assert r.error.max() < 1e-6  # and the path is followed: nothing to compensate


def test_fig6a_estimate_ends_within_one_percent_of_the_payload() -> None:
    o = run("fig6a-adaptive", check_static=False)
    assert o.status == "ok", o.message
    mass = np.array(o.result.metadata["controller_states"]["payload_mass_kg"])
    assert abs(mass[-1] - 13.0) < 0.01 * 13.0
    assert o.summary["payload_mass_final_kg"] == pytest.approx(mass[-1])
    assert o.summary["maneuvers"] == 1 and o.summary["start_error_m"] < 1e-4


def test_pure_rest_keeps_the_estimate_bounded_and_physical(fig6a: tuple) -> None:
    """No motion (the path held at its start before t = 0), the estimate started at the nominal
    10 kg from the uncompensated rest state of the 13 kg plant: the error decays and the estimate
    stays bounded (a Lyapunov function of (A3) cannot grow), its mass above the floor."""
    plant, nominal, controller = fig6a
    loop = ClosedLoop(plant, controller, controller.path)
    plain = ConstraintController(
        nominal, controller.path, controller.config.replace(adaptive_parameters=None), reference=controller.reference
    )
    x_plain = initial_state(plant, plain)  # the rest of the loop without the estimate
    x0 = np.concatenate([x_plain, loop.rest_extra])
    r = simulate(plant, controller, t0=-20.0, t_final=0.0, x0=x0, output_dt=0.05)
    theta = np.array(r.metadata["controller_states"]["values"])
    mass = theta[:, 0]
    assert np.all(np.isfinite(theta))
    assert mass.min() >= controller.config.adaptive_min_mass
    assert np.abs(theta).max() < 10 * np.abs(loop.rest_extra).max()
    assert r.error[-1] < 1e-2 * r.error[0]


def test_projection_keeps_the_mass_above_its_floor() -> None:
    """A plant with a 7 kg payload where the model has 10 kg and the floor is 8.5 kg: the
    estimate runs down to the floor and stays there (the law would take it to 7 kg)."""
    sc = Scenario.load("fig6a-adaptive").with_values({"payload_mass": 7.0})
    plant, nominal, controller = sc.build()
    cfg = controller.config.replace(adaptive_min_mass=8.5, adaptive_parameters=("payload_mass",))
    ctrl = ConstraintController(nominal, controller.path, cfg, reference=controller.reference)
    plain = ConstraintController(
        nominal, controller.path, controller.config.replace(adaptive_parameters=None), reference=controller.reference
    )
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    x0 = np.concatenate([initial_state(plant, plain), loop.rest_extra])
    r = simulate(plant, ctrl, t0=-10.0, t_final=0.0, x0=x0, output_dt=0.05)
    mass = np.array(r.metadata["controller_states"]["payload_mass_kg"])
    assert mass[0] == pytest.approx(10.0)
    assert mass.min() >= 8.5 - 1e-6 and mass[-1] == pytest.approx(8.5, abs=1e-3)


def _scenario(tmp_path: Path, lines: str) -> Scenario:
    text = (models_dir() / "fig6a-adaptive.toml").read_text()
    text = text.replace("adaptive_gain = 20.0", lines)
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{models_dir() / "micro_macro_4link.urdf"}"')
    path = tmp_path / "case.toml"
    path.write_text(text)
    return Scenario.load(str(path))


@pytest.mark.parametrize("gain", ["0.0", "-2.0"])
def test_adaptive_gain_not_positive_is_refused_in_one_line(tmp_path: Path, gain: str) -> None:
    with pytest.raises(ScenarioError) as e:
        _scenario(tmp_path, f"adaptive_gain = {gain}")
    assert "[controller] adaptive_gain" in str(e.value) and "\n" not in str(e.value)


def test_estimated_parameter_naming_no_link_is_refused_in_one_line(tmp_path: Path) -> None:
    text = (models_dir() / "fig6a-adaptive.toml").read_text()
    text = text.replace('["payload_mass", "payload_com"]', '["payload_mass", "link9_mass"]')
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{models_dir() / "micro_macro_4link.urdf"}"')
    path = tmp_path / "case.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as e:
        Scenario.load(str(path))
    msg = str(e.value)
    assert "[controller] adaptive_parameters" in msg and "'payload_com'" in msg and "\n" not in msg
    _, nominal, _ = Scenario.load("fig6a").build()
    with pytest.raises(ControlError) as e2:
        GravityEstimate(nominal, ("link9_mass",), 1.0, 10.0, 0.1)
    assert "'link9_mass'" in str(e2.value) and "payload_mass" in str(e2.value) and "\n" not in str(e2.value)


def test_filter_rate_must_be_below_kv() -> None:
    from micromacro.control.config import ControllerConfig

    with pytest.raises(ControlError, match="adaptive_filter"):
        ControllerConfig().replace(adaptive_parameters=("payload_mass",), adaptive_filter=25.0)
