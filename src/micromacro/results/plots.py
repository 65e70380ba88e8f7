"""Figures with the paper's content (matplotlib): built as :class:`matplotlib.figure.Figure`
objects outside pyplot (no figure is left open, the backend in use is neither read nor changed)
and written as PNG."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import ParameterError
from ..files import write_atomic

if TYPE_CHECKING:  # result.py imports this module (SimulationResult.plot, .to_dataframe)
    from matplotlib.figure import Figure

    from .result import SimulationResult

_AXES = "xyz"
PNG_BYTES = 160_000  # [bytes] about what plot_result writes (155 kB for fig3a), for the free-space check
__all__ = [
    "motion_figure",
    "overlay_figure",
    "plot_motion",
    "plot_overlay",
    "plot_result",
    "result_figure",
    "torque_traces",
    "view_plane",
    "write_png",
]


def torque_traces(result: SimulationResult) -> list[tuple[str, np.ndarray, float | None]]:
    """(actuator, its applied torque [N m] (N,), its limit [N m] or None) for U's actuators, then
    C's, named from the metadata (the controller's constraint joints, the torque record's
    actuators; ``U<i>`` / ``C<i>`` and no limits when the metadata lacks them)."""
    torque = result.metadata.get("torque")
    torque = torque if isinstance(torque, dict) else {}
    ctrl = result.metadata.get("controller")
    c_names = list(ctrl.get("constraint_joints", [])) if isinstance(ctrl, dict) else []
    actuators = list(torque.get("actuators", []))
    limits = dict(zip(actuators, torque.get("limit", [None] * len(actuators)), strict=True))
    u_names = [a for a in actuators if a not in c_names]
    if len(u_names) != result.U.shape[1] or len(c_names) != result.C.shape[1]:
        u_names = [f"U{i + 1}" for i in range(result.U.shape[1])]
        c_names = [f"C{i + 1}" for i in range(result.C.shape[1])]
    return [
        (name, column, limits.get(name))
        for names, values in ((u_names, result.U), (c_names, result.C))
        for name, column in zip(names, values.T, strict=True)
    ]


def _figure(width: float, height: float) -> Figure:
    """A new Figure of ``width`` x ``height`` [in], not registered with pyplot, that a notebook
    displays as its PNG (``_repr_png_``: IPython shows a Figure built outside pyplot as text
    otherwise, when no cell has imported pyplot)."""
    from matplotlib.figure import Figure

    class ShownFigure(Figure):
        def _repr_png_(self) -> bytes:
            import io

            buffer = io.BytesIO()
            self.savefig(buffer, format="png", dpi=100)
            return buffer.getvalue()

    return ShownFigure(figsize=(width, height))


def view_plane(result: SimulationResult) -> tuple[int, int]:
    """The two world axes (indices, ascending) along which the desired path, the end-effector and
    the macro tip range farthest: x-y for a planar arm, the plane of the motion otherwise."""
    points = np.vstack([result.desired, result.ee, result.macro_tip, result.reference_macro_tip])
    spread = np.ptp(points, axis=0)
    i, j = sorted(int(k) for k in np.argsort(-spread, kind="stable")[:2])
    return i, j


def motion_figure(result: SimulationResult, title: str = "") -> Figure:
    """Three panels for a run without the constraint controller: the coordinates against time
    (joint angles [rad], modal amplitudes [m]), every actuator's torque [N m] and the recorded
    frames' (or the end-effector's) world coordinates [m] against time; laid out."""
    names = result.metadata.get("coordinates")
    names = names if isinstance(names, list) and len(names) == result.q.shape[1] else []
    fig = _figure(16, 4.6)
    axes = fig.subplots(1, 3)
    for k in range(result.q.shape[1]):
        axes[0].plot(result.t, result.q[:, k], lw=1.0, label=names[k] if names else f"q{k}")
    axes[0].set(xlabel="t [s]", ylabel="[rad, m]", title="coordinates")
    actuators = result.metadata.get("actuators")
    actuators = actuators if isinstance(actuators, list) and len(actuators) == result.U.shape[1] else []
    for k in range(result.U.shape[1]):
        axes[1].plot(result.t, result.U[:, k], lw=1.0, label=actuators[k] if actuators else f"tau{k}")
    axes[1].set(xlabel="t [s]", ylabel="[N m]", title="actuator torques")
    frames = result.frames or {str(result.metadata.get("end_effector_frame", "end-effector")): result.ee}
    for name, xyz in frames.items():
        for c, axis in enumerate("xyz"):
            if np.ptp(xyz[:, c]) > 0 or c < 2:
                axes[2].plot(result.t, xyz[:, c], lw=1.0, label=f"{name} {axis}")
    axes[2].set(xlabel="t [s]", ylabel="[m]", title="frames in the world")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize=7)
    if clean_title(title):
        fig.suptitle(clean_title(title), fontsize=10)
    fig.tight_layout()
    fig.tight_layout()  # a second pass settles the layout (the PNG this figure has always been)
    return fig


def plot_motion(result: SimulationResult, path: str | os.PathLike[str], title: str = "") -> Path:
    """:func:`motion_figure` written to ``path`` as a PNG (atomically); returns ``path``."""
    return write_png(motion_figure(result, title), path, dpi=110)


def result_figure(result: SimulationResult, title: str = "") -> Figure:
    """The figure of :func:`plot_result` (and of :meth:`SimulationResult.plot`), laid out. For the
    constraint controller four panels: the end-effector path against the desired path in the
    workspace, the macro tip against the rigid reference's macro tip (both in
    :func:`view_plane`), the tracking error [m] against time [s] and the applied torques U, C
    [N m] against time with their limits (:func:`torque_traces`); for any other controller
    :func:`motion_figure`."""
    if not result.constrained:
        return motion_figure(result, title)
    a, b = view_plane(result)
    fig = _figure(20, 4.6)
    axes = fig.subplots(1, 4)
    ax = axes[0]
    ax.plot(result.desired[:, a], result.desired[:, b], "k--", lw=2, label="desired path")
    ax.plot(result.ee[:, a], result.ee[:, b], "C0", lw=1.2, label="end-effector")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXES[a]} [m]")
    ax.set_ylabel(f"{_AXES[b]} [m]")
    ax.set_title("end-effector in the workspace")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    ax.plot(
        result.reference_macro_tip[:, a],
        result.reference_macro_tip[:, b],
        "k--",
        lw=2,
        label="rigid reference macro tip",
    )
    ax.plot(
        result.macro_tip_rigid[:, a],
        result.macro_tip_rigid[:, b],
        "C2:",
        lw=1.2,
        label="macro tip if links were rigid",
    )
    ax.plot(result.macro_tip[:, a], result.macro_tip[:, b], "C3", lw=1.2, label="actual macro tip")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXES[a]} [m]")
    ax.set_ylabel(f"{_AXES[b]} [m]")
    ax.set_title(f"macro tip (peak deviation {1e3 * result.macro_deviation.max():.0f} mm)")
    ax.legend(loc="best", fontsize=8)
    ax = axes[2]
    err = np.maximum(result.error, 1e-16)
    ax.semilogy(result.t, err, "C0", label="|delta| end-effector")
    ax.semilogy(result.t, np.maximum(result.macro_deviation, 1e-16), "C3", alpha=0.7, label="macro-tip deviation")
    desired_path = result.metadata.get("path")
    motion = desired_path.get("w") if isinstance(desired_path, dict) else None
    if motion:
        ax.axvline(np.pi / float(motion), color="0.6", ls=":", label="end of motion")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[m]")
    ax.set_title(f"tracking error (final {result.error[-1]:.2e} m)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[3]
    traces = torque_traces(result)
    peak = max((float(np.abs(tau).max()) for _, tau, _ in traces if tau.size), default=1.0) or 1.0
    top = 1.15 * peak  # the torques in view; a limit beyond them is in the legend only
    shown = False
    for k, (name, tau, limit) in enumerate(traces):
        label = name if limit is None else f"{name} (limit {limit:g} N m)"
        ax.plot(result.t, tau, f"C{k}", lw=1.2, label=label)
        if limit is not None and abs(limit) <= top:
            ax.axhline(limit, color=f"C{k}", ls="--", lw=0.8)
            ax.axhline(-limit, color=f"C{k}", ls="--", lw=0.8)
            shown = True
    ax.set_ylim(-top, top)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[N m]")
    ax.set_title(torque_title(shown))
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    if clean_title(title):
        fig.suptitle(clean_title(title), fontsize=10)
    fig.tight_layout()
    return fig


def plot_result(result: SimulationResult, path: str | os.PathLike[str], title: str = "") -> Path:
    """:func:`result_figure` written to ``path`` as a PNG (atomically, the file ``micromacro run``
    writes); returns ``path``."""
    return write_png(result_figure(result, title), path, dpi=110)


def torque_title(limits_drawn: bool) -> str:
    """The torque panel's title: it mentions the dashed limit lines only when some are drawn."""
    return "applied torques U, C" + (" (dashed: limits)" if limits_drawn else "")


