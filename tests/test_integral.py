"""Integral action on the path error (14i): w = -kv delta' - kp delta - ki z, z' = delta.

Checked against theory, not against this code's printed numbers:
- on the exact model (plant = the controller's nominal model, gravity on) the law makes the error
  obey z''' + kv z'' + kp z' + ki z = 0 exactly, whose solution from a step in z is a closed form;
- at a rest with zero error the integral term M' ki z equals the G of eq. (17), which the test
  computes independently from the plant's and the model's gravity (the partition map of G), and
  the paper's two-stage procedure (18)-(19) run by static solves converges to it;
- anti-windup freezes z while a constraint actuator is at its limit; bad input is refused in one line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from micromacro.control import law
from micromacro.control.controller import ConstraintController, ErrorGains
from micromacro.exceptions import ControlError, ScenarioError
from micromacro.simulation.equilibrium import augmented_equilibrium, closed_loop_equilibrium
from micromacro.simulation.integrate import initial_state, simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario, models_dir

TAU = 0.1  # [s] the shipped triple pole of fig6[ab]-integral


def _integral(controller: ConstraintController, tau: float = TAU) -> ConstraintController:
    kp, kv, ki = law.triple_pole_gains(tau)
    cfg = controller.config.replace(error_gains=ErrorGains(kp=kp, kv=kv), integral_gain=ki)
    return ConstraintController(controller.nominal, controller.path, cfg, reference=controller.reference)


@pytest.fixture(scope="module")
def fig6a() -> tuple:
    sc = Scenario.load("fig6a-integral")
    plant, nominal, controller = sc.build()
    return plant, nominal, controller


def test_triple_pole_gains_place_three_poles_at_minus_one_over_tau() -> None:
    kp, kv, ki = law.triple_pole_gains(0.2)
    roots = np.roots([1.0, kv, kp, ki])
    assert np.allclose(roots, -5.0, atol=1e-4)  # a triple root is ill-conditioned: 1e-4 of 5


def test_exact_model_follows_the_designed_third_order_dynamics(fig6a: tuple) -> None:
    """Plant = nominal model with gravity: from the rest state (zero error) with a step z0 in the
    integrator, z(t) = z0 (1 + a t + a^2 t^2 / 2) e^{-a t} and delta = z' = -z0 a^3 t^2 e^{-a t} / 2
    (a = 1 / tau), during the motion (the macro arm moves from t = 0)."""
    _, nominal, controller = fig6a
    x0 = initial_state(nominal, controller)
    n, p = nominal.nq, controller.p
    assert np.abs(x0[2 * n :]).max() < 1e-9  # exact model: no integral term needed at rest
    z0 = np.array([2e-4, -3e-4])  # [m s]
    x0[2 * n :] += z0
    r = simulate(nominal, controller, t_final=2.0, x0=x0, rtol=1e-9, atol=(1e-12, 1e-10), output_dt=0.01)
    a = 1.0 / TAU
    t = r.t[:, None]
    expected = -z0 * a**3 * t**2 * np.exp(-a * t) / 2.0
    assert np.abs(r.delta).max() > 1e-4  # the step is seen: peak 2 z0 a e^-2 (~1e-4 m)
    assert np.abs(r.delta - expected).max() < 1e-6
    z = np.array(r.metadata["controller_states"]["values"])[:, :p]
    assert np.abs(z - z0 * (1 + a * t + (a * t) ** 2 / 2) * np.exp(-a * t)).max() < 1e-8


def _g_of_mismatch(plant, controller: ConstraintController, q: np.ndarray) -> np.ndarray:
    """The G of (17) that cancels the plant/model mismatch at rest in q, from the eqs. directly:
    f = h_plant(q, 0) - h_nom(q, 0) (gravity and stiffness), G = M2 Mtilde^-1 [f1 - B12 B22^-1 f2; 0] - f2."""
    nom = controller.nominal
    zero = np.zeros(nom.nq)
    f = plant.nonlinear_effects(q, zero) - nom.nonlinear_effects(q, zero)
    m = nom.mass_matrix(q)
    r1, r2 = controller.r1, controller.r2
    a_rows = nom.end_effector_jacobian(q)[controller.ax]
    mtilde = np.vstack([m[r1] - controller.B12_B22inv @ m[r2], a_rows])
    rhs = np.concatenate([f[r1] - controller.B12_B22inv @ f[r2], np.zeros(controller.p)])
    return m[r2] @ np.linalg.solve(mtilde, rhs) - f[r2]


@pytest.mark.parametrize("case", ["fig6a-integral", "fig6b-integral"])
def test_integral_term_at_rest_is_the_papers_G(case: str) -> None:
    """At the final rest: delta = 0 and M' ki z = G (17), the G computed independently from the
    mismatch; the paper's (18)-(19) (by static solves, the direct computation of its rest errors)
    lands within the residual its G2 loop leaves, M' kp |delta_ss2|."""
    plant, _, controller = Scenario.load(case).build()
    q, extra, delta = augmented_equilibrium(plant, controller)
    assert np.abs(delta).max() < 1e-9
    m_prime = controller.effective_inertia(q)
    g_int = m_prime @ (controller.ki * extra[: controller.p])
    g_exact = _g_of_mismatch(plant, controller, q)
    assert np.abs(g_int - g_exact).max() < 1e-6 * np.abs(g_exact).max()
    # the paper's procedure on the (14) loop with its kp, kv (fig6a / fig6b's gains)
    base = ConstraintController(
        controller.nominal,
        controller.path,
        controller.config.replace(error_gains=ErrorGains(kp=100.0, kv=20.0), integral_gain=None),
    )
    q1, d_st = closed_loop_equilibrium(plant, base)
    g1 = base.effective_inertia(q1) @ (base.gains.kp * d_st)  # (18)
    q2, d_ss = closed_loop_equilibrium(plant, base.with_G(g1), q_guess=q1)
    g2 = g1 + base.effective_inertia(q2) @ (base.gains.kp * d_ss)  # (19)
    q3, d_final = closed_loop_equilibrium(plant, base.with_G(g2), q_guess=q2)
    residual = np.abs(base.effective_inertia(q3)).max() * base.gains.kp * np.abs(d_final).sum()
    assert np.abs(g_int - g2).max() <= 2.0 * residual + 1e-9


