"""The sweep's figure, ``sweep.png``: final end-effector error over the varied parameters (a map
for two, a curve for one, the distribution of log10 final error for samples or more than two),
the failed points marked by status."""

from __future__ import annotations

import io
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ...files import write_atomic
from ...results.status import Status
from .spec import Range

if TYPE_CHECKING:
    from matplotlib.axis import Axis

DPI = 120  # sweep.png's resolution [dots per inch]
PAD = 8.0  # [pt] between the figure's edge and its texts
TITLE_SIZE = 9.0  # [pt]
PNG_COMPRESSION = 1  # zlib level of sweep.png (1 fastest ... 9 smallest)
_EXPONENT = re.compile(r"e([+-])0*(\d)")  # "1e-06" -> "1e-6"
_UNITS = {  # of the scenario parameters (``<link>_length`` [m] and ``<link>_EI`` [N m^2] by suffix)
    "payload_mass": "kg",
    "damping": "-",
    "kp": "1/s^2",
    "kv": "1/s",
    "macro_kp": "1/s^2",
    "macro_kd": "1/s",
    "motion_time": "s",
}
# failed points: marker and colour by status
_FAILED_STYLE = {
    Status.OUT_OF_REACH: ("x", "tab:red"),
    Status.DIVERGED: ("X", "black"),
    Status.UNSETTLED: ("s", "tab:gray"),
    Status.SINGULAR: ("+", "tab:purple"),
    Status.INFEASIBLE: ("x", "tab:orange"),
    Status.ERROR: ("*", "tab:orange"),
}


def _label(name: str) -> str:
    unit = _UNITS.get(name) or ("m" if name.endswith("_length") else "N m^2" if name.endswith("_EI") else "")
    return f"{name} [{unit}]" if unit else name


