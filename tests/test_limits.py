"""The actuators' torque limits: tau = [U; C] clamped after the law (:func:`micromacro.control.law.saturate`),
in the compiled loop and the public ``ConstraintController.torques`` alike, the records of the time
at the limits, and the ``[limits]`` section of a scenario.

fig6a, unlimited, to motion_time + 1 s: peaks of about 775, 336, 49 and 24 N m (joint1..joint4), the
holding torque at rest 738 N m on joint1: a limit below the rest torque leaves no rest state, so the
binding limits here sit between the rest and the peak torques.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import oracle
import pytest

from micromacro.control.config import ControllerConfig
from micromacro.control.controller import ConstraintController
from micromacro.exceptions import ControlError, ScenarioError
from micromacro.model.robot import FlexibleRobot
from micromacro.model.urdf import parse_urdf
from micromacro.results.result import SimulationResult
from micromacro.simulation.integrate import simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario, models_dir

INF = math.inf
BINDING = (765.0, INF, 47.0, INF)  # [N m] joint1 and joint3 below their unlimited peaks, above their rest torques
FAR = (1e6, 1e6, 1e6, 1e6)  # [N m] far beyond any torque of the run
REL = 1e-9  # relative tolerance of "at or below the limit"


@dataclasses.dataclass
class Fig6a:
    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController
    t_final: float

    def limited(self, limits: tuple[float, ...] | None) -> ConstraintController:
        c = self.controller
        return ConstraintController(self.nominal, c.path, c.config.replace(torque_limits=limits), reference=c.reference)

    def run(self, limits: tuple[float, ...] | None) -> SimulationResult:
        return simulate(self.plant, self.limited(limits), t_final=self.t_final)


@pytest.fixture(scope="module")
def fig6a() -> Fig6a:
    plant, nominal, controller = Scenario.load("fig6a").build()
    return Fig6a(plant, nominal, controller, controller.path.motion_time + 1.0)


@pytest.fixture(scope="module")
def unlimited(fig6a: Fig6a) -> SimulationResult:
    return fig6a.run(None)


def _tau(ctrl: ConstraintController, r: SimulationResult) -> np.ndarray:
    return ctrl.actuator_torques_series(r.U, r.C)


def test_binding_limit_holds_and_is_recorded(fig6a: Fig6a, unlimited: SimulationResult) -> None:
    """Limits below the unlimited peaks: the recorded (applied) torques never exceed them, the
    limited actuators reach them, and the recorded time at the limit is the count of samples at
    the limit times the output step (within one step)."""
    peaks = np.array(unlimited.metadata["torque"]["peak"])  # type: ignore[index]
    limits = np.array(BINDING)
    assert np.all(limits[np.isfinite(limits)] < peaks[np.isfinite(limits)])  # the limits bind
    r = fig6a.run(BINDING)
    tau = _tau(fig6a.controller, r)
    assert np.all(np.abs(tau) <= limits * (1 + REL))
    rec = r.metadata["torque"]
    dt = float(r.t[1] - r.t[0])
    motion = (r.t >= 0.0) & (r.t <= fig6a.controller.path.motion_time)
    for j, lim in enumerate(BINDING):
        if math.isinf(lim):
            assert rec["limit"][j] is None and rec["saturated_s"][j] is None  # type: ignore[index]
            assert rec["saturated_fraction"][j] is None  # type: ignore[index]
            continue
        at = np.abs(tau[:, j]) >= lim * (1 - REL)
        assert rec["limit"][j] == lim and rec["peak"][j] == pytest.approx(lim, rel=REL)  # type: ignore[index]
        assert at.sum() > 5  # held at the limit for a while, not one sample
        assert abs(rec["saturated_s"][j] - at.sum() * dt) <= dt  # type: ignore[index]
        assert rec["saturated_fraction"][j] == pytest.approx(at[motion].sum() / motion.sum(), abs=1.0 / motion.sum())  # type: ignore[index]
    s = r.summary()
    assert s["peak_torque"] == rec["peak"] and s["saturated_fraction"] == rec["saturated_fraction"]  # type: ignore[index]


def test_far_limit_is_bit_identical(fig6a: Fig6a, unlimited: SimulationResult) -> None:
    """Limits far beyond every torque leave the run unchanged bit for bit (q, U, C)."""
    r = fig6a.run(FAR)
    for name in ("q", "v", "U", "C"):
        assert np.array_equal(getattr(r, name), getattr(unlimited, name)), name
    assert r.metadata["torque"]["saturated_s"] == [0.0] * 4  # type: ignore[index]
    assert unlimited.metadata["torque"]["saturated_fraction"] is None  # type: ignore[index]
    assert unlimited.summary()["saturated_fraction"] is None
    assert len(unlimited.summary()["peak_torque"]) == 4  # type: ignore[arg-type]


def test_public_torques_clamp_as_the_loop(fig6a: Fig6a, unlimited: SimulationResult) -> None:
    """ConstraintController.torques, the compiled loop's U, C and the numpy oracle (np.clip) agree
    on states of the unlimited run where the limits bind."""
    ctrl = fig6a.limited((700.0, 300.0, 40.0, 20.0))
    loop = ClosedLoop(fig6a.plant, ctrl, ctrl.path)
    n, lim = loop.n, ctrl.torque_limits
    clamped = 0
    for i in range(0, len(unlimited.t), 37):
        t, x = float(unlimited.t[i]), np.concatenate([unlimited.q[i], unlimited.v[i]])
        loop.evaluate(t, x, diagnose=False)
        delta, ddelta = oracle.measure(loop, t, x[:n], x[n:])
        tau, u, c, _ = ctrl.torques(t, x[:n], x[n:], delta, ddelta)
        tau_ref, u_ref, c_ref, _ = oracle.torques(ctrl, t, x[:n], x[n:], delta, ddelta)
        assert np.all(np.abs(tau) <= lim)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.concatenate([u, c]), np.concatenate([u_ref, c_ref]), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.concatenate([loop.U, loop.C]), np.concatenate([u, c]), rtol=1e-9, atol=1e-9)
        clamped += int(np.sum(np.abs(tau) == lim))
    assert clamped > 0  # some samples really were clamped


def _scenario(tmp_path: Path, limits: dict[str, object]) -> Scenario:
    data = tomllib.loads((models_dir() / "fig6a.toml").read_text())
    data["limits"] = limits
    return Scenario(name="fig6a-limits", data=data, source=models_dir() / "fig6a.toml")


def test_urdf_limits_of_the_shipped_robot(fig6a: Fig6a, tmp_path: Path) -> None:
    """torque = "urdf" gives the shipped URDF's efforts (read here from the file), times torque_scale."""
    root = parse_urdf(str(models_dir() / "micro_macro_4link.urdf")).getroot()
    efforts = {}
    for joint in root.findall("joint"):
        limit = joint.find("limit")
        if limit is not None:
            efforts[joint.get("name")] = float(limit.get("effort", "nan"))
    want = tuple(efforts[j] for j in fig6a.nominal.actuator_names)
    assert _scenario(tmp_path, {"torque": "urdf"}).torque_limits(fig6a.nominal) == want
    half = _scenario(tmp_path, {"torque": "urdf", "torque_scale": 0.5}).torque_limits(fig6a.nominal)
    assert half == tuple(0.5 * e for e in want)
    assert _scenario(tmp_path, {}).torque_limits(fig6a.nominal) is None
    assert _scenario(tmp_path, {"torque": "none"}).torque_limits(fig6a.nominal) is None
    table = _scenario(tmp_path, {"torque": {"joint3": 40.0}}).torque_limits(fig6a.nominal)
    assert table == (INF, INF, 40.0, INF)


