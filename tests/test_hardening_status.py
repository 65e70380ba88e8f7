"""Issue 16 (hardening): statuses that cannot lie, scenario values checked at load, simulate's
refusals.

The closed-loop runs use a cheap copy of fig3a (2 s of settling, rest at 1e-2 rad/s, as in
tests/test_sweep.py): about a second a run.
"""

from __future__ import annotations

import importlib
import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import micromacro as mm
from micromacro import cli
from micromacro.control.config import ControllerConfig, ErrorGains
from micromacro.exceptions import ControlError, ParameterError, ScenarioError, SimulationError, StateError
from micromacro.results.status import Status
from micromacro.simulation import simulate
from micromacro.simulation.loop import DIVERGENCE_LIMIT, is_diverged
from micromacro.studies.compensation import run_to_rest
from micromacro.studies.scenarios import Scenario
from micromacro.studies.scenarios import run as run_scenario
from micromacro.validate import as_bool, as_float, as_float_map, as_names, is_number

scenarios_module = importlib.import_module("micromacro.studies.scenario.procedure")  # where run() lives
integrate_module = importlib.import_module("micromacro.simulation.integrate")
REPO = Path(__file__).resolve().parents[1]
QUIET = {"silence_logs": 40, "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}}
HIGH_GAIN = 1e6  # [1/s^2] the error gain kp that a failed cross-check once reported as diverged


@pytest.fixture(scope="module")
def cheap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fig3a with a short settling time and a loose rest test."""
    text = (REPO / "models" / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{REPO / "models" / "micro_macro_4link.urdf"}"')
    text = text.replace("settle = 15.0", "settle = 2.0").replace("velocity = 1e-6", "velocity = 1e-2")
    assert "settle = 2.0" in text and "velocity = 1e-2" in text
    path = tmp_path_factory.mktemp("scenario") / "cheap.toml"
    path.write_text(text)
    return path


@pytest.fixture
def inproc():  # type: ignore[no-untyped-def]
    """An in-process cluster (one thread): monkeypatches of the scenario runner apply."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, **QUIET) as cluster,
        Client(cluster, set_as_default=False) as client,
    ):
        yield client


def failing_cross_check(*args: object, **kwargs: object) -> None:
    raise SimulationError("no closed-loop static equilibrium found at t = 3.000 s: (stand-in)")


# ------------------------------------------------------------------------------- 1. statuses
def test_high_gain_fig3a_is_ok_with_finite_metrics() -> None:
    """kp = 1e6 on the shipped fig3a: ok, finite peak and final errors, a finite cross-check."""
    o = run_scenario(Scenario.load("fig3a").with_values({"kp": HIGH_GAIN}))
    assert o.status is Status.OK, o.message
    assert math.isfinite(o.summary["peak_error_m"]) and o.summary["peak_error_m"] < 1e-5  # [m]
    assert math.isfinite(o.summary["final_error_m"]) and o.summary["final_error_m"] < 1e-9  # [m]
    assert o.summary["rest_mismatch_m"] < 1e-9  # [m] the exact rest state is found at high gain too


@pytest.mark.slow
def test_failed_cross_check_is_a_warning_on_an_ok_run(cheap: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenarios_module, "closed_loop_equilibrium", failing_cross_check)
    o = run_scenario(Scenario.load(str(cheap)).with_values({"kp": HIGH_GAIN}))
    assert o.status is Status.OK
    assert math.isfinite(o.summary["peak_error_m"]) and math.isfinite(o.summary["final_error_m"])
    assert math.isnan(o.summary["rest_mismatch_m"]) and math.isnan(o.summary["static_final_error_m"])
    assert o.message.startswith("rest check: ") and "no closed-loop static equilibrium" in o.message
    assert "\n" not in o.message


@pytest.mark.slow
@pytest.mark.parametrize("cross_check", ["real", "failing"])
def test_sweep_over_kp_reports_high_gains_ok(
    cheap: Path, inproc: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cross_check: str
) -> None:
    """kp = 1e4 : 1e6 : 3 has no stability boundary: every point ok, its metrics finite, whether
    the cross-check succeeds or not."""
    if cross_check == "failing":
        monkeypatch.setattr(scenarios_module, "closed_loop_equilibrium", failing_cross_check)
    res = mm.sweep(str(cheap), {"kp": (1e4, HIGH_GAIN, 3)}, client=inproc, out=tmp_path / "s", plot=False)
    t = res.table
    assert t["kp"].tolist() == [1e4, 5.05e5, HIGH_GAIN]
    assert t["status"].tolist() == ["ok", "ok", "ok"], t["message"].tolist()
    assert np.isfinite(t["peak_error_m"]).all() and np.isfinite(t["final_error_m"]).all()
    assert res.summary["failed"] == 0
    if cross_check == "failing":
        assert t["rest_mismatch_m"].isna().all() and t["message"].str.startswith("rest check: ").all()
    else:
        assert (t["rest_mismatch_m"] < 1e-9).all()