def test_anti_windup_freezes_the_integrator_while_a_constraint_actuator_saturates(fig6a: tuple) -> None:
    plant, nominal, controller = fig6a
    x = initial_state(plant, controller)
    n = plant.nq
    loop = ClosedLoop(plant, controller, controller.path)
    x_off = x.copy()
    x_off[0] += 0.01  # 10 mrad on joint 1: a path error of about 2 cm
    free = loop.evaluate(0.0, x_off, diagnose=False)
    assert np.allclose(free[2 * n :], loop.delta) and np.abs(loop.delta).max() > 1e-3
    c_peak = np.abs(loop.C).max()
    limits = np.full(len(controller.torque_limits), math.inf)
    limits[controller.c_idx] = 0.5 * c_peak  # the larger C is clamped
    cfg = controller.config.replace(torque_limits=tuple(limits))
    limited = ConstraintController(nominal, controller.path, cfg, reference=controller.reference)
    sat = ClosedLoop(plant, limited, limited.path)
    out = sat.evaluate(0.0, x_off, diagnose=False)
    assert np.abs(sat.C).max() == pytest.approx(0.5 * c_peak)
    assert np.all(out[2 * n :] == 0.0)  # conditional integration: z frozen
    z = np.zeros(2)
    law.integral_rate(np.array([1e-3, 2e-3]), np.array([1.0, -3.0]), np.array([5.0, 3.0]), z)
    assert np.all(z == 0.0)
    law.integral_rate(np.array([1e-3, 2e-3]), np.array([1.0, -2.9]), np.array([5.0, 3.0]), z)
    assert np.all(z == np.array([1e-3, 2e-3]))


def test_off_the_plain_loop_keeps_its_state_layout(fig6a: tuple) -> None:
    plant, nominal, controller = fig6a
    plain = ConstraintController(
        nominal, controller.path, controller.config.replace(integral_gain=None), reference=controller.reference
    )
    loop = ClosedLoop(plant, plain, plain.path)
    assert loop.size == 2 * plant.nq and loop.rest_extra.size == 0
    assert ClosedLoop(plant, controller, controller.path).size == 2 * plant.nq + controller.p