def clean_title(title: str) -> str:
    """A figure title without a dangling separator (``"case: "`` of a case without a description
    is ``"case"``)."""
    return title.strip().rstrip(":").rstrip()


def overlay_figure(stages: Mapping[str, SimulationResult], title: str = "") -> Figure:
    """The paper's comparison of Figs. 4, 5 and 6 in one figure, laid out: the end-effector error
    of each stage (``stages``: label -> result, in drawing order, e.g. no compensation, G1 of
    (18), G2 of (19)) against time [s] on a log scale, the norm |delta| [m] beside its components
    |delta_x|, |delta_y| [m] (one panel per constrained axis, :meth:`SimulationResult.axis_names`),
    the end of the motion marked.

    Raises:
        ParameterError: no stage, or stages whose constrained axes differ.
    """
    if not stages:
        raise ParameterError("plot_overlay needs at least one stage (label -> SimulationResult)")
    axes_of = {label: r.axis_names() for label, r in stages.items()}
    first = next(iter(axes_of.values()))
    if any(a != first for a in axes_of.values()):
        raise ParameterError(f"the stages constrain different axes: {axes_of}; overlay runs of one case pair")
    fig = _figure(5.2 * (1 + len(first)), 4.2)
    panels = fig.subplots(1, 1 + len(first), sharey=True)
    floor = 1e-16  # log scale: an exact zero is drawn at the floor
    for k, (label, r) in enumerate(stages.items()):
        final = r.error[-1] if len(r.t) else float("nan")
        panels[0].semilogy(r.t, np.maximum(r.error, floor), f"C{k}", lw=1.3, label=f"{label} (final {final:.2e} m)")
        for j in range(len(first)):
            panels[1 + j].semilogy(r.t, np.maximum(np.abs(r.delta[:, j]), floor), f"C{k}", lw=1.3, label=label)
    w = next(iter(stages.values())).metadata.get("path", {})
    motion = float(np.pi / float(w["w"])) if isinstance(w, dict) and w.get("w") else None
    names = ["|delta|, the end-effector error", *(f"|delta_{a}|, its {a} component" for a in first)]
    for ax, name in zip(panels, names, strict=True):
        if motion is not None:
            ax.axvline(motion, color="0.5", ls=":", lw=1.0, label="end of motion")
        ax.set_xlabel("time t [s]")
        ax.set_title(name, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    panels[0].set_ylabel("end-effector path error [m]")
    panels[0].legend(loc="lower left", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def plot_overlay(stages: Mapping[str, SimulationResult], path: str | os.PathLike[str], title: str = "") -> Path:
    """:func:`overlay_figure` written to ``path`` as a PNG (atomically); returns ``path``.

    Raises:
        ParameterError: no stage, or stages whose constrained axes differ (nothing is written).
    """
    return write_png(overlay_figure(stages, title), path, dpi=100)


def write_png(fig: Figure, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write ``fig`` (a laid-out Figure) to ``path`` as a PNG at ``dpi`` [dots per inch]
    atomically; returns ``path``."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    path = Path(path)
    write_atomic(path, buf.getvalue())
    return path
