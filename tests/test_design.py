"""``micromacro design``: gains for a controller's rate (micromacro.studies.design). The margin test
against hand-made transition matrices; a small family on fig3a at 1 kHz with one sample of delay
against its own sampled run (independent of the linear analysis: the run to rest ends ok, or the
loop diverges where the analysis says it is unstable)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from micromacro.cli import main
from micromacro.exceptions import ParameterError
from micromacro.studies import design as dz
from micromacro.studies.scenarios import Scenario, run


def test_the_margin_radius_asks_0_95_of_the_modes_sampling_moves_only() -> None:
    """A slow mode (|ln z| <= 0.05) near 1 is the continuous loop's own; a fast one must be within 0.95."""
    rot = lambda r, a: r * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])  # noqa: E731
    t = np.zeros((4, 4))
    t[0, 0], t[1, 1] = 0.9999, 0.9
    t[2:, 2:] = rot(0.97, 0.5)  # |ln z| >= 0.5: a fast oscillating pair at radius 0.97
    radius, margin = dz.radii(t)
    assert radius == pytest.approx(0.9999) and margin == pytest.approx(0.97)
    t[2:, 2:] = rot(0.93, 0.5)
    assert dz.radii(t) == (pytest.approx(0.9999), pytest.approx(0.93))
    t[0, 0] = 1.001  # a slow mode sampling made unstable (the continuous loop has none there)
    assert dz.radii(t, np.diag([-1.0, -2.0, -3.0, -4.0]), 1000.0)[1] > 1.0
    assert dz.radii(t, np.diag([1.0, -2.0, -3.0, -4.0]), 1000.0)[1] == pytest.approx(0.93)  # its own: e^{1 T}


SMALL = [
    dz.Candidate(kp=400.0, kv=40.0, macro_kp=4.0, macro_kd=0.5),  # holds at 1 kHz with a delay (the full search's pick)
    dz.Candidate(kp=100.0, kv=20.0, macro_kp=25.0, macro_kd=10.0),  # the paper's gains: they need 19 kHz with a delay
]


@pytest.fixture(scope="module")
def small_design() -> dz.Design:
    return dz.design("fig3a", 1000.0, 1, candidates=[dz.Candidate(**c.gains) for c in SMALL])


@pytest.mark.slow
def test_a_small_family_on_fig3a_at_1_khz_with_a_delay(small_design: dz.Design) -> None:
    d = small_design
    held, paper = d.candidates
    assert paper.status == "unstable at rest" and paper.rest_radius > 1.0
    assert held.status == "ok" and d.chosen is held
    assert held.rest_margin <= dz.RADIUS and held.path_margin <= dz.RADIUS and held.rest_radius < 1.0
    assert d.outcome is not None and d.outcome.status.value == "ok"
    assert d.outcome.summary["control_rate_hz"] == 1000.0
    # the sampled run of the design and the scenario's run see the same peak error
    assert held.peak_error_m == pytest.approx(d.outcome.summary["peak_error_m"], rel=1e-6)
    assert "kp = 400 1/s^2" in d.statement() and "ends ok" in d.statement()


def test_the_unstable_candidate_diverges_when_run() -> None:
    """The analysis's verdict on the paper's gains, checked by a sampled run: it diverges."""
    sc = Scenario.load("fig3a").with_values({"rate_hz": 1000.0, "delay_s": 1e-3})
    outcome = run(sc)
    assert outcome.status.value == "diverged"


@pytest.mark.slow
def test_the_designed_scenario_file_loads_with_its_gains(small_design: dz.Design, tmp_path: Path) -> None:
    out = dz.write(small_design, tmp_path / "designed.toml")
    data = tomllib.loads(out.read_text())
    assert data["name"] == "fig3a-1000hz"
    assert {k: data["controller"][k] for k in ("kp", "kv", "macro_kp", "macro_kd", "rate_hz", "delay_s")} == {
        "kp": 400.0, "kv": 40.0, "macro_kp": 4.0, "macro_kd": 0.5, "rate_hz": 1000.0, "delay_s": 0.001,
    }  # fmt: skip
    assert Path(data["robot"]).is_file()
    sc = Scenario.load(str(out))
    cfg = sc.controller_config(sc.nominal_robot())
    assert cfg.rate_hz == 1000.0 and cfg.delay_samples == 1 and cfg.macro_gains.kd == 0.5
    assert "# gains from: micromacro design fig3a --rate 1000 --delay-samples 1" in out.read_text()


def test_the_literal_radius_holds_for_no_candidate() -> None:
    d = dz.design("fig3a", 1000.0, 1, literal=True, candidates=[dz.Candidate(**SMALL[0].gains)])
    assert d.chosen is None
    assert "no gains in the family hold" in d.statement() and "cannot reach 0.95" in d.statement()
    assert d.candidates[0].rest_radius > dz.RADIUS  # the slow modes: |z| = e^{Re(lambda) T} ~ 1


def test_bad_design_input_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ParameterError, match="the rate must be a number > 0"):
        dz.design("fig3a", -5.0)
    assert main(["design", "fig3a", "--rate", "1000", "--delay-samples", "-1"]) == 2
    err = capsys.readouterr().err
    assert "delay_samples must be a whole number >= 0" in err and err.count("\n") == 1


@pytest.mark.slow
def test_the_cli_designs_fig3a_at_1_khz_with_a_delay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f.toml"
    assert main(["design", "fig3a", "--rate", "1000", "--delay-samples", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ends ok" in text and out.is_file()
    assert run(Scenario.load(str(out))).status.value == "ok"


@pytest.mark.slow
def test_the_cli_says_when_no_gains_hold(capsys: pytest.CaptureFixture[str]) -> None:
    """fig6a on the converged plant with a 2 clamped-mass-mode model at 1 kHz and a delay: none
    of the family keeps 0.95 (docs/controllers.md)."""
    args = ["design", "fig6a", "--rate", "1000", "--delay-samples", "1", "--plant", "converged",
            "--nominal-modes", "2", "--nominal-shape", "clamped-mass"]  # fmt: skip
    assert main(args) == 1
    assert "no gains in the family hold" in capsys.readouterr().out