def load_figure_libraries() -> None:
    """Import what :func:`plot_sweep` uses (matplotlib's figure, Agg canvas, colours and tick
    formatters) and load the font its texts are measured and drawn in: the one-time part of
    the first figure in a process, most of a second there."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.colors import LogNorm  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401
    from matplotlib.font_manager import FontProperties
    from PIL.PngImagePlugin import PngInfo  # noqa: F401

    RendererAgg(8, 8, DPI).get_text_width_height_descent("1e-6", FontProperties(), ismath=False)


def plot_sweep(
    table: Any, ranges: list[Range], samples: int | None, path: str | os.PathLike[str], title: str = ""
) -> Path:
    """Write :func:`sweep_figure` to ``path`` (PNG at :data:`DPI`, atomically): drawn on its Agg
    canvas and encoded by Pillow (matplotlib's own PNG writer) as opaque RGB, the figure's
    background being white, with zlib's fastest level (:data:`PNG_COMPRESSION`): about half the
    encoding time of an RGBA image at the default level, for a file of about the same size."""
    from matplotlib import __version__ as mpl_version
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    fig = sweep_figure(table, ranges, samples, title)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    info = PngInfo()
    info.add_text("Software", f"micromacro (matplotlib {mpl_version})")
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="png", compress_level=PNG_COMPRESSION, pnginfo=info, dpi=(DPI, DPI))
    write_atomic(path, buf.getvalue())
    return Path(path)


def sweep_figure(table: Any, ranges: list[Range], samples: int | None, title: str = "") -> Any:
    """Final end-effector error over the sweep, as a matplotlib Figure on an Agg canvas: a map
    (log colour scale, each cell labelled with its value) for a grid of two parameters, the error
    against the parameter for one, the distribution of log10 error for samples (or more than two
    parameters). Failed points are marked (x, by status). The layout is computed from the texts
    the figure holds (:func:`_fit`), not by matplotlib's tight layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    status = table["status"].astype(str).to_numpy()
    ok = status == Status.OK
    err = table["final_error_m"].to_numpy(dtype=float)
    good = ok & np.isfinite(err) & (err > 0)
    dims = [r for r in ranges if samples is not None or (r.n or 1) > 1]
    failed = sorted(set(status[~ok]))
    counts = {st: int((status == st).sum()) for st in failed}
    kind = "map" if samples is None and len(dims) == 2 else "curve" if samples is None and len(dims) == 1 else "hist"
    # a Figure on its own Agg canvas: no pyplot (its import, its global figure list and backend);
    # at the output's dpi, so that the layout and the saved image measure each text once
    fig = Figure(figsize=(8.0, 6.2) if kind == "map" else (7.5, 5.2), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.15, 0.72 if kind == "map" else 0.82, 0.72))  # placed by _fit below
    cbar = None

    def mark_failed(x: np.ndarray, y: np.ndarray) -> None:
        for st in failed:
            sel = status == st
            m, c = _FAILED_STYLE.get(st, ("x", "tab:red"))
            ax.scatter(x[sel], y[sel], marker=m, c=c, s=45, linewidths=1.5, label=f"{st} ({counts[st]})", zorder=3)

    if kind == "map":
        rx, ry = dims
        xs = np.linspace(rx.lo, rx.hi, rx.grid_n)
        ys = np.linspace(ry.lo, ry.hi, ry.grid_n)
        x, y = table[rx.name].to_numpy(dtype=float), table[ry.name].to_numpy(dtype=float)
        ix = np.clip(np.searchsorted(xs, x - 1e-12 * max(1.0, abs(rx.hi))), 0, len(xs) - 1)
        iy = np.clip(np.searchsorted(ys, y - 1e-12 * max(1.0, abs(ry.hi))), 0, len(ys) - 1)
        grid = np.full((len(ys), len(xs)), np.nan)
        grid[iy[good], ix[good]] = err[good]
        if good.any():
            lo, hi = float(err[good].min()), float(err[good].max())
            vmin = max(lo, hi * 1e-6)  # an exact-model point (1e-16 m) would flatten the scale
            norm = LogNorm(vmin=vmin, vmax=hi if hi > vmin else vmin * 10)
            mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(grid), norm=norm, shading="nearest", cmap="viridis")
            cax = fig.add_axes((0.88, 0.15, 0.03, 0.72))
            cbar = fig.colorbar(mesh, cax=cax, extend="min" if lo < vmin else "neither", format=_plain_log())
            cbar.ax.yaxis.set_minor_formatter(_plain_log(label_only_base=False))
            cbar.set_label("final end-effector error [m]")
            if grid.size <= 400:
                for j, i in zip(iy[good], ix[good], strict=True):
                    v = grid[j, i]
                    dark = norm(max(v, vmin)) < 0.55
                    ax.text(xs[i], ys[j], f"{v:.0e}".replace("e-0", "e-"), ha="center", va="center", fontsize=6.5,
                            color="white" if dark else "black")  # fmt: skip
        mark_failed(x, y)
        if len(xs) <= 12:
            ax.set_xticks(xs, [f"{v:g}" for v in xs])
        if len(ys) <= 12:
            ax.set_yticks(ys, [f"{v:g}" for v in ys])
        ax.set_xlim(xs[0] - _half_step(xs), xs[-1] + _half_step(xs))
        ax.set_ylim(ys[0] - _half_step(ys), ys[-1] + _half_step(ys))
        ax.set_xlabel(_label(rx.name))
        ax.set_ylabel(_label(ry.name))
    elif kind == "curve":
        (r,) = dims
        x = table[r.name].to_numpy(dtype=float)
        ax.semilogy(x[good], err[good], "o-", ms=4, color="tab:blue", label=f"ok ({int(good.sum())})")
        # plain-text labels ("1e-6", and "2e-6" ... only when the axis spans about a decade)
        ax.yaxis.set_major_formatter(_plain_log())
        ax.yaxis.set_minor_formatter(_plain_log(label_only_base=False))
        floor = float(err[good].min()) if good.any() else 1e-9
        mark_failed(x, np.full(len(x), floor))
        ax.set_xlabel(_label(r.name))
        ax.set_ylabel("final end-effector error [m]")
        ax.grid(True, which="both", alpha=0.3)
    else:
        if good.any():
            ax.hist(np.log10(err[good]), bins=max(5, min(50, 2 * int(np.sqrt(good.sum())))), color="tab:blue")
        ax.set_xlabel("log10(final end-effector error [m])")
        ax.set_ylabel("points")
        text = f"{int(good.sum())} ok" + "".join(f"\n{counts[st]} {st}" for st in failed)
        ax.text(0.98, 0.95, text, transform=ax.transAxes, ha="right", va="top", fontsize=9)
    head = f"final end-effector error: {int(ok.sum())} ok, {int((~ok).sum())} failed of {len(table)} points"
    _fit(fig, ax, cbar, f"{head}\n{title}" if title else head, legend=bool(failed) and kind != "hist")
    return fig


def _plain_log(label_only_base: bool = True) -> Any:
    """A formatter of log-axis tick labels in plain text, as the map's cells are labelled
    (``1e-6``, ``2.5e-6``; up to six significant digits): no mathtext to parse and lay out.
    Which ticks are labelled is matplotlib's :class:`~matplotlib.ticker.LogFormatter` rule (the
    decades; with ``label_only_base`` False, minor ticks too when the axis spans about a decade
    or less)."""
    from matplotlib.ticker import LogFormatter

    class PlainLog(LogFormatter):
        def __call__(self, x: float, pos: int | None = None) -> str:
            if not super().__call__(x, pos):  # a tick the rule leaves unlabelled
                return ""
            return _EXPONENT.sub(r"e\1\2", f"{x:.6g}").replace("e+", "e")

    return PlainLog(labelOnlyBase=label_only_base)


