"""Issue 16 (hardening): statuses that cannot lie, scenario values checked at load, simulate's
refusals.

The closed-loop runs use a cheap copy of fig3a (2 s of settling, rest at 1e-2 rad/s, as in
tests/test_sweep.py): about a second a run.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest

import micromacro as mm
from micromacro.exceptions import SimulationError
from micromacro.results.status import Status
from micromacro.simulation.loop import DIVERGENCE_LIMIT, is_diverged
from micromacro.studies.scenarios import Scenario
from micromacro.studies.scenarios import run as run_scenario

scenarios_module = importlib.import_module("micromacro.studies.scenarios")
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


def test_failed_cross_check_is_a_warning_on_an_ok_run(cheap: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenarios_module, "closed_loop_equilibrium", failing_cross_check)
    o = run_scenario(Scenario.load(str(cheap)).with_values({"kp": HIGH_GAIN}))
    assert o.status is Status.OK
    assert math.isfinite(o.summary["peak_error_m"]) and math.isfinite(o.summary["final_error_m"])
    assert math.isnan(o.summary["rest_mismatch_m"]) and math.isnan(o.summary["static_final_error_m"])
    assert o.message.startswith("rest check: ") and "no closed-loop static equilibrium" in o.message
    assert "\n" not in o.message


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
    sc = Scenario.load(str(cheap))
    sc.data["integrator"] = {"method": "RK23", "rtol": 10.0, "atol": 10.0}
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
