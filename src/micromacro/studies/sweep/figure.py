"""The sweep's figure, ``sweep.png``: final end-effector error over the varied parameters (a map
for two, a curve for one, the distribution of log10 final error for samples or more than two),
the failed points marked by status."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from ...files import write_atomic
from ...results.status import Status
from .spec import Range

DPI = 120  # sweep.png's resolution [dots per inch]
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
    """Import what :func:`plot_sweep` uses (matplotlib's figure, Agg canvas and colours) and
    build matplotlib's mathtext parser with its fonts (the log axis's labels are mathtext):
    the one-time part of the first figure in a process, about a second there."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.colors import LogNorm  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401
    from matplotlib.font_manager import FontProperties

    RendererAgg(8, 8, DPI).mathtext_parser.parse(r"$\mathdefault{10^{-6}}$", DPI, FontProperties())


def plot_sweep(
    table: Any, ranges: list[Range], samples: int | None, path: str | os.PathLike[str], title: str = ""
) -> Path:
    """Final end-effector error over the sweep: a map (log colour scale, each cell labelled
    with its value) for a grid of two parameters, the error against the parameter for one, the
    distribution of log10 error for samples (or more than two parameters). Failed points are
    marked (x, by status)."""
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
    ax = fig.subplots()

    def mark_failed(x: np.ndarray, y: np.ndarray) -> None:
        for st in failed:
            sel = status == st
            m, c = _FAILED_STYLE.get(st, ("x", "tab:red"))
            ax.scatter(x[sel], y[sel], marker=m, c=c, s=45, linewidths=1.5, label=f"{st} ({counts[st]})", zorder=3)

    if kind == "map":
        rx, ry = dims
        xs = np.linspace(rx.lo, rx.hi, int(rx.n))  # type: ignore[arg-type]
        ys = np.linspace(ry.lo, ry.hi, int(ry.n))  # type: ignore[arg-type]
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
            cbar = fig.colorbar(mesh, ax=ax, extend="min" if lo < vmin else "neither")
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
    if failed and kind != "hist":
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=len(failed) + 1, fontsize=8, frameon=False)
    head = f"final end-effector error: {int(ok.sum())} ok, {int((~ok).sum())} failed of {len(table)} points"
    ax.set_title(f"{head}\n{title}" if title else head, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    write_atomic(path, buf.getvalue())
    return Path(path)


def _half_step(v: np.ndarray) -> float:
    return float(v[1] - v[0]) / 2 if len(v) > 1 else 0.5