def _scenario(tmp_path: Path, controller: str, compensation: str = "integral") -> Scenario:
    text = (models_dir() / "fig6a-integral.toml").read_text()
    text = text.replace('compensation = "integral"', f'compensation = "{compensation}"')
    text = text.replace("integral_time_constant = 0.1", controller)
    path = tmp_path / "case.toml"
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{models_dir() / "micro_macro_4link.urdf"}"')
    path.write_text(text)
    return Scenario.load(str(path))


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("kp = 300.0\nkv = 30.0\nki = 0.0", "[controller] ki"),
        ("kp = 300.0\nkv = 30.0\nki = -5.0", "[controller] ki"),
        ("integral_time_constant = 0.0", "[controller] integral_time_constant"),
        ("integral_time_constant = 0.1\nkp = 300.0", "integral_time_constant"),
    ],
)
def test_bad_integral_settings_are_refused_in_one_line(tmp_path: Path, line: str, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        _scenario(tmp_path, line)
    assert key in str(e.value) and "\n" not in str(e.value)


def test_integral_keys_need_the_integral_compensation(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r'\[controller\] ki needs compensation = "integral"'):
        _scenario(tmp_path, "ki = 100.0", compensation="none")


def test_integral_gain_setting_is_checked() -> None:
    from micromacro.control.config import ControllerConfig

    with pytest.raises(ControlError, match="integral_gain"):
        ControllerConfig().replace(integral_gain=-1.0)
    with pytest.raises(ControlError, match="rate_hz"):
        ControllerConfig().replace(integral_gain=10.0, rate_hz=1000.0)


def test_old_methods_report_maneuvers_and_start_error_and_compare_reads_them() -> None:
    """fig4a (no compensation, gravity on): one maneuver, the rest error at t = 0 is the error the
    run starts with; the comparison's row reads the same run (settle time by its definition)."""
    from micromacro.studies import comparison
    from micromacro.studies.scenarios import run

    o = run("fig4a", check_static=False)
    assert o.status == "ok", o.message
    r = o.result
    assert o.summary["maneuvers"] == 1 == len(o.runs)
    i0 = int(np.argmin(np.abs(r.t)))
    assert r.t[i0] == 0.0 and o.summary["start_error_m"] == pytest.approx(float(r.error[i0]))
    assert o.summary["start_error_m"] > 1e-3  # uncompensated under gravity: a visible rest error
    row = comparison.metrics(o)
    settle = row["settle_time_s"]
    assert math.isnan(settle)  # fig4a never comes below 1e-4 m: its rest error stays
    assert row["peak_motion_error_m"] <= o.summary["peak_error_m"]
    assert "| fig4a |" in comparison.table([row])


def test_settle_time_is_the_last_crossing_below_the_tolerance() -> None:
    from micromacro.studies.comparison import settle_time

    class R:
        t = np.array([-1.0, 0.0, 1.0, 2.0, 3.0, 4.0])
        error = np.array([5e-4, 5e-5, 5e-5, 2e-4, 1e-5, 1e-6])

    assert settle_time(R()) == 3.0  # type: ignore[arg-type]  # above at t = 2 s, below from 3 s on
    R.error = np.array([5e-4, 5e-5, 5e-5, 5e-5, 1e-5, 1e-6])
    assert settle_time(R()) == 0.0  # type: ignore[arg-type]  # below from t = 0 (the rest before does not count)
    R.error = np.array([5e-4, 5e-5, 5e-5, 5e-5, 1e-5, 2e-4])
    assert math.isnan(settle_time(R()))  # type: ignore[arg-type]


def test_compare_sweep_counts_the_points_reaching_the_tolerance(capsys: pytest.CaptureFixture[str]) -> None:
    """``micromacro compare --sweep docs/sweep-fig6a docs/sweep-fig6a-integral`` (docs/compensation.md):
    the fractions, on the shared points, against a count of the tables done here with pandas."""
    import json
    import os

    import pandas as pd

    from micromacro.cli import main
    from micromacro.exceptions import ParameterError
    from micromacro.studies.comparison import sweep_fractions

    repo = Path(__file__).resolve().parents[1]
    cwd = os.getcwd()
    os.chdir(repo)
    try:
        assert main(["compare", "--sweep", "docs/sweep-fig6a", "docs/sweep-fig6a-integral", "--json"]) == 0
    finally:
        os.chdir(cwd)
    got = {s["sweep"]: s for s in json.loads(capsys.readouterr().out)["sweeps"]}
    tables = {d: pd.read_parquet(repo / d / "sweep.parquet") for d in ("docs/sweep-fig6a", "docs/sweep-fig6a-integral")}
    keys = [set(zip(t.payload_mass.round(9), t.link1_length.round(9), strict=True)) for t in tables.values()]
    shared = keys[0] & keys[1]
    for d, t in tables.items():
        on = [
            (round(m, 9), round(length, 9)) in shared for m, length in zip(t.payload_mass, t.link1_length, strict=True)
        ]
        t = t[on]
        reached = int(((t.status == "ok") & (t.final_error_m < 1e-4)).sum())
        assert got[d]["points"] == len(shared) and got[d]["reached"] == reached
        assert got[d]["fraction"] == pytest.approx(reached / len(shared))
    with pytest.raises(ParameterError, match=r"no sweep\.parquet") as e:
        sweep_fractions([str(repo / "docs")])
    assert "\n" not in str(e.value)
