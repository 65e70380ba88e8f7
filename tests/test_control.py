"""The controller and the paper's claims (issue 3), each against theory or an independent computation.

- Exact model: the path error follows the designed dynamics delta'' + kv delta' + kp delta = 0 (14),
  compared with its closed-form solution.
- Uncertain model: the paper's claims on Figs. 3-6, asserted on the shipped scenarios; the
  simulated rest error is compared with the closed loop's static equilibrium (a nonlinear solve,
  no simulation).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import PAPER_URDF

import micromacro as mm
from micromacro.cli import main
from micromacro.control import ConstraintController, ControllerConfig, ErrorGains, MacroGains
from micromacro.control.paths import ArcPath, LinePath
from micromacro.results.result import SimulationResult
from micromacro.simulation.integrate import initial_state, simulate
from micromacro.studies.compensation import run_to_rest
from micromacro.studies.scenarios import PAPER_CASES, Scenario, run


def closed_form(t: np.ndarray, d0: np.ndarray, v0: np.ndarray, kp: float, kv: float) -> np.ndarray:
    """Solution of delta'' + kv delta' + kp delta = 0 from delta(0) = d0, delta'(0) = v0."""
    disc = kv * kv - 4.0 * kp
    t = t[:, None]
    if abs(disc) < 1e-12:
        r = -kv / 2.0
        return (d0 + (v0 - r * d0) * t) * np.exp(r * t)
    if disc > 0:
        r1, r2 = (-kv + math.sqrt(disc)) / 2.0, (-kv - math.sqrt(disc)) / 2.0
        a = (v0 - r2 * d0) / (r1 - r2)
        return a * np.exp(r1 * t) + (d0 - a) * np.exp(r2 * t)
    a, w = -kv / 2.0, math.sqrt(-disc) / 2.0
    return np.exp(a * t) * (d0 * np.cos(w * t) + (v0 - a * d0) / w * np.sin(w * t))


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize(
    ("gains", "measurement"),
    [((100.0, 20.0), "endpoint"), ((64.0, 10.0), "nominal-kinematics"), ((25.0, 12.0), "endpoint")],
)
def test_exact_model_error_follows_designed_dynamics(gravity, gains, measurement):
    """Plant identical to the controller's model, started off the path at rest: delta(t) equals
    the closed-form solution of (14) to 1e-6 m, during and after the motion."""
    robot = mm.load_robot(PAPER_URDF, gravity=gravity)
    path = ArcPath(w=(0.2 if gravity else 0.5) * math.pi)
    cfg = ControllerConfig(error_gains=ErrorGains(*gains), measurement=measurement)
    ctrl = ConstraintController(robot, path, cfg)
    q0 = ctrl.reference.configuration(0.0)
    if gravity:
        q0 = robot.static_equilibrium(q0)
    q0[2] += 0.03  # [rad] joint3 off its reference: the end-effector starts ~1 cm off the path
    q0[3] -= 0.02
    x0 = np.concatenate([q0, np.zeros(robot.nq)])
    res = simulate(robot, ctrl, t_final=path.motion_time + 1.0, x0=x0, rtol=1e-9, atol=(1e-11, 1e-8), output_dt=0.02)
    d0 = res.delta[0]
    assert np.linalg.norm(d0) > 5e-3  # really off the path
    expected = closed_form(res.t, d0, res.ddelta[0], *gains)
    assert np.abs(res.delta - expected).max() < 1e-6
    assert res.macro_deviation.max() > 0.02  # while the macro arm really deflects [m]


@pytest.fixture(scope="module")
def outcomes(paper_outcome):
    """Every paper case, run once for the test session (tests/shared_runs.py)."""
    return {case: paper_outcome(case) for case in PAPER_CASES}


def test_nominal_stays_on_path_while_macro_deviates(outcomes):
    o = outcomes["nominal"]
    assert o.status == "ok"
    assert o.summary["peak_error_m"] < 1e-6
    assert o.summary["peak_macro_deviation_m"] > 0.1  # visibly [m]


@pytest.mark.parametrize("case", ["fig3a", "fig3b"])
def test_fig3_error_much_smaller_than_macro_deviation(outcomes, case):
    """Peak end-effector error during the motion at least 10x smaller than the macro-tip deviation."""
    o = outcomes[case]
    assert o.status == "ok", o.message
    res = o.result
    moving = res.t <= math.pi / res.metadata["path"]["w"]
    peak_error = res.error[moving].max()
    peak_dev = res.macro_deviation[moving].max()
    assert peak_error > 0  # uncertainty leaves a transient error
    assert peak_error * 10 <= peak_dev


@pytest.mark.parametrize("letter", ["a", "b"])
def test_gravity_compensation_claims(outcomes, letter):
    """Fig. 4: clearly non-zero rest error; Fig. 5: below 10% of Fig. 4, still non-zero; Fig. 6:
    below 1% of Fig. 4 and below a fifth of Fig. 5."""
    f4, f5, f6 = (outcomes[f"fig{k}{letter}"].summary["final_error_m"] for k in (4, 5, 6))
    assert f4 > 5e-3  # [m]
    assert 0 < f5 < 0.1 * f4 and f5 > 1e-5
    assert f6 < 0.01 * f4 and f6 < f5 / 5


@pytest.mark.parametrize("case", [c for c in PAPER_CASES if c != "fig3-paper-speed"])
def test_rest_error_equals_static_equilibrium(outcomes, case):
    """Simulated rest error at the final point = the closed-loop static equilibrium's, to 1e-6 m."""
    o = outcomes[case]
    assert o.status == "ok", o.message
    assert o.summary["rest_mismatch_m"] < 1e-6
    assert abs(o.summary["final_error_m"] - o.summary["static_final_error_m"]) < 1e-6