def test_urdf_without_effort_names_the_joint(fig6a: Fig6a, tmp_path: Path) -> None:
    text = (models_dir() / "micro_macro_4link.urdf").read_text().replace('effort="1000"', 'effort="0"')
    robot = tmp_path / "no_effort.urdf"
    robot.write_text(text)
    data = tomllib.loads((models_dir() / "fig6a.toml").read_text())
    data["robot"] = str(robot)
    data["limits"] = {"torque": "urdf"}
    sc = Scenario(name="no-effort", data=data, source=tmp_path / "no-effort.toml")
    with pytest.raises(ScenarioError, match=r"\[limits\] torque.*'joint2'") as err:
        sc.torque_limits(sc.nominal_robot())
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("section", "match"),
    [
        ("torque = {joint1 = -5.0}", r"\[limits\] torque"),
        ("torque = {joint1 = inf}", r"\[limits\] torque"),
        ("torque = {joint1 = nan}", r"\[limits\] torque"),
        ('torque = "sometimes"', r"\[limits\] torque.*none.*urdf"),
        ("torque = 3.0", r"\[limits\] torque"),
        ('torque = "urdf"\ntorque_scale = 0.0', r"\[limits\] torque_scale"),
        ('torque = "urdf"\ntorque_scale = inf', r"\[limits\] torque_scale"),
        ('torque = "urdf"\nhow = 1', r"unknown key.*'how'.*\[limits\]"),
    ],
)
def test_bad_limits_are_one_line_errors(tmp_path: Path, section: str, match: str) -> None:
    """A bad [limits] value is refused when the file is loaded, in one line naming section and key."""
    robot = (models_dir() / "micro_macro_4link.urdf").as_posix()
    text = (models_dir() / "fig6a.toml").read_text().replace('"micro_macro_4link.urdf"', f'"{robot}"')
    path = tmp_path / "bad.toml"
    path.write_text(f"{text}\n[limits]\n{section}\n")
    with pytest.raises(ScenarioError, match=match) as err:
        Scenario.load(str(path))
    assert "\n" not in str(err.value)


