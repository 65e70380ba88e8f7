"""The sweep's fold: its figure (a layout computed from its texts, plain-text log labels, the PNG)
and the local cluster closing in the background while the table and figure are written."""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import micromacro as mm

sw = importlib.import_module("micromacro.studies.sweep")
figure = importlib.import_module("micromacro.studies.sweep.figure")
cluster = importlib.import_module("micromacro.studies.sweep.cluster")
REPO = Path(__file__).resolve().parents[1]


def table(values: dict[str, np.ndarray], err: np.ndarray, status: list[str]):  # type: ignore[no-untyped-def]
    """A sweep table from values, final errors [m] and statuses, as records_table builds it."""
    names = list(values)
    recs = [
        {
            "point": i,
            "values": {n: float(values[n][i]) for n in names},
            "status": st,
            "summary": {"final_error_m": float(err[i])} if st == "ok" else {},
            "message": "" if st == "ok" else "failed (made up)",
            "wall_s": 1.0,
        }
        for i, st in enumerate(status)
    ]
    return sw.records_table(recs, names)


def grid(lo: float, hi: float, n: int) -> np.ndarray:
    return np.linspace(lo, hi, n)


RNG = np.random.default_rng(7)
X8 = grid(11.0, 15.0, 8)
MX, MY = (a.ravel() for a in np.meshgrid(grid(10.0, 20.0, 11), grid(0.95, 1.1, 7), indexing="ij"))
FX, FY = (a.ravel() for a in np.meshgrid(grid(1000.0, 1000.2, 25), grid(0.9, 1.2, 20), indexing="ij"))
ALL_STATUSES = ["out-of-reach", "unsettled", "diverged", "singular", "error", "infeasible"]
LONG_TITLE = (
    "fig6a --vary payload_mass=10:20 --vary kp=50:100 --vary link1_EI=1000:2000 --vary motion_time=1:3 "
    "--samples 50 --seed 12345"
)
# (table, ranges, samples, title) of every kind of figure, with failed points, narrow and wide
# log ranges, a fine map (default ticks, an offset text, every status) and a title to wrap
CASES = {
    "curve": (
        table({"payload_mass": X8}, 1e-6 * (1 + (X8 - 11) ** 2), ["ok"] * 8),
        {"payload_mass": (11.0, 15.0, 8)},
        None,
        "fig3a --vary payload_mass=11:15:8",
    ),
    "curve-failed": (
        table(
            {"motion_time": grid(0.5, 2.0, 12)},
            10 ** RNG.uniform(-9, -3, 12),
            ["diverged", "out-of-reach", "out-of-reach", "unsettled", *["ok"] * 7, "error"],
        ),
        {"motion_time": (0.5, 2.0, 12)},
        None,
        "fig6a --vary motion_time=0.5:2:12",
    ),
    "curve-narrow": (
        table({"payload_mass": X8}, 1.1e-6 + 0.01e-6 * (X8 - 11), ["ok"] * 8),
        {"payload_mass": (11.0, 15.0, 8)},
        None,
        "",
    ),
    "curve-wide": (
        table({"payload_mass": X8}, 10.0 ** (-16 + 2 * (X8 - 11)), ["ok"] * 8),
        {"payload_mass": (11.0, 15.0, 8)},
        None,
        "fig3a",
    ),
    "curve-all-failed": (
        table({"payload_mass": X8}, np.ones(8), ["error"] * 8),
        {"payload_mass": (11.0, 15.0, 8)},
        None,
        "fig3a",
    ),
    "map-failed": (
        table(
            {"payload_mass": MX, "link1_length": MY},
            10 ** RNG.uniform(-8, -2, MX.size),
            list(RNG.choice(["ok", "ok", "out-of-reach", "unsettled"], MX.size)),
        ),
        {"payload_mass": (10.0, 20.0, 11), "link1_length": (0.95, 1.1, 7)},
        None,
        "fig6a --vary payload_mass=10:20:11 --vary link1_length=0.95:1.1:7",
    ),
    "map-fine": (
        table(
            {"link1_EI": FX, "link1_length": FY},
            1.3e-5 * (1 + RNG.uniform(0, 0.5, FX.size)),
            list(RNG.choice(["ok"] * 6 + ALL_STATUSES, FX.size)),
        ),
        {"link1_EI": (1000.0, 1000.2, 25), "link1_length": (0.9, 1.2, 20)},
        None,
        "fig6a --vary link1_EI=1000:1000.2:25 --vary link1_length=0.9:1.2:20",
    ),
    "hist": (
        table(
            {"payload_mass": RNG.uniform(10, 20, 200), "kp": RNG.uniform(50, 100, 200)},
            10 ** RNG.normal(-6, 1, 200),
            list(RNG.choice(["ok"] * 8 + ["out-of-reach", "unsettled"], 200)),
        ),
        {"payload_mass": (10.0, 20.0), "kp": (50.0, 100.0)},
        200,
        "fig6a --vary payload_mass=10:20 --vary kp=50:100 --samples 200 --seed 0",
    ),
    "hist-long-title": (
        table(
            {n: RNG.uniform(1, 2, 50) for n in ("payload_mass", "kp", "link1_EI", "motion_time")},
            10 ** RNG.normal(-6, 1, 50),
            ["ok"] * 50,
        ),
        {"payload_mass": (10.0, 20.0), "kp": (50.0, 100.0), "link1_EI": (1e3, 2e3), "motion_time": (1.0, 3.0)},
        50,
        LONG_TITLE,
    ),
}