@pytest.mark.parametrize("case", [c for c in PAPER_CASES if c != "fig3-paper-speed"])
def test_micro_arm_stays_in_reach_and_away_from_singularity(outcomes, case):
    res = outcomes[case].result
    assert res.reach_fraction.max() < 0.9
    # the C actuators' end-effector mobility stays far from zero: sigma_min(Mtilde) stays above
    # a third of its value at the start
    assert res.mtilde_sigma_min.min() > res.mtilde_sigma_min[0] / 3


def test_compensated_cases_report_both_measurements(outcomes):
    for case in ("fig6a", "fig6b"):
        comp = outcomes[case].result.metadata["compensation"]
        assert np.linalg.norm(comp["delta_st"]) > np.linalg.norm(comp["delta_ss"]) > 0
        assert outcomes[case].summary["delta_st_m"] == pytest.approx(
            outcomes[f"fig4{case[-1]}"].summary["final_error_m"]
        )
    assert "delta_ss_m" not in outcomes["fig5a"].summary


def test_paper_speed_is_infeasible_with_a_clear_message(outcomes):
    o = outcomes["fig3-paper-speed"]
    assert o.status == "infeasible"
    assert "reach" in o.message and "joint4" in o.message and "t = 0." in o.message
    with pytest.raises(mm.OutOfReach) as err:
        plant, _, ctrl = Scenario.load("fig3-paper-speed").build()
        simulate(plant, ctrl, t_final=2.0)
    assert err.value.time < 0.5 and err.value.joint == "joint4"  # during the first half second [s]


def test_gains_move_the_error_ratio():
    """Larger kp, smaller tracking error under the same uncertainty (fig3a settings, first 2 s)."""
    peaks = []
    for kp in (25.0, 100.0, 400.0):
        sc = Scenario.load("fig3a").with_values({"kp": kp, "kv": 2 * math.sqrt(kp)})
        plant, _, ctrl = sc.build()
        peaks.append(simulate(plant, ctrl, t_final=2.0).error.max())
    assert peaks[0] > peaks[1] > peaks[2]


# ------------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def robot_nog():
    return mm.load_robot(PAPER_URDF, gravity=False)


