"""Simulation results: one object, saved as ``.npz`` (arrays) plus ``.json`` (metadata), the two
files written as one unit (the file format: :mod:`micromacro.results.schema`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, SupportsFloat, SupportsIndex

import numpy as np
from numpy.typing import NDArray

from .schema import ARRAYS, FRAME, FRAME_VELOCITY, read_result, write_result

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Array = NDArray[np.float64]


def _number(value: object, key: str) -> float:
    """A number of the metadata (``metadata[key]``) as a float; TypeError naming ``key`` if it is none."""
    if isinstance(value, SupportsFloat | SupportsIndex | str):
        return float(value)
    raise TypeError(f"metadata[{key!r}] must be a number, not {value!r}")


def torque_record(
    t: Array,
    tau: Array,
    limits: Array,
    output_dt: float,
    motion_time: float,
    actuators: list[str],
) -> dict[str, object]:
    """The torque metadata of a run: per actuator (in actuator order) its limit [N m] (null:
    unlimited), the peak |tau| [N m] over the run, the time at its limit [s] (samples at the
    limit times ``output_dt``) and the fraction of the motion 0 <= t <= ``motion_time`` [s] at
    its limit (samples at the limit over the samples in that window; null when unlimited;
    ``saturated_fraction`` null as a whole when no actuator is limited).

    Args:
        t: output times [s], shape (N,); tau: the applied torques [N m], shape (N, m).
        limits: [N m], shape (m,), +inf unlimited; output_dt: the output step [s].
    """
    limited = np.isfinite(limits)
    at_limit = np.abs(tau) >= np.where(limited, limits, np.inf)  # the clamp writes the limit exactly
    window = (t >= 0.0) & (t <= motion_time)
    n_window = max(int(window.sum()), 1)
    per = [(int(at_limit[:, j].sum()), int(at_limit[window, j].sum())) for j in range(tau.shape[1])]
    return {
        "actuators": list(actuators),
        "limit": [float(v) if ok else None for v, ok in zip(limits, limited, strict=True)],
        "peak": [float(v) for v in (np.abs(tau).max(axis=0) if len(tau) else np.zeros(tau.shape[1]))],
        "saturated_s": [k * output_dt if ok else None for (k, _), ok in zip(per, limited, strict=True)],
        "saturated_fraction": [w / n_window if ok else None for (_, w), ok in zip(per, limited, strict=True)]
        if limited.any()
        else None,
    }


@dataclass(repr=False)
class SimulationResult:
    """A closed-loop run (python-control's TimeResponseData in spirit).

    Attributes (N output times, n coordinates, p constrained axes):
        t: times [s], shape (N,).
        q, v: coordinates [rad, m] and rates, shape (N, n).
        U: macro torques [N m], shape (N, m - p); C: constraint torques [N m], shape (N, p): as
            applied, after the actuators' torque limits (``metadata["torque"]``: limits, peaks,
            time saturated, :func:`torque_record`).
        delta, ddelta: path error [m] and its rate [m/s] on the constrained axes, shape (N, p).
        ee: end-effector position [m], shape (N, 3); desired: p_d(t), shape (N, 3).
        macro_tip: the macro tip (first micro joint) [m], shape (N, 3).
        macro_tip_rigid: where the macro tip would be with rigid macro links at the same joint
            angles [m], shape (N, 3).
        reference_macro_tip: the rigid reference's macro tip [m], shape (N, 3).
        mtilde_sigma_min, mtilde_cond: smallest singular value and condition number of Mtilde.
        reach_fraction: distance from the macro tip to the desired point over the micro arm's
            reach [-], shape (N,): 1 is the edge of the micro arm's workspace.
        metadata: configuration (robots, controller, path, integrator) and statistics.
    """

    t: Array
    q: Array
    v: Array
    U: Array
    C: Array
    delta: Array
    ddelta: Array
    ee: Array
    desired: Array
    macro_tip: Array
    macro_tip_rigid: Array
    reference_macro_tip: Array
    mtilde_sigma_min: Array
    mtilde_cond: Array
    reach_fraction: Array
    metadata: dict[str, object] = field(default_factory=dict)
    frames: dict[str, Array] = field(default_factory=dict)
    frame_velocities: dict[str, Array] = field(default_factory=dict)

    @property
    def constrained(self) -> bool:
        """Whether the run had the paper's constraint controller (a path error, a macro tip):
        False for the plant under another controller, whose U holds every actuator's torque and
        whose C, delta, desired and macro-tip arrays have no columns."""
        return bool(self.delta.ndim == 2 and self.delta.shape[1] > 0)

    @property
    def tau(self) -> Array:
        """Every actuator's applied torque [N m, N] in actuator order, shape (N, m): U and C
        placed at their actuators (the constraint controller), or U itself (any other)."""
        order = self.metadata.get("actuator_order")
        if not self.constrained or not isinstance(order, list) or len(order) != self.U.shape[1] + self.C.shape[1]:
            return np.hstack([self.U, self.C])
        out = np.empty((len(self.t), len(order)))
        out[:, np.asarray(order, dtype=int)] = np.hstack([self.U, self.C])
        return out

    @property
    def error(self) -> Array:
        """|delta| [m], shape (N,)."""
        return np.linalg.norm(self.delta, axis=1)

    @property
    def macro_deviation(self) -> Array:
        """Distance [m] between the macro tip and its rigid-link position, shape (N,)."""
        return np.linalg.norm(self.macro_tip - self.macro_tip_rigid, axis=1)

    def summary(self) -> dict[str, object]:
        """Peak and final end-effector error [m], peak macro-tip deviation [m], min sigma(Mtilde);
        per actuator the peak |torque| [N m] and the fraction of the motion at its limit (null
        without limits; both null when the metadata has no torque record)."""
        torque = self.metadata.get("torque")
        torque = torque if isinstance(torque, dict) else {}
        if not self.constrained:  # no path error, macro tip or Mtilde without the constraint controller
            return {
                "peak_error_m": None,
                "final_error_m": None,
                "peak_macro_deviation_m": None,
                "min_Mtilde_singular_value": None,
                "max_reach_fraction": None,
                "peak_torque": torque.get("peak"),
                "saturated_fraction": torque.get("saturated_fraction"),
                "wall_s": _number(self.metadata.get("wall_s", 0.0), "wall_s"),
            }
        return {
            "peak_error_m": float(self.error.max()),
            "final_error_m": float(self.error[-1]),
            "peak_macro_deviation_m": float(self.macro_deviation.max()),
            "min_Mtilde_singular_value": float(self.mtilde_sigma_min.min()),
            "max_reach_fraction": float(self.reach_fraction.max()),
            "peak_torque": torque.get("peak"),
            "saturated_fraction": torque.get("saturated_fraction"),
            "wall_s": _number(self.metadata.get("wall_s", 0.0), "wall_s"),
        }

    def __repr__(self) -> str:
        """One line: the time span, the sizes and the errors (not every array and the URDFs)."""
        n = self.q.shape[1] if self.q.ndim == 2 else 0
        span = f"t = {self.t[0]:g}..{self.t[-1]:g} s, {len(self.t)} samples" if len(self.t) else "no samples"
        scenario = self.metadata.get("scenario")
        name = f"{scenario.get('name')!r}, " if isinstance(scenario, dict) and scenario.get("name") else ""
        errors = ""
        if len(self.t) and self.delta.size:
            errors = f", peak error {self.error.max():.3g} m, final error {self.error[-1]:.3g} m"
        return f"SimulationResult({name}{span}, {n} coordinates{errors})"

    def _repr_html_(self) -> str:
        """The one-line repr and :meth:`summary` as a small table (Jupyter's rich display)."""
        import html

        rows = []
        for key, value in self.summary().items():
            if isinstance(value, float):
                text = f"{value:.4g}"
            elif isinstance(value, list):
                text = ", ".join("-" if v is None else f"{v:.4g}" for v in value)
            else:
                text = "-" if value is None else str(value)
            rows.append(f"<tr><td>{html.escape(key)}</td><td>{html.escape(text)}</td></tr>")
        return f"<p><code>{html.escape(repr(self))}</code></p><table>{''.join(rows)}</table>"

    def axis_names(self) -> list[str]:
        """The world axes of the constrained directions (``"x"``, ``"y"``, ``"z"``), the columns of
        ``delta`` and ``ddelta`` (from the controller settings; x, y, ... when the metadata lacks them)."""
        ctrl = self.metadata.get("controller")
        axes = ctrl.get("axes") if isinstance(ctrl, dict) else None
        p = self.delta.shape[1] if self.delta.ndim == 2 else 0
        if isinstance(axes, list) and len(axes) == p and all(a in (0, 1, 2) for a in axes):
            return ["xyz"[int(a)] for a in axes]
        return list("xyz"[:p]) if p <= 3 else [str(k) for k in range(p)]

    def to_dataframe(self) -> Any:
        """Every array as a :class:`pandas.DataFrame`, one row per output time, for plotting of
        your own (``micromacro export RESULT.npz --csv`` writes the same table).

        Columns: ``t`` [s]; ``q:<coordinate>`` [rad, m] and ``v:<coordinate>`` [rad/s, m/s] per
        coordinate (names from ``metadata["coordinates"]``); ``U:<actuator>``, ``C:<actuator>``
        [N m]; ``delta_<axis>`` [m], ``ddelta_<axis>`` [m/s] per constrained axis and ``error``
        [m] (their norm, ``|delta|``); ``ee_``, ``desired_``, ``macro_tip_``, ``macro_tip_rigid_``,
        ``reference_macro_tip_`` + ``x``/``y``/``z`` [m]; ``macro_deviation`` [m];
        ``mtilde_sigma_min``, ``mtilde_cond``, ``reach_fraction`` [-]. ``df.attrs["units"]`` maps
        each column to its unit.
        """
        import pandas as pd

        from .plots import torque_traces

        cols: dict[str, Array] = {"t": self.t}
        units: dict[str, str] = {"t": "s"}
        n = self.q.shape[1] if self.q.ndim == 2 else 0
        names = self.metadata.get("coordinates")
        coords = [str(c) for c in names] if isinstance(names, list) and len(names) == n else [f"q{i}" for i in range(n)]
        elastic = [":" in c for c in coords]
        for prefix, values, (angle_unit, length_unit) in (
            ("q", self.q, ("rad", "m")),
            ("v", self.v, ("rad/s", "m/s")),
        ):
            for name, column, is_elastic in zip(coords, values.T, elastic, strict=True):
                cols[f"{prefix}:{name}"] = column
                units[f"{prefix}:{name}"] = length_unit if is_elastic else angle_unit
        for (name, column, _), group in zip(
            torque_traces(self), ["U"] * self.U.shape[1] + ["C"] * self.C.shape[1], strict=True
        ):
            cols[f"{group}:{name}"] = column
            units[f"{group}:{name}"] = "N m"
        axes = self.axis_names()
        for prefix, values, unit in (("delta", self.delta, "m"), ("ddelta", self.ddelta, "m/s")):
            for axis, column in zip(axes, values.T, strict=True):
                cols[f"{prefix}_{axis}"] = column
                units[f"{prefix}_{axis}"] = unit
        cols["error"], units["error"] = self.error, "m"
        for prefix in ("ee", "desired", "macro_tip", "macro_tip_rigid", "reference_macro_tip"):
            for axis, column in zip("xyz", getattr(self, prefix).T, strict=True):
                cols[f"{prefix}_{axis}"] = column
                units[f"{prefix}_{axis}"] = "m"
        cols["macro_deviation"], units["macro_deviation"] = self.macro_deviation, "m"
        for name in ("mtilde_sigma_min", "mtilde_cond", "reach_fraction"):
            cols[name], units[name] = getattr(self, name), "-"
        df = pd.DataFrame(cols)
        df.attrs["units"] = units
        return df

    def plot(self, path: str | os.PathLike[str] | None = None, *, title: str = "") -> Figure:
        """The result's figure as a :class:`matplotlib.figure.Figure`, drawn by
        :func:`micromacro.results.plots.result_figure` (the figure ``micromacro run`` writes): for
        the constraint controller the end-effector and the macro tip in the workspace [m], the
        tracking error [m] and the applied torques U, C [N m] against time [s]; for any other
        controller :func:`~micromacro.results.plots.motion_figure`'s coordinates, torques and frames.

        Args:
            path: also write the figure there as a PNG (the file ``plot_result`` writes); none by
                default.
            title: the figure's title (none by default).

        Returns:
            The Figure: a notebook displays it, ``fig.savefig(...)`` writes it, its ``fig.axes``
            are the panels. It is built outside pyplot (``plt.show()`` does not show it, nothing
            accumulates over many calls) and the matplotlib backend in use is kept.
        """
        from .plots import result_figure, write_png

        fig = result_figure(self, title)
        if path is not None:
            write_png(fig, path)
        return fig

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``path`` (.npz) and its ``.json`` metadata beside it, as one unit: both files carry
        the save's run id, and :meth:`load` refuses a pair from different saves (the format:
        :mod:`micromacro.results.schema`); returns the ``.npz`` path. ``self`` is not changed."""
        arrays: dict[str, object] = {k: getattr(self, k) for k in ARRAYS}
        arrays.update({f"{FRAME}{k}": a for k, a in self.frames.items()})
        arrays.update({f"{FRAME_VELOCITY}{k}": a for k, a in self.frame_velocities.items()})
        return write_result(path, arrays, self.metadata)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save` (its metadata then holds the save's ``run_id``);
        :class:`~micromacro.exceptions.ResultFileError` if a file is missing, corrupt or not a
        result, or the ``.json`` and ``.npz`` come from different saves."""
        arrays, metadata = read_result(path)
        frames = {k[len(FRAME) :]: arrays.pop(k) for k in list(arrays) if k.startswith(FRAME)}
        velocities = {k[len(FRAME_VELOCITY) :]: arrays.pop(k) for k in list(arrays) if k.startswith(FRAME_VELOCITY)}
        return cls(**arrays, metadata=metadata, frames=frames, frame_velocities=velocities)