def test_unknown_joint_is_named(fig6a: Fig6a, tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"\[limits\] torque names 'elbow'.*valid: joint1") as err:
        _scenario(tmp_path, {"torque": {"elbow": 10.0}}).torque_limits(fig6a.nominal)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "bad", [(-1.0, 1.0, 1.0, 1.0), (0.0, 1.0, 1.0, 1.0), (math.nan, 1.0, 1.0, 1.0), "100", (1.0, True)]
)
def test_config_refuses_bad_limits(bad: object) -> None:
    with pytest.raises(ControlError, match="torque_limits"):
        ControllerConfig().replace(torque_limits=bad)


def test_config_limits_length_and_round_trip(fig6a: Fig6a) -> None:
    cfg = ControllerConfig().replace(torque_limits=(1.0, INF, 2.0, None))
    assert cfg.torque_limits == (1.0, INF, 2.0, INF)
    assert ControllerConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ControlError, match="3 values for 4 actuators"):
        fig6a.limited((1.0, 2.0, 3.0))


def test_torque_scale_is_a_sweep_parameter(fig6a: Fig6a) -> None:
    """with_values(torque_scale=...) scales the [limits] of the case (here the URDF's efforts)."""
    sc = Scenario.load("fig6a")
    assert "torque_scale" in sc.parameter_names
    base = Scenario(name=sc.name, data={**sc.data, "limits": {"torque": "urdf"}}, source=sc.source)
    full = base.torque_limits(fig6a.nominal)
    scaled = base.with_values({"torque_scale": 0.25}).torque_limits(fig6a.nominal)
    assert full is not None and scaled == tuple(0.25 * v for v in full)
    with pytest.raises(ScenarioError, match="torque_scale must be > 0"):
        base.with_values({"torque_scale": -1.0})