def test_path_outside_workspace(robot_nog):
    with pytest.raises(mm.PathError, match="outside the workspace"):
        ConstraintController(robot_nog, ArcPath(radius=3.2))


def test_singular_partition_wrong_count(robot_nog):
    with pytest.raises(mm.SingularPartition, match="choose exactly 2"):
        ConstraintController(
            robot_nog, ArcPath(w=0.5 * math.pi), ControllerConfig(constraint_joints=("joint4",), micro_angles=(0.5,))
        )


def test_singular_partition_micro_arm_straight(robot_nog):
    """Micro links folded straight: Mtilde is singular, the micro arm cannot move the end-effector
    along the arm."""
    with pytest.raises(mm.SingularPartition):
        ConstraintController(robot_nog, ArcPath(w=0.5 * math.pi), ControllerConfig(micro_angles=(0.0, 0.0)))


def test_unknown_constraint_joint(robot_nog):
    with pytest.raises(mm.ControlError, match=r"joint9.*actuated: joint1, joint2, joint3, joint4"):
        ConstraintController(robot_nog, ArcPath(), ControllerConfig(constraint_joints=("joint3", "joint9")))


@pytest.mark.parametrize(
    ("make", "match"),
    [(lambda: ErrorGains(kp=0.0), "kp"), (lambda: ErrorGains(kv=-1.0), "kv"), (lambda: MacroGains(kd=0.0), "kd")],
)
def test_non_positive_gains(make, match):
    with pytest.raises(mm.ControlError, match=match):
        make()


def test_bad_paths():
    with pytest.raises(mm.PathError, match="w must be > 0"):
        ArcPath(w=0.0)
    with pytest.raises(mm.PathError, match="radius"):
        ArcPath(radius=-1.0)
    with pytest.raises(mm.PathError, match="w must be > 0"):
        LinePath((0, 0, 0), (1, 0, 0), w=-1.0)


def test_unknown_case_name(capsys):
    with pytest.raises(mm.ScenarioError, match=r"unknown case 'fig9'.*fig3a"):
        Scenario.load("fig9")
    assert main(["reproduce", "fig9", "--out", "/tmp/unused-micromacro"]) == 2
    assert "unknown case 'fig9'" in capsys.readouterr().err