def test_a_state_that_blows_up_is_diverged(cheap: Path) -> None:
    """An explicit method with its step control off (tolerances of 10): the computed state
    grows without bound within milliseconds, caught by the loop's divergence check."""
    loaded = Scenario.load(str(cheap))
    data = {**loaded.data, "integrator": {"method": "RK23", "rtol": 10.0, "atol": 10.0}}
    sc = Scenario(name=loaded.name, data=data, source=loaded.source)  # a scenario is parsed once
    o = run_scenario(sc, check_static=False)
    assert o.status is Status.DIVERGED, o.message
    assert o.message.startswith("diverged: ") and math.isnan(o.summary.get("peak_error_m", math.nan))


def test_a_failed_integration_of_a_finite_state_is_an_error_not_diverged(
    cheap: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def stalls(*args: object, **kwargs: object) -> None:
        raise SimulationError("Radau failed (step size too small) at t = 1.0 s", time=1.0, state=np.zeros(12))

    monkeypatch.setattr(scenarios_module, "run_to_rest", stalls)
    o = run_scenario(Scenario.load(str(cheap)))
    assert o.status is Status.ERROR and "Radau failed" in o.message


@pytest.mark.parametrize(
    ("spoil", "diverged"),
    [(None, False), ("nan", True), ("inf", True), ("fast", True), ("fast-position", False), ("just-below", False)],
)
def test_is_diverged_reads_the_state_as_the_kernels_do(spoil: str | None, diverged: bool) -> None:
    x = np.zeros(12)  # [q; q'] with n = 6
    if spoil == "nan":
        x[3] = np.nan
    elif spoil == "inf":
        x[9] = -np.inf
    elif spoil == "fast":
        x[7] = -1.01 * DIVERGENCE_LIMIT  # a rate [rad/s]
    elif spoil == "fast-position":
        x[1] = 2 * DIVERGENCE_LIMIT  # a position may be large
    elif spoil == "just-below":
        x[11] = 0.99 * DIVERGENCE_LIMIT
    assert is_diverged(x) is diverged
    assert is_diverged(None) is False


def test_every_status_is_documented_once() -> None:
    doc = Status.__doc__ or ""
    for s in Status:
        assert doc.count(f"``{s.value}``\n") == 1, s


# ------------------------------------------------------------------------------- 2. values at load
BAD_VALUES = [
    # (text in fig3a, replacement, what the one-line message must say)
    ("kp = 100.0", 'kp = "abc"', r"\[controller\] kp must be > 0 \(a finite number\), got 'abc' \(str\)"),
    ("radius = 2.25", 'radius = "far"', r"\[path\] radius must be > 0 \[m\] \(a finite number\), got 'far'"),
    (
        'method = "Radau"',
        'method = "Euler"',
        r"\[integrator\] method must be one of 'auto', 'Radau', 'BDF', .*got 'Euler'",
    ),
    ("gravity = false", 'gravity = "no"', r"\[nominal\] gravity must be a boolean: true or false, got 'no'"),
    (
        'constraint_joints = ["joint3", "joint4"]',
        'constraint_joints = "joint3"',
        r"\[controller\] constraint_joints must be a list of names, e\.g\. \[\"joint3\", \"joint4\"\].*got 'joint3'",
    ),
    (
        "payload_mass = 13.0",
        'payload_mass = 13.0\nmasses = {link3 = "x"}',
        r"\[plant\] masses\['link3'\] must be > 0 \[kg\]",
    ),
    (
        'measurement = "endpoint"',
        'measurement = "end"',
        r"\[controller\] measurement must be one of 'endpoint', 'nominal-kinematics'",
    ),
    (
        "micro_angles_deg = [-70.0, 110.0]",
        'micro_angles_deg = "-70"',
        r"\[controller\] micro_angles_deg must be a list",
    ),
    (
        "macro_kd = 10.0",
        "macro_kd = true",
        r"\[controller\] macro_kd must be > 0 \(a finite number\), got True \(bool\)",
    ),
    # 3. the [rest] and [integrator] values
    ("settle = 15.0", "settle = -5", r"\[rest\] settle must be > 0 \[s\] \(a finite number\), got -5"),
    ("velocity = 1e-6", "velocity = 0.0", r"\[rest\] velocity must be > 0 \[rad/s, m/s\]"),
    (
        "velocity = 1e-6",
        "velocity = 1e-6\nmax_settle = 5.0",
        r"\[rest\] max_settle = 5\.0 is shorter than \[rest\] settle",
    ),
    ("rtol = 1e-6", "rtol = 0", r"\[integrator\] rtol must be > 0 \(a finite number\), got 0"),
    ("atol = [1e-9, 1e-7]", "atol = [1e-9]", r"\[integrator\] atol must be a list of 2 finite numbers > 0"),
    ("atol = [1e-9, 1e-7]", 'atol = "tight"', r"\[integrator\] atol must be a number > 0 or a list of two"),
]


def bad_scenario(tmp_path: Path, old: str, new: str) -> Path:
    text = (REPO / "models" / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{REPO / "models" / "micro_macro_4link.urdf"}"')
    assert old in text, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "match"), BAD_VALUES, ids=[b[1].split("\n")[-1] for b in BAD_VALUES])