def build(case: str):  # type: ignore[no-untyped-def]
    t, vary, samples, title = CASES[case]
    return figure.sweep_figure(t, sw.parse_ranges(vary), samples, title)


def in_view(axis, loc: float) -> bool:  # type: ignore[no-untyped-def]
    """Whether the tick at ``loc`` is inside ``axis``'s view (in the axis's own scale)."""
    lo, hi = sorted(axis.get_transform().transform(axis.get_view_interval()))
    with np.errstate(all="ignore"):
        v = float(axis.get_transform().transform([loc])[0])
    return bool(np.isfinite(v) and lo - 1e-9 * (hi - lo) <= v <= hi + 1e-9 * (hi - lo))


def texts(fig) -> dict[str, list]:  # type: ignore[no-untyped-def]
    """The drawn figure's texts outside the axes, by group: each axis's drawn tick labels, its
    label and offset text, each title and legend, as window extents [px]."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out: dict[str, list] = {}
    for i, ax in enumerate(fig.axes):
        for a, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            drawn = [
                t.label1
                for t in [*axis.get_major_ticks(), *axis.get_minor_ticks()]
                if t.get_visible() and t.label1.get_visible() and t.label1.get_text() and in_view(axis, t.get_loc())
            ]
            out[f"axes {i} {a} ticks"] = [t.get_window_extent(r) for t in drawn]
            for what, text in (("label", axis.label), ("offset", axis.get_offset_text())):
                if text.get_visible() and text.get_text():
                    out[f"axes {i} {a} {what}"] = [text.get_window_extent(r)]
        if ax.title.get_text():
            out[f"axes {i} title"] = [ax.title.get_window_extent(r)]
    for j, leg in enumerate(fig.legends):
        out[f"legend {j}"] = [leg.get_window_extent(r)]
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_every_text_fits_in_the_figure_and_none_overlaps_another(case):
    fig = build(case)
    groups = texts(fig)
    width, height = fig.bbox.width, fig.bbox.height
    assert groups["axes 0 x label"] and groups["axes 0 y label"] and groups["axes 0 title"]
    for name, boxes in groups.items():
        for b in boxes:
            assert 0 <= b.x0 and b.x1 <= width and 0 <= b.y0 and b.y1 <= height, f"{name} {b.bounds} outside"
    names = list(groups)
    for i, one in enumerate(names):
        for other in names[i + 1 :]:
            for b1 in groups[one]:
                for b2 in groups[other]:
                    assert not b1.overlaps(b2), f"{one} {b1.bounds} overlaps {other} {b2.bounds}"
    for ax in fig.axes:  # and the axes themselves stay clear of the tick labels and titles of the others
        box = ax.get_window_extent()
        for name, boxes in groups.items():
            if name.endswith(("label", "title", "legend 0")):
                assert all(not box.overlaps(b) for b in boxes), f"{name} over an axes"


def test_the_title_is_wrapped_to_the_axes_width():
    fig = build("hist-long-title")
    title = fig.axes[0].title
    assert title.get_text().replace("\n", " ") == f"final end-effector error: 50 ok, 0 failed of 50 points {LONG_TITLE}"
    assert title.get_text().count("\n") >= 2  # the head line and the long one, broken at a space
    fig.canvas.draw()
    assert title.get_window_extent().width <= fig.axes[0].get_window_extent().width


def test_a_legend_too_wide_for_one_row_takes_more_rows():
    fig = build("map-fine")
    fig.canvas.draw()
    (leg,) = fig.legends
    assert len(leg.get_texts()) == 6  # no "ok" entry on a map: every status of the sweep, counted
    assert leg.get_window_extent().width <= fig.bbox.width


def labelled_ticks(axis) -> list[tuple[float, str]]:  # type: ignore[no-untyped-def]
    """(location, label) of the ticks that ``axis`` draws with a label."""
    ticks = [*axis.get_major_ticks(), *axis.get_minor_ticks()]
    return sorted(
        (t.get_loc(), t.label1.get_text()) for t in ticks if t.label1.get_text() and in_view(axis, t.get_loc())
    )


@pytest.mark.parametrize("case", ["curve", "curve-narrow", "curve-wide", "map-failed", "map-fine"])
def test_log_tick_labels_are_plain_text_that_reads_back_as_the_tick(case):
    fig = build(case)
    fig.canvas.draw()
    axis = fig.axes[0].yaxis if case.startswith("curve") else fig.axes[1].yaxis  # the log axis / colour bar
    ticks = labelled_ticks(axis)
    assert len(ticks) >= 2, ticks  # at least two labelled values to read the scale by
    for loc, label in ticks:
        assert "$" not in label and "\\" not in label  # no mathtext
        assert float(label) == pytest.approx(loc, rel=1e-5), (label, loc)
    assert len({label for _, label in ticks}) == len(ticks)  # no two ticks read the same


def test_log_tick_labels_of_the_benchmark_curve():
    fig = build("curve")
    fig.canvas.draw()
    assert [label for _, label in labelled_ticks(fig.axes[0].yaxis)] == ["1e-6", "1e-5"]


def test_the_png_is_the_drawn_figure_without_loss(tmp_path):
    from PIL import Image

    t, vary, samples, title = CASES["map-failed"]
    path = figure.plot_sweep(t, sw.parse_ranges(vary), samples, tmp_path / "sweep.png", title=title)
    fig = build("map-failed")
    fig.canvas.draw()
    drawn = np.asarray(fig.canvas.buffer_rgba())
    assert (drawn[..., 3] == 255).all()  # an opaque figure: its RGB is all there is
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (960, 744)  # 8 x 6.2 in at 120 dpi
        assert np.array_equal(np.asarray(im.convert("RGB")), drawn[..., :3])


def closing_stack(seconds: float, error: BaseException | None, log: list[str]) -> contextlib.ExitStack:
    def close() -> None:
        time.sleep(seconds)
        log.append("closed")
        if error is not None:
            raise error

    stack = contextlib.ExitStack()
    stack.callback(close)
    return stack


def test_the_fold_runs_while_the_cluster_closes_and_returns_once_it_is_closed():
    # each side waits to see the other one running: run one after the other, one would wait in vain
    fold_started, close_started = threading.Event(), threading.Event()
    log: list[tuple[str, bool]] = []

    def close() -> None:
        close_started.set()
        log.append(("the close saw the fold running", fold_started.wait(10)))

    def fold() -> str:
        assert threading.current_thread() is threading.main_thread()
        fold_started.set()
        log.append(("the fold saw the close running", close_started.wait(10)))
        return "table"

    stack = contextlib.ExitStack()
    stack.callback(close)
    assert cluster.finish(cluster.Closing(stack), fold) == "table"
    assert sorted(log) == [("the close saw the fold running", True), ("the fold saw the close running", True)]


def test_an_error_closing_the_cluster_is_raised_after_the_fold():
    log: list[str] = []
    with pytest.raises(RuntimeError, match="scheduler went away"):
        cluster.finish(cluster.Closing(closing_stack(0.0, RuntimeError("scheduler went away"), log)), lambda: 1)
    assert log == ["closed"]


def test_an_error_of_the_fold_is_raised_with_the_closes_error_noted():
    log: list[str] = []

    def fold() -> None:
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full") as info:
        cluster.finish(cluster.Closing(closing_stack(0.1, RuntimeError("scheduler went away"), log)), fold)
    assert log == ["closed"]  # waited for the close even so
    assert any("scheduler went away" in note for note in info.value.__notes__)


def test_finish_without_a_cluster_just_folds():
    assert cluster.finish(None, lambda: 42) == 42


@pytest.mark.slow
def test_a_sweep_on_its_own_cluster_returns_with_the_workers_gone(tmp_path):
    text = (REPO / "models" / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{REPO / "models" / "micro_macro_4link.urdf"}"')
    text = text.replace("settle = 15.0", "settle = 2.0").replace("velocity = 1e-6", "velocity = 1e-2")
    (tmp_path / "cheap.toml").write_text(text)
    res = mm.sweep(str(tmp_path / "cheap.toml"), {"payload_mass": (11.0, 12.0, 2)}, workers=1, out=tmp_path / "s")
    assert multiprocessing.active_children() == []  # the nanny and its worker have exited
    assert res.summary["done"] == 2 and (tmp_path / "s" / "sweep.parquet").is_file()
    with open(tmp_path / "s" / "sweep.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert 0 < res.fold_s < res.elapsed_s - res.startup_s