def test_result_files(tmp_path, outcomes):
    res = outcomes["fig3a"].result
    path = res.save(tmp_path / "r.npz")
    back = SimulationResult.load(path)
    np.testing.assert_array_equal(back.q, res.q)
    assert back.metadata["controller"] == json.loads(json.dumps(res.metadata["controller"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.npz"]  # no temporary left
    with pytest.raises(mm.ResultFileError, match="not found"):
        SimulationResult.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(mm.ResultFileError, match="corrupt"):
        SimulationResult.load(bad)


def test_path_derivatives_are_consistent():
    """Analytic velocity and acceleration of eq. (20) against central differences of position."""
    for path in (ArcPath(w=0.5 * math.pi), LinePath((2.0, 0.0, 0.0), (1.5, 1.0, 0.0), w=0.5 * math.pi)):
        for t in np.linspace(0.05, path.motion_time - 0.05, 9):
            h = 1e-5
            dp = (path.position(t + h) - path.position(t - h)) / (2 * h)
            ddp = (path.velocity(t + h) - path.velocity(t - h)) / (2 * h)
            np.testing.assert_allclose(path.velocity(t), dp, atol=1e-8)
            np.testing.assert_allclose(path.acceleration(t), ddp, atol=1e-7)
        np.testing.assert_array_equal(path.velocity(path.motion_time + 1), 0.0)


def test_reproduce_cli_json(tmp_path, capsys):
    assert main(["reproduce", "fig3-paper-speed", "fig3b", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)["cases"]
    assert report["fig3-paper-speed"]["status"] == "infeasible"
    entry = report["fig3b"]
    for key in ("peak_error_m", "final_error_m", "peak_macro_deviation_m", "min_Mtilde_singular_value", "wall_s"):
        assert isinstance(entry[key], float)
    assert (tmp_path / "fig3b.npz").is_file() and (tmp_path / "fig3b.png").stat().st_size > 10_000


def test_budget_exceeded_says_when_and_where(robot_nog):
    """A non-stiff method on this stiff loop runs out of its evaluation budget: the error names
    the time and the state."""
    ctrl = ConstraintController(robot_nog, ArcPath(w=0.5 * math.pi))
    with pytest.raises(
        mm.SimulationError, match=r"budget of 3000 .* RK45 .* at t = 0\.\d+ s in state q = \[joint1="
    ) as err:
        simulate(robot_nog, ctrl, t_final=2.0, method="RK45", max_evaluations=3000)
    assert 0 < err.value.time < 2.0 and err.value.state.shape == (12,)


def test_expand_command_writes_a_loadable_urdf(tmp_path, capsys):
    import pinocchio as pin

    out = tmp_path / "expanded.urdf"
    assert main(["expand", str(PAPER_URDF), "-o", str(out), "--segments", "4"]) == 0
    assert "joints (4 rigid, 10 virtual)" in capsys.readouterr().out
    model = pin.buildModelFromUrdf(str(out))  # mimic tags: 1 independent virtual joint per link
    assert model.njoints - 1 == 14 and "<mimic" in out.read_text()


def test_scenario_files_refuse_unknown_keys(tmp_path):
    """A typo in a scenario file is an error naming the key, its section and the valid keys."""
    source = Scenario.load("fig3a").source
    text = source.read_text()
    (tmp_path / "micro_macro_4link.urdf").write_text((source.parent / "micro_macro_4link.urdf").read_text())
    bad = tmp_path / "typo.toml"
    bad.write_text(text.replace("kv = ", "kvv = ", 1))
    with pytest.raises(mm.ScenarioError, match=r"unknown key\(s\) 'kvv' in \[controller\]; valid: kp, kv, "):
        Scenario.load(bad)
    bad.write_text("compensaton = 'none'\n" + text)
    with pytest.raises(mm.ScenarioError, match=r"unknown key 'compensaton'; valid: name, .*compensation.*\[rest\]"):
        Scenario.load(bad)
    bad.write_text("rest = 3\n" + text.split("[rest]")[0])
    with pytest.raises(mm.ScenarioError, match=r"'rest' must be a \[rest\] section"):
        Scenario.load(bad)


def test_a_run_that_never_comes_to_rest_is_unsettled():
    """run_to_rest gives up after max_settle with NotAtRest; the scenario's status says so
    (not 'diverged': the integration itself is fine)."""
    sc = Scenario.load("fig3a")
    data = {**sc.data, "rest": {"settle": 0.25, "max_settle": 0.4, "velocity": 1e-12}}
    out = run(Scenario(name="fig3a-impatient", data=data, source=sc.source), check_static=False)
    assert out.status == "unsettled", out.message
    assert "not at rest 0 s after the motion" in out.message
    with pytest.raises(mm.NotAtRest, match="raise max_settle"):
        run_to_rest(*sc.build()[::2], settle=0.25, max_settle=0.4, rest_velocity=1e-12)


def test_rest_state_of_a_longer_link_is_found():
    """fig6a with link 1 10 % longer and an 11 kg payload has a rest state at the start (the
    static solve's iterates pass beyond the micro arm's reach on the way, which must not stop it)."""
    sc = Scenario.load("fig6a").with_values({"payload_mass": 11.0, "link1_length": 1.1})
    plant, _, ctrl = sc.build()
    x0 = initial_state(plant, ctrl)
    assert np.all(np.isfinite(x0))
    assert ctrl.reach_fraction(0.0, x0[: plant.nq]) < ctrl.config.reach_ratio


def test_package_functions_stay_functions_after_their_modules_load():
    """mm.simulate and friends are the functions, also once every submodule is imported (a
    submodule named like a function would replace it on the package)."""
    import importlib

    for module in (
        "simulation",
        "studies.sweep",
        "studies.compensation",
        "studies.scenarios",
        "control",
        "control.paths",
        "results",
    ):
        importlib.import_module(f"micromacro.{module}")
    for name in ("simulate", "sweep", "compensate", "closed_loop_equilibrium", "run_scenario"):
        assert callable(getattr(mm, name)) and not isinstance(getattr(mm, name), type(mm)), name


def test_figure_shows_the_plane_of_the_motion(outcomes, tmp_path):
    """The planar arm is drawn in x-y; the same motion turned into the y-z plane is drawn in y-z.
    The PNG is written whole (its signature and IEND chunk) and a failed write leaves nothing."""
    import dataclasses

    from micromacro.results.plots import plot_result, view_plane

    res = outcomes["fig3a"].result
    assert view_plane(res) == (0, 1)
    roll = {k: np.roll(getattr(res, k), 1, axis=1) for k in ("ee", "desired", "macro_tip", "macro_tip_rigid")}
    turned = dataclasses.replace(res, reference_macro_tip=np.roll(res.reference_macro_tip, 1, axis=1), **roll)
    assert view_plane(turned) == (1, 2)
    png = plot_result(turned, tmp_path / "turned.png", title="turned").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and png.rstrip().endswith(b"IEND\xaeB`\x82")
    (tmp_path / "a-file").write_text("")
    before = sorted(tmp_path.iterdir())
    with pytest.raises(OSError):
        plot_result(res, tmp_path / "a-file" / "x.png")  # the parent is a file
    assert sorted(tmp_path.iterdir()) == before


def test_controller_config_is_frozen_validated_and_round_trips():
    """ControllerConfig is frozen; from_dict validates (unknown keys, gains) and normalises the
    sequences to tuples; to_dict / from_dict round-trip; replace() validates as from_dict does."""
    import dataclasses

    cfg = ControllerConfig.from_dict(
        {"constraint_joints": ["joint3", "joint4"], "axes": [0, 1], "G": [1.0, -2.0], "error_gains": {"kp": 64.0}}
    )
    assert cfg.constraint_joints == ("joint3", "joint4") and cfg.axes == (0, 1) and cfg.G == (1.0, -2.0)
    assert cfg.error_gains == ErrorGains(kp=64.0) and cfg.macro_gains == MacroGains()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.axes = (0,)  # type: ignore[misc]
    assert ControllerConfig.from_dict(cfg.to_dict()) == cfg
    assert ControllerConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.replace(micro_angles=[0.1, 0.2], measurement="nominal-kinematics").micro_angles == (0.1, 0.2)
    assert cfg.replace(G=None).G is None and cfg.G == (1.0, -2.0)
    with pytest.raises(mm.ControlError, match="unknown controller setting 'kpp'"):
        ControllerConfig.from_dict({"kpp": 1.0})
    with pytest.raises(mm.ControlError, match="unknown controller setting 'axis'"):
        cfg.replace(axis=(0,))
    with pytest.raises(mm.ControlError, match="gain kv must be > 0"):
        ControllerConfig.from_dict({"error_gains": {"kp": 1.0, "kv": -1.0}})


def test_paths_print_in_user_units_rounded():
    """``micromacro run`` prints the scenario's path: degrees, multiples of pi, rounded points (no
    raw float repr such as 0.7853981633974483)."""
    arc = str(ArcPath(radius=2.25, theta_f=math.pi / 4, w=0.5 * math.pi, centre=(0.1, 0.0, 0.0)))
    assert arc == "arc of radius 2.25 m through 45 deg from 0 deg about (0.1, 0, 0) m, w = 0.5 pi rad/s (2 s)"
    line = str(LinePath((0.762677355232601, -0.0244759, 0.3794), (0.6626773552326011, 0.1255, 0.4794), w=0.2 * math.pi))
    assert line.startswith("line from (0.7627, -0.0245, 0.3794) to (0.6627, 0.1255, 0.4794) m")
    assert "w = 0.2 pi rad/s (5 s)" in line and "000000" not in line