def test_bad_value_is_one_line_at_load(tmp_path: Path, old: str, new: str, match: str) -> None:
    path = bad_scenario(tmp_path, old, new)
    with pytest.raises(ScenarioError, match=match) as err:
        Scenario.load(str(path))
    assert "\n" not in str(err.value) and str(err.value).startswith(f"{path}: ")
    assert err.value.scenario == str(path) and err.value.key is not None


@pytest.mark.parametrize(("old", "new", "match"), BAD_VALUES, ids=[b[1].split("\n")[-1] for b in BAD_VALUES])
def test_bad_value_in_reproduce_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, match: str
) -> None:
    path = bad_scenario(tmp_path, old, new)
    assert cli.main(["reproduce", str(path), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.count("\n") == 0 and "Traceback" not in captured.err + captured.out, err
    assert err.startswith("micromacro reproduce: error: ") and re.search(match, err), err
    assert not (tmp_path / "out" / "fig3a.npz").exists()


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"constraint_joints": "joint3"}, r"controller setting constraint_joints must be a list of names"),
        ({"constraint_joints": ["joint3", 4]}, r"constraint_joints must be a list of names"),
        ({"error_gains": {"kp": "abc"}}, r"error-dynamics gain kp must be > 0 \(a finite number\), got 'abc'"),
        ({"macro_gains": {"kd": None}}, r"macro gain kd must be > 0 \(a finite number\), got None"),
        ({"error_gains": {"kpp": 1.0}}, r"unknown error_gains key 'kpp'; valid: kp, kv"),
        ({"axes": [0, 3]}, r"axes must be a list of distinct world axes among 0, 1, 2"),
        ({"axes": "xy"}, r"axes must be a list of finite numbers, got 'xy'"),
        ({"measurement": "Endpoint"}, r"measurement must be one of 'endpoint', 'nominal-kinematics'"),
        ({"sag_correction": "yes"}, r"sag_correction must be a boolean: true or false, got 'yes'"),
        ({"singularity_ratio": 1.5}, r"singularity_ratio must be >= 0 and < 1"),
        ({"reference_grid": 2.5}, r"reference_grid must be an integer >= 2, got 2\.5"),
        ({"G": [1.0, "x"]}, r"G must be a list of finite numbers \[N m\]"),
    ],
)
def test_controller_config_checks_each_setting(settings: dict[str, object], match: str) -> None:
    with pytest.raises(ControlError, match=match) as err:
        ControllerConfig.from_dict(settings)
    assert "\n" not in str(err.value)
    with pytest.raises(ControlError, match=match):
        ControllerConfig().replace(**settings)


def test_controller_config_normalises_valid_settings() -> None:
    cfg = ControllerConfig.from_dict(
        {"constraint_joints": ["joint3", "joint4"], "axes": [0, 1], "G": np.array([1.0, 2.0]), "reference_grid": 50}
    )
    assert cfg.constraint_joints == ("joint3", "joint4") and cfg.axes == (0, 1) and cfg.G == (1.0, 2.0)
    assert type(cfg.G[0]) is float and type(cfg.axes[0]) is int
    assert ErrorGains(kp=np.float64(4.0), kv=4).kv == 4.0


@pytest.mark.parametrize(
    ("check", "value", "match"),
    [
        (lambda v: as_bool(v, "gravity"), "no", r"^gravity must be a boolean: true or false, got 'no' \(str\)$"),
        (lambda v: as_bool(v, "gravity"), 1, r"^gravity must be a boolean"),
        (lambda v: as_float(v, "kp", lo=0.0, lo_open=True), "abc", r"^kp must be > 0 \(a finite number\), got 'abc'"),
        (lambda v: as_float(v, "kp", lo=0.0, lo_open=True), math.nan, r"^kp must be > 0"),
        (lambda v: as_float(v, "x", lo=1.0, hi=2.0), 2.5, r"^x must be >= 1 and <= 2 \(a finite number\), got 2\.5"),
        (lambda v: as_names(v, "joints"), "joint3", r"^joints must be a list of names, got 'joint3' \(str\)"),
        (lambda v: as_names(v, "joints", ["a", "b"]), ["c"], r"^joints must be a list of names among 'a', 'b'"),
        (lambda v: as_float_map(v, "masses", lo=0.0, lo_open=True), {"link3": "x"}, r"^masses\['link3'\] must be > 0"),
        (lambda v: as_float_map(v, "masses"), [1.0], r"^masses must be a table of name = number"),
    ],
)
def test_validators_refuse_with_one_line(check: Callable[[object], object], value: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match) as err:
        check(value)
    assert err.value.name is not None and str(err.value).startswith(err.value.name)  # the item refused
    assert "\n" not in str(err.value)