def _in_view(locator: Any) -> Any:
    """``locator``'s ticks inside its axis's view only. matplotlib makes a tick (two marks, a
    grid line, two labels) for every location a locator returns, and its locators return some
    beyond the view (a log axis's: a decade on each side, eight minor ticks each), to be hidden
    at every draw; this keeps only those drawn."""
    from matplotlib.ticker import Locator

    class InView(Locator):
        def __init__(self, base: Any) -> None:
            self.base = base

        def set_axis(self, axis: Any) -> None:
            super().set_axis(axis)
            self.base.set_axis(axis)

        def __call__(self) -> Any:
            return self.inside(self.base(), *cast("Axis", self.axis).get_view_interval())  # set before a call

        def tick_values(self, vmin: float, vmax: float) -> Any:
            return self.inside(self.base.tick_values(vmin, vmax), vmin, vmax)

        def nonsingular(self, v0: float, v1: float) -> tuple[float, float]:
            return self.base.nonsingular(v0, v1)

        def view_limits(self, vmin: float, vmax: float) -> tuple[float, float]:
            return self.base.view_limits(vmin, vmax)

        def inside(self, locs: Any, vmin: float, vmax: float) -> Any:
            locs = np.asarray(locs, dtype=float)
            axis = cast("Axis | None", self.axis)  # a colorbar's or an axes' Axis (set_axis)
            to = axis.get_transform() if axis is not None else None
            with np.errstate(all="ignore"):
                (a, b), v = (to.transform([vmin, vmax]), to.transform(locs)) if to else ((vmin, vmax), locs)
            a, b = min(a, b), max(a, b)
            tol = 1e-9 * (b - a)
            return locs[np.isfinite(v) & (v >= a - tol) & (v <= b + tol)]

    return InView(locator)