def test_torque_panel_names_actuators_and_limits(fig6a: Fig6a, unlimited: SimulationResult, tmp_path: Path) -> None:
    """The figure's torque panel: U's actuators then C's, each with its limit (None: unlimited)."""
    from micromacro.results.plots import plot_result, torque_traces

    r = fig6a.run(BINDING)
    traces = torque_traces(r)
    assert [(name, limit) for name, _, limit in traces] == [
        ("joint1", 765.0),
        ("joint2", None),
        ("joint3", 47.0),
        ("joint4", None),
    ]
    np.testing.assert_array_equal(traces[2][1], r.C[:, 0])  # joint3 is the first C actuator
    assert [limit for _, _, limit in torque_traces(unlimited)] == [None] * 4
    assert plot_result(r, tmp_path / "limited.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ joint position and velocity limits
def _fig3a_with_urdf(tmp_path: Path, replace: tuple[str, str] | None, limits: dict[str, object]) -> Scenario:
    """fig3a on a copy of the shipped URDF (one text replacement), with ``[limits]``."""
    text = (models_dir() / "micro_macro_4link.urdf").read_text()
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    robot = tmp_path / "robot.urdf"
    robot.write_text(text)
    data = tomllib.loads((models_dir() / "fig3a.toml").read_text())
    data["robot"] = str(robot)
    data["limits"] = limits
    return Scenario(name="fig3a-joint-limits", data=data, source=tmp_path / "fig3a-joint-limits.toml")


@pytest.fixture(scope="module")
def fig3a_run() -> SimulationResult:
    plant, _, ctrl = Scenario.load("fig3a").build()
    return simulate(plant, ctrl, t_final=ctrl.path.motion_time + 1.0)


def _tight_joint1(fig3a_run: SimulationResult) -> float:
    """An upper limit [rad] of joint1 that the fig3a motion crosses halfway through its travel."""
    q1 = fig3a_run.q[:, 0]
    assert q1.max() - q1.min() > 0.1  # [rad] joint1 travels
    return float(0.5 * (q1.max() + q1.min())) if q1[-1] > q1[0] else float(q1.min() - 1.0)


def test_joint_limit_violation_names_joint_and_time(fig3a_run: SimulationResult, tmp_path: Path) -> None:
    """The first output sample beyond the URDF's upper limit of joint1, found directly on the trace."""
    from micromacro.studies.scenarios import joint_limit_violations, urdf_joint_limits

    upper = _tight_joint1(fig3a_run)
    old = 'lower="-3.14159" upper="3.14159" effort="2000"'
    sc = _fig3a_with_urdf(tmp_path, (old, f'lower="-3.14159" upper="{upper:.6f}" effort="2000"'), {})
    robot = sc.nominal_robot()
    assert urdf_joint_limits(robot)["joint1"] == (-3.14159, float(f"{upper:.6f}"), 5.0)
    found = joint_limit_violations(robot, fig3a_run, velocities=False)
    i = int(np.flatnonzero(fig3a_run.q[:, 0] > float(f"{upper:.6f}"))[0])
    assert found == [
        {
            "joint": "joint1",
            "kind": "position",
            "time_s": float(fig3a_run.t[i]),
            "value": float(fig3a_run.q[i, 0]),
            "limit": float(f"{upper:.6f}"),
            "run": "",
        }
    ]
    assert fig3a_run.q[i - 1, 0] <= float(f"{upper:.6f}")
    assert joint_limit_violations(robot, fig3a_run, positions=False) == []  # 5 rad/s is never reached


@pytest.mark.parametrize("action", ["warn", "stop"])
def test_position_limits_warn_or_stop(fig3a_run: SimulationResult, tmp_path: Path, action: str) -> None:
    from micromacro.results.status import Status
    from micromacro.studies.scenarios import HARDWARE_KEYS, run

    upper = _tight_joint1(fig3a_run)
    old = 'lower="-3.14159" upper="3.14159" effort="2000"'
    sc = _fig3a_with_urdf(tmp_path, (old, f'lower="-3.14159" upper="{upper:.6f}" effort="2000"'), {"positions": action})
    o = run(sc)
    assert "\n" not in o.message
    assert re.search(r"joint 'joint1' position .* beyond its URDF limit .* at t = \d+\.\d{3} s", o.message)
    assert all(k in o.summary for k in HARDWARE_KEYS)
    if action == "warn":
        assert o.status == Status.OK
        v = o.summary["limit_violations"]
        assert isinstance(v, list) and v and v[0]["joint"] == "joint1" and v[0]["run"] == "uncompensated"
    else:
        assert o.status == Status.LIMIT
        assert o.summary["limit_violations"] is None and o.summary["peak_torque"] is None  # failed: nulls


def test_limits_unchecked_are_null_checked_and_clear_are_empty(tmp_path: Path) -> None:
    from micromacro.studies.scenarios import HARDWARE_KEYS, run

    unchecked = run(_fig3a_with_urdf(tmp_path, None, {}))
    assert unchecked.summary["limit_violations"] is None
    assert unchecked.summary["control_rate_hz"] is None and unchecked.summary["saturated_fraction"] is None
    clear = run(_fig3a_with_urdf(tmp_path, None, {"positions": "stop", "velocities": "warn"}))
    assert clear.summary["limit_violations"] == [] and clear.message == ""
    assert all(k in clear.summary for k in HARDWARE_KEYS)
    np.testing.assert_array_equal(clear.result.q, unchecked.result.q)  # type: ignore[union-attr]


def test_bad_joint_limit_action_is_a_one_line_error(tmp_path: Path) -> None:
    robot = (models_dir() / "micro_macro_4link.urdf").as_posix()
    text = (models_dir() / "fig3a.toml").read_text().replace('"micro_macro_4link.urdf"', f'"{robot}"')
    path = tmp_path / "bad.toml"
    path.write_text(f'{text}\n[limits]\npositions = "sometimes"\n')
    with pytest.raises(ScenarioError, match=r"\[limits\] positions.*none.*warn.*stop") as err:
        Scenario.load(str(path))
    assert "\n" not in str(err.value)


def test_reproduce_json_has_the_hardware_keys_of_a_diverged_case(tmp_path: Path) -> None:
    """A sampled rate far below the stability limit (paper gains, 200 Hz): reproduce --json reports
    status diverged with its time, and every hardware key (null where absent)."""
    import json
    import subprocess
    import sys

    robot = (models_dir() / "micro_macro_4link.urdf").as_posix()
    text = (models_dir() / "fig3a.toml").read_text().replace('"micro_macro_4link.urdf"', f'"{robot}"')
    text = text.replace('measurement = "endpoint"', 'measurement = "endpoint"\nrate_hz = 200.0')
    path = tmp_path / "slow.toml"
    path.write_text(text.replace('name = "fig3a"', 'name = "slow"'))
    out = subprocess.run(
        [sys.executable, "-m", "micromacro", "reproduce", str(path), "--json", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        check=False,
    )
    case = json.loads(out.stdout)["cases"]["slow"]
    assert case["status"] == "diverged" and re.search(r"at t = \d\.\d{4} s", case["message"])
    for key in ("control_rate_hz", "peak_torque", "saturated_fraction", "limit_violations"):
        assert key in case and case[key] is None