def test_validators_normalise() -> None:
    assert as_bool(np.bool_(True), "g") is True
    assert as_float(np.int64(3), "x") == 3.0 and type(as_float(np.int64(3), "x")) is float
    assert as_names(["a", "b"], "j") == ("a", "b")
    assert as_float_map({"link3": 2}, "masses") == {"link3": 2.0}
    assert is_number(np.float32(1.5)) and is_number(3) and not is_number(True) and not is_number("1")


# ------------------------------------------------------------------------------- 3. simulate's refusals
@pytest.fixture(scope="module")
def fig3a_models() -> tuple[object, object, object]:
    return Scenario.load("fig3a").build()


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        (
            {"t_final": 1e9},
            ParameterError,
            r"^t_final = 1e\+09 s from t0 = 0 s at output_dt = 0\.01 s is 1e\+11 output samples, more than the "
            r"limit of 1e\+07",
        ),
        ({"t_final": 2e4, "output_dt": 1e-3}, ParameterError, r"is 2e\+07 output samples"),
        ({"t_final": -1.0}, ParameterError, r"^t_final must be > t0 = 0 s, got -1 s$"),
        ({"t_final": math.inf}, ParameterError, r"^t_final must be a finite number \[s\], got inf$"),
        ({"output_dt": 0.0}, ParameterError, r"^output_dt must be > 0 \[s\]"),
        ({"method": "Euler"}, ParameterError, r"^method must be one of auto, Radau, BDF, LSODA, RK45, RK23, DOP853"),
        ({"rtol": 0.0}, ParameterError, r"^rtol must be a number > 0, got 0\.0$"),
        ({"atol": (1e-9, -1.0)}, ParameterError, r"^atol must be a number > 0, got -1\.0$"),
        ({"x0": np.zeros(3)}, StateError, r"^x0 must have shape \(12,\) = \[q; q'\], got \(3,\)$"),
    ],
)
def test_simulate_refuses_before_any_work(
    fig3a_models: tuple[object, object, object],
    monkeypatch: pytest.MonkeyPatch,
    options: dict[str, object],
    error: type[Exception],
    match: str,
) -> None:
    plant, _, controller = fig3a_models

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("simulate did work before refusing its arguments")

    monkeypatch.setattr(integrate_module, "initial_state", no_work)
    monkeypatch.setattr(integrate_module, "solve_ivp", no_work)
    monkeypatch.setattr(integrate_module.np, "linspace", no_work)  # the output grid is never allocated
    with pytest.raises(error, match=match) as err:
        simulate(plant, controller, **options)  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("spoil", "match"),
    [
        ({0: math.nan}, r"^x0 is not finite at joint1=nan; every coordinate \[rad, m\] and rate \[rad/s, m/s\]"),
        ({4: math.inf, 8: -math.inf}, r"^x0 is not finite at link1:mode1=inf, joint3'=-inf;"),
        ({i: math.nan for i in range(12)}, r"joint1=nan, .* joint2'=nan and 4 more;"),
    ],
)
def test_simulate_names_the_coordinates_that_are_not_finite(
    fig3a_models: tuple[object, object, object], spoil: dict[int, float], match: str
) -> None:
    plant, _, controller = fig3a_models
    x0 = np.zeros(12)
    for i, value in spoil.items():
        x0[i] = value
    with pytest.raises(StateError, match=match) as err:
        simulate(plant, controller, t_final=2.0, x0=x0)  # type: ignore[arg-type]
    assert err.value.name == "x0" and "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"settle": -5.0}, r"^settle must be > 0 \[s\] \(a finite number\), got -5\.0"),
        ({"rest_velocity": 0.0}, r"^rest_velocity must be > 0"),
        ({"settle": 20.0, "max_settle": 10.0}, r"^max_settle must be >= 20 \[s\] \(at least settle\)"),
    ],
)
def test_run_to_rest_refuses_bad_rest_values(
    fig3a_models: tuple[object, object, object], options: dict[str, float], match: str
) -> None:
    plant, _, controller = fig3a_models
    with pytest.raises(ParameterError, match=match):
        run_to_rest(plant, controller, **options)  # type: ignore[arg-type]