def _fit(fig: Any, ax: Any, cbar: Any, title: str, legend: bool) -> None:
    """Place ``ax`` (and the colour bar ``cbar``, right of it), the wrapped ``title`` above and,
    with ``legend``, the legend of ``ax``'s points centred below, so that every text fits in the
    figure with a margin of :data:`PAD`: the margins are measured from the texts themselves (the
    tick labels the axes' locators and formatters give, the axis labels, the title, the legend),
    twice, as the number of ticks follows the axes' size. Much cheaper than a tight layout,
    which lays out every tick (minor ones too) to find the same margins."""
    from matplotlib import rcParams
    from matplotlib.font_manager import FontProperties
    from matplotlib.text import Text
    from matplotlib.ticker import FixedLocator

    for axis in (ax.xaxis, ax.yaxis):
        for get, put in ((axis.get_major_locator, axis.set_major_locator),
                         (axis.get_minor_locator, axis.set_minor_locator)):  # fmt: skip
            if not isinstance(get(), FixedLocator):  # fixed ticks keep their labels' order
                put(_in_view(get()))
    if cbar is not None:
        cbar.locator = _in_view(cbar.locator)
        cbar.minorlocator = _in_view(cbar.minorlocator)
    renderer = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height  # [px]
    px = fig.dpi / 72.0  # [px/pt]
    pad = PAD * px
    fonts = {
        "x": FontProperties(size=rcParams["xtick.labelsize"]),
        "y": FontProperties(size=rcParams["ytick.labelsize"]),
    }
    fonts["title"] = FontProperties(size=TITLE_SIZE)

    probe = Text()  # measures as the figure's own texts do, through matplotlib's cache of text
    probe.set_figure(fig)  # metrics: the drawing then finds every tick label measured already

    def text_size(text: str, font: str) -> tuple[float, float]:
        """Width and height [px] of one line of ``text`` in ``font``."""
        probe.set_text(text)
        probe.set_fontproperties(fonts[font])
        box = probe.get_window_extent(renderer)
        return float(box.width), float(box.height)

    def tick_labels(axis: Any, a: str) -> tuple[float, float, float]:
        """The widest and the tallest tick label of ``axis`` [px] (its labelled major and minor
        ticks), and the height of its offset text (``1e6``, ``+1000``), 0 when it has none."""
        labels, offset = [], ""
        for locator, formatter in ((axis.get_major_locator(), axis.get_major_formatter()),
                                   (axis.get_minor_locator(), axis.get_minor_formatter())):  # fmt: skip
            labels += [s for s in formatter.format_ticks(locator()) if s]
            offset = offset or formatter.get_offset()
        sizes = [text_size(s, a) for s in labels] or [(0.0, 0.0)]
        return max(w for w, _ in sizes), max(h for _, h in sizes), text_size(offset, a)[1] if offset else 0.0

    def extent(text: Any, rotated: bool = False) -> float:
        """The height of ``text`` [px] (its width when ``rotated``: a y axis's label)."""
        if not text.get_text():
            return 0.0
        box = text.get_window_extent(renderer)
        return float(box.width if rotated else box.height)

    def room(a: str) -> float:  # a tick mark and its pad [px]
        if a == "x":
            return float(rcParams["xtick.major.size"] + rcParams["xtick.major.pad"]) * px
        return float(rcParams["ytick.major.size"] + rcParams["ytick.major.pad"]) * px

    labelpad = rcParams["axes.labelpad"] * px
    handles, names = ax.get_legend_handles_labels() if legend else ([], [])
    leg = None
    if handles:
        ncol = len(handles)
        while True:  # one row if it fits, else as few rows as fit
            leg = fig.legend(handles, names, loc="lower center", ncol=ncol, fontsize=8, frameon=False, borderaxespad=0)
            if ncol == 1 or leg.get_window_extent(renderer).width <= width - 2 * pad:
                break
            leg.remove()
            ncol = (ncol + 1) // 2
    legend_h = float(leg.get_window_extent(renderer).height) + 2 * labelpad if leg is not None else 0.0
    ylabel_w = extent(ax.yaxis.label, rotated=True) + labelpad
    xlabel_h = extent(ax.xaxis.label) + labelpad
    gap, bar = 0.15 * fig.dpi, 0.2 * fig.dpi  # between the axes and the colour bar, its width [px]
    for _ in range(2):
        xw, xh, xoff = tick_labels(ax.xaxis, "x")
        yw, _, yoff = tick_labels(ax.yaxis, "y")
        left = pad + ylabel_w + yw + room("y")
        right = pad + xw / 2  # the last x tick label may be centred on the axes' right edge
        if cbar is not None:
            cw, _, _ = tick_labels(cbar.ax.yaxis, "y")
            right = max(right, gap + bar + room("y") + cw + labelpad + extent(cbar.ax.yaxis.label, rotated=True) + pad)
        bottom = pad + legend_h + xlabel_h + xh + room("x") + xoff
        lines = _wrap(title, lambda s: text_size(s, "title")[0], width - left - right)
        top = pad + extent(ax.set_title(lines, fontsize=TITLE_SIZE)) + rcParams["axes.titlepad"] * px + yoff
        w, h = width - left - right, height - bottom - top
        ax.set_position((left / width, bottom / height, w / width, h / height))
        if cbar is not None:
            cbar.ax.set_position(((left + w + gap) / width, bottom / height, bar / width, h / height))
    # the title and the axis labels where the margins above put them, rather than found from the
    # tick labels' extents at each draw, as matplotlib does for a title or label it places itself
    ax.set_title(lines, fontsize=TITLE_SIZE, y=1.0 + yoff / h)  # (a y of its own: not moved at the draw)
    figure = fig.transFigure
    ax.yaxis.set_label_coords((left - room("y") - yw - labelpad) / width, (bottom + h / 2) / height, figure)
    ax.xaxis.set_label_coords((left + w / 2) / width, (bottom - room("x") - xh - labelpad) / height, figure)
    if cbar is not None:
        x = (left + w + gap + bar + room("y") + cw + labelpad) / width
        cbar.ax.yaxis.set_label_coords(x, (bottom + h / 2) / height, figure)
    if leg is not None:  # centred under the axes, as far as the figure's width allows
        half = float(leg.get_window_extent(renderer).width) / 2
        x = min(max(left + w / 2, pad + half), width - pad - half)
        leg.set_bbox_to_anchor((x / width, pad / height), transform=figure)


def _wrap(text: str, measure: Any, room: float) -> str:
    """``text`` with each line broken at spaces so that ``measure(line)`` [px] is at most ``room``
    (a single word longer than that stays whole)."""
    out = []
    for line in text.split("\n"):
        if measure(line) <= room:
            out.append(line)
            continue
        words = line.split(" ")
        cur = words[0]
        for word in words[1:]:
            if measure(f"{cur} {word}") <= room:
                cur = f"{cur} {word}"
            else:
                out.append(cur)
                cur = word
        out.append(cur)
    return "\n".join(out)


def _half_step(v: np.ndarray) -> float:
    return float(v[1] - v[0]) / 2 if len(v) > 1 else 0.5
