"""The controller comparison's report: its rows as JSON values, a Markdown table and a figure.

:func:`micromacro.studies.controller_comparison.compare_controllers` makes the rows (one dict per
controller, its run under ``"result"`` and its series under ``"trace"``, a :class:`Trace`);
:func:`json_rows` drops those two, :func:`table` writes the rows as Markdown (:data:`COLUMNS`),
:func:`plot` draws the traces. ``micromacro compare --controllers ...`` prints and writes them.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path as FilePath
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..results.status import Status

Array = NDArray[np.float64]

COLUMNS = (  # (row key, title, format) of the table after the controller and status
    ("start_error_m", "path error at the start [m]", ".2e"),
    ("peak_error_m", "peak path error [m]", ".2e"),
    ("final_error_m", "final path error [m]", ".2e"),
    ("peak_macro_deviation_m", "peak macro-tip deviation [m]", ".3f"),
    ("peak_macro_tip_from_reference_m", "peak macro tip from reference [m]", ".3f"),
    ("settle_time_s", "settle time [s]", ".2f"),
    ("peak_macro_torque_nm", "peak macro torque [N m]", ".0f"),
    ("peak_micro_torque_nm", "peak micro torque [N m]", ".1f"),
    ("spectral_radius", "spectral radius at the rate", ".4f"),
    ("lowest_stable_rate_hz", "lowest stable rate [Hz]", ",.0f"),
)


class Trace(NamedTuple):
    """A run's series the plot draws, at its output times.

    Attributes:
        t: times [s] (N,).
        error: the path error [m] (N,) (:func:`micromacro.studies.controller_comparison.path_error`).
        from_reference: the macro tip's distance from the reference's [m] (N,).
    """

    t: Array
    error: Array
    from_reference: Array


NOT_JSON = ("result", "trace")  # a row's Python-only values (:func:`json_rows` drops them)


def json_rows(rows: Iterable[dict[str, object]]) -> list[dict[str, object]]:
    """The rows without their runs (:data:`NOT_JSON`), as JSON values (inf and NaN as null)."""

    def plain(v: object) -> object:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    return [{k: plain(v) for k, v in r.items() if k not in NOT_JSON} for r in rows]


def _cell(value: object, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return "unstable"
    return format(value, fmt)


def status_cell(r: dict[str, object]) -> str:
    """The status, with the time [s] of a failure."""
    at = r.get("time_s")
    return str(r["status"]) + (f" at {float(at):.4f} s" if isinstance(at, float | int) else "")


def table(rows: Sequence[dict[str, object]], *, notes: bool = True) -> str:
    """The rows as a Markdown table, one line per controller (with a case column when there are
    several cases). "-": not measured (the run failed); a settle time "> S": the run ended outside
    the band S seconds after the motion; a lowest stable rate "unstable": not stable up to 1 MHz.
    With ``notes``, a list after the table gives the message of each row that ended neither
    ``ok`` nor ``diverged`` (a baseline that cannot be built, a compensation out of reach)."""
    several = len({str(r["case"]) for r in rows}) > 1
    head = [*(["case"] if several else []), "controller", "status", *(title for _, title, _ in COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [*([str(r["case"])] if several else []), str(r["controller"]), status_cell(r)]
        for key, _, fmt in COLUMNS:
            v = r.get(key)
            if key == "settle_time_s" and v is None and r.get("status") == Status.OK:
                settle = r["settle_s"]  # [s] a number
                cells.append(f"> {settle:g}")
            else:
                cells.append(_cell(v, fmt))
        lines.append("| " + " | ".join(cells) + " |")
    explained = [r for r in rows if r["status"] not in (Status.OK, Status.DIVERGED) and r.get("message")]
    if notes and explained:
        lines.append("")
        for r in explained:
            where = f"{r['case']}, " if several else ""
            lines.append(f"- {where}{r['controller']}: {r['message']}")
    return "\n".join(lines)


def plot(rows: Sequence[dict[str, object]], path: str | os.PathLike[str], title: str = "") -> FilePath:
    """Two panels of the rows' runs against time [s], log scale, one line per controller: the path
    error [m] and the macro tip's distance from the reference's macro tip [m]; a failed run
    is named in the legend with its status. Written to ``path`` as a PNG (returned).

    Raises:
        OSError: the file cannot be written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..files import write_atomic

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    for k, r in enumerate(rows):
        label = str(r["controller"])
        trace = r.get("trace")
        if not isinstance(trace, Trace):
            axes[0].plot([], [], color=f"C{k}", label=f"{label}: {status_cell(r)}")
            continue
        axes[0].semilogy(trace.t, np.maximum(trace.error, 1e-16), color=f"C{k}", lw=1.0, label=label)
        axes[1].semilogy(trace.t, np.maximum(trace.from_reference, 1e-16), color=f"C{k}", lw=1.0, label=label)
    motion = rows[0].get("motion_time_s") if rows else None
    for ax, what in zip(axes, ("path error [m]", "macro tip from the reference's macro tip [m]"), strict=True):
        if isinstance(motion, float):
            ax.axvline(motion, color="0.6", ls=":", label="end of motion")
        ax.set(xlabel="t [s]", ylabel="[m]", title=what)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return FilePath(path)


__all__ = ["COLUMNS", "NOT_JSON", "Trace", "json_rows", "plot", "status_cell", "table"]
