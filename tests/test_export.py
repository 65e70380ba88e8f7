"""``micromacro export RESULT.npz --csv`` (a result as a table) and ``micromacro figures`` (Figs. 4,
5 and 6 overlaid), with their bad-input errors; the commands of docs/guides/run-and-compensate.md."""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from micromacro.cli import main
from micromacro.exceptions import ParameterError
from micromacro.results.plots import overlay_figure, plot_overlay
from micromacro.results.result import SimulationResult

# the guide's block (docs/guides/run-and-compensate.md), run as written
GUIDE = ["micromacro reproduce fig3a --out results", "micromacro export results/fig3a.npz --csv"]


def run(command: str) -> int:
    args = shlex.split(command)
    assert args[0] == "micromacro"
    return main(args[1:])


def synthetic(n: int = 60, scale: float = 1.0, axes: tuple[int, ...] = (0, 1)) -> SimulationResult:
    """A result of a 5 s arc whose error decays from ``scale`` cm (no simulation)."""
    t = np.linspace(0.0, 8.0, n)
    p = len(axes)
    delta = scale * 1e-2 * np.exp(-t)[:, None] * np.arange(1, p + 1)
    z3 = np.zeros((n, 3))
    meta = {
        "coordinates": ["joint1", "joint2", "joint3", "joint4", "link1:mode1"],
        "controller": {"axes": list(axes), "constraint_joints": ["joint3", "joint4"]},
        "path": {"type": "ArcPath", "w": 0.2 * np.pi},
    }
    return SimulationResult(
        t=t,
        q=np.tile(np.arange(5.0), (n, 1)),
        v=np.zeros((n, 5)),
        U=np.ones((n, 2)),
        C=2 * np.ones((n, 2)),
        delta=delta,
        ddelta=-delta,
        ee=z3 + 1.0,
        desired=z3,
        macro_tip=z3,
        macro_tip_rigid=z3,
        reference_macro_tip=z3,
        mtilde_sigma_min=np.ones(n),
        mtilde_cond=np.ones(n),
        reach_fraction=np.full(n, 0.5),
        metadata=meta,
    )


def test_the_guide_reproduces_a_case_and_exports_it_as_csv(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert run(GUIDE[0]) == 0
    assert run(GUIDE[1]) == 0
    assert "wrote results/fig3a.csv" in capsys.readouterr().out
    table = pd.read_csv(tmp_path / "results" / "fig3a.csv")
    result = SimulationResult.load(tmp_path / "results" / "fig3a.npz")
    assert list(table.columns) == list(result.to_dataframe().columns)
    assert len(table) == len(result.t)
    np.testing.assert_allclose(table["t"], result.t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(table[["delta_x", "delta_y"]], result.delta, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(table["error"], np.hypot(result.delta[:, 0], result.delta[:, 1]), rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(table["q:link1:mode1"], result.q[:, result.metadata["coordinates"].index("link1:mode1")])
    np.testing.assert_allclose(table["C:joint3"], result.C[:, 0], rtol=1e-9, atol=1e-9)
    assert not [p for p in (tmp_path / "results").iterdir() if p.name.startswith(".")]  # no temporary file left


def test_export_bad_input_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    synthetic().save("r.npz")
    cases = {
        "micromacro export r.npz -o r.json": "-o r.json is one of the result's own files",
        "micromacro export r.npz -o a.csv --csv b.csv": "give the file once",
        "micromacro export missing.npz --csv": "result file not found: missing.npz",
        "micromacro export r.npz --csv r.json": "is one of the result's own files",
        "micromacro export r.npz --csv r.npz --force": "is one of the result's own files",
        "micromacro export r.npz --csv out": "is a directory",
    }
    (tmp_path / "out").mkdir()
    (tmp_path / "junk.npz").write_bytes(b"not a zip archive")
    cases["micromacro export junk.npz --csv"] = "junk.npz is not a result file or is corrupt"
    for command, message in cases.items():
        assert run(command) == 2, command
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (command, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.npz", "out", "r.json", "r.npz"]
    assert run("micromacro export r.npz --csv") == 0
    assert run("micromacro export r.npz --csv") == 2
    assert "r.csv exists; give --force" in capsys.readouterr().err
    assert run("micromacro export r.npz --csv --force") == 0
    assert run("micromacro export r.npz --csv sub/table.csv") == 0  # a new directory is made
    assert len(pd.read_csv(tmp_path / "sub" / "table.csv")) == 60
    # the convention's spelling: -o/--out (default RESULT.csv, CSV the one format)
    assert run("micromacro export r.npz") == 2
    assert "-o r.csv exists; give --force" in capsys.readouterr().err
    (tmp_path / "r.csv").unlink()
    assert run("micromacro export r.npz") == 0 and len(pd.read_csv(tmp_path / "r.csv")) == 60
    assert run("micromacro export r.npz --out other.csv") == 0 and len(pd.read_csv(tmp_path / "other.csv")) == 60


def test_figures_overlays_the_three_stages_of_each_pair(tmp_path, capsys):
    results = tmp_path / "results"
    for k, case in enumerate(("fig4a", "fig5a", "fig6a")):
        synthetic(scale=10.0**-k).save(results / f"{case}.npz")
    assert run(f"micromacro figures --results {results} --out {tmp_path / 'figs'} --pairs a") == 0
    png = tmp_path / "figs" / "overlay-a.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"wrote {png}" in capsys.readouterr().out
    assert run(f"micromacro figures --results {results}") == 2  # the b pair is missing
    err = capsys.readouterr().err
    assert "no fig4b.npz, fig5b.npz, fig6b.npz" in err and "micromacro reproduce fig4b fig5b fig6b --out" in err


def test_overlay_draws_each_stage_and_each_component(tmp_path):
    stages = {"Fig. 4": synthetic(), "Fig. 5": synthetic(scale=0.1), "Fig. 6": synthetic(scale=0.01)}
    assert plot_overlay(stages, tmp_path / "o.png", title="t").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    norm, x, y = overlay_figure(stages, title="t").axes  # the figure plot_overlay writes
    assert [ax.get_yscale() for ax in (norm, x, y)] == ["log"] * 3
    assert norm.get_xlabel() == "time t [s]" and norm.get_ylabel() == "end-effector path error [m]"
    for ax, column in ((x, 0), (y, 1)):
        drawn = [line.get_ydata() for line in ax.get_lines()[:3]]
        for line, r in zip(drawn, stages.values(), strict=True):
            np.testing.assert_allclose(line, np.abs(r.delta[:, column]))
    for line, r in zip(norm.get_lines()[:3], stages.values(), strict=True):
        np.testing.assert_allclose(line.get_ydata(), np.linalg.norm(r.delta, axis=1))
    assert norm.get_lines()[3].get_xdata()[0] == pytest.approx(5.0)  # the end of the 5 s motion
    with pytest.raises(ParameterError, match="at least one stage"):
        plot_overlay({}, tmp_path / "e.png")
    with pytest.raises(ParameterError, match="different axes"):
        plot_overlay({"a": synthetic(), "b": synthetic(axes=(0, 1, 2))}, tmp_path / "e.png")
    assert not Path(tmp_path / "e.png").exists()
