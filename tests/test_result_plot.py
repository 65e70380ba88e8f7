"""``SimulationResult.plot()``: the figure of :func:`micromacro.results.plots.plot_result` returned
as a matplotlib Figure whose lines are the result's arrays (checked against norms computed here),
optionally written as a PNG, with no figure left open in pyplot and the caller's backend kept."""

from __future__ import annotations

import struct

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from micromacro.results.result import SimulationResult


def _result(n: int = 60, constrained: bool = True) -> SimulationResult:
    """A small synthetic result: an arc-like end-effector path, a decaying error, two torques."""
    t = np.linspace(0.0, 2.0, n)
    ee = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    q = np.column_stack([0.1 * t, -0.2 * t, 1e-3 * np.sin(3 * t)])
    p = 2 if constrained else 0
    delta = np.column_stack([3e-3 * np.exp(-t), -4e-3 * np.exp(-2 * t)])[:, :p]
    meta: dict[str, object] = {
        "coordinates": ["joint1", "joint2", "link1:mode1"],
        "scenario": {"name": "demo"},
        "path": {"w": np.pi / 1.5},
    }
    if constrained:
        meta["controller"] = {"axes": [0, 1], "constraint_joints": ["joint2"]}
        meta["torque"] = {"actuators": ["joint1", "joint2"], "limit": [None, None]}
    points = (lambda k: ee + k * 1e-2) if constrained else (lambda k: np.zeros((n, 3)))
    return SimulationResult(
        t=t,
        q=q,
        v=np.gradient(q, t, axis=0),
        U=np.column_stack([np.sin(t)] if constrained else [np.sin(t), np.cos(t)]),
        C=np.column_stack([np.cos(t)])[:, : 1 if constrained else 0],
        delta=delta,
        ddelta=np.gradient(delta, t, axis=0),
        ee=ee,
        desired=points(0.5),
        macro_tip=points(-30.0),
        macro_tip_rigid=points(-31.0),
        reference_macro_tip=points(-30.5),
        mtilde_sigma_min=np.ones(n),
        mtilde_cond=np.ones(n),
        reach_fraction=np.full(n, 0.5),
        metadata=meta,
    )


def _lines(fig: Figure) -> list[tuple[np.ndarray, np.ndarray]]:
    lines = [ln for ax in fig.axes for ln in ax.lines]
    return [(np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)) for ln in lines]


def _has_line(fig: Figure, x: np.ndarray, y: np.ndarray) -> bool:
    return any(a.shape == x.shape and np.allclose(a, x) and np.allclose(b, y, rtol=1e-12) for a, b in _lines(fig))


def test_plot_returns_the_figure_of_the_result_arrays():
    res = _result()
    before = plt.get_fignums()
    fig = res.plot(title="demo title")
    assert isinstance(fig, Figure)
    assert plt.get_fignums() == before  # nothing left open in pyplot
    assert len(fig.axes) == 4  # workspace, macro tip, error, torques
    assert fig.get_suptitle() == "demo title"
    norm = np.sqrt(res.delta[:, 0] ** 2 + res.delta[:, 1] ** 2)  # |delta|, computed here
    assert _has_line(fig, res.t, norm)
    assert _has_line(fig, res.ee[:, 0], res.ee[:, 1])  # the end-effector path in the x-y plane
    assert _has_line(fig, res.t, res.U[:, 0]) and _has_line(fig, res.t, res.C[:, 0])
    assert not _has_line(fig, res.t, 2 * norm)  # the check can fail
    assert fig.axes[2].get_yscale() == "log"
    other = res.plot()
    assert other is not fig and plt.get_fignums() == before


def test_plot_of_a_run_without_the_constraint_controller_shows_its_coordinates():
    res = _result(constrained=False)
    fig = res.plot()
    assert len(fig.axes) == 3  # coordinates, torques, frames
    for k in range(res.q.shape[1]):
        assert _has_line(fig, res.t, res.q[:, k])
    assert _has_line(fig, res.t, res.U[:, 1])


def test_plot_writes_the_png_when_given_a_path(tmp_path):
    out = tmp_path / "sub" / "result.png"
    out.parent.mkdir()
    fig = _result().plot(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])  # the IHDR chunk
    w_in, h_in = fig.get_size_inches()
    assert width / height == pytest.approx(w_in / h_in, rel=0.02)


def test_plot_keeps_the_backend_in_use():
    matplotlib.use("svg")
    try:
        _result().plot()
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use("Agg")


def test_a_notebook_displays_the_figure_as_png_without_pyplot():
    """IPython's display of the returned Figure (the last expression of a cell) is a PNG of the
    figure's own size, also where no cell imported pyplot (the inline backend's formatters are
    registered only then: getting-started's figure was text on the site)."""
    formatters = pytest.importorskip("IPython.core.formatters")
    fig = _result().plot()
    data, _ = formatters.DisplayFormatter().format(fig)
    png = data["image/png"]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert (width, height) == tuple(round(v * 100) for v in fig.get_size_inches())
