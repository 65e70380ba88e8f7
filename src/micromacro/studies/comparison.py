"""The gravity-compensation methods side by side (docs/compensation.md): the paper's procedure
(18)-(19), integral action (14i) and the adaptive estimate (A1)-(A3), each on fig6a and fig6b.

:func:`compare` runs the cases and :func:`metrics` reads one run: maneuvers the procedure needs,
the rest error at the start point (t = 0), the peak error during the motion, the final error,
the time to settle below :data:`SETTLE_TOLERANCE` and the peak torques. ``micromacro compare``
prints the table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path as FilePath

import numpy as np

from ..results.result import SimulationResult
from ..results.schema import path_from_description
from .scenarios import Outcome, run

CASES = ("fig6a", "fig6a-integral", "fig6a-adaptive", "fig6b", "fig6b-integral", "fig6b-adaptive")
SETTLE_TOLERANCE = 1e-4  # [m] the error below which a run counts as settled
COLUMNS = (
    ("maneuvers", "maneuvers", "d"),
    ("start_error_m", "start rest error [m]", ".2e"),
    ("peak_motion_error_m", "peak error in motion [m]", ".2e"),
    ("final_error_m", "final error [m]", ".2e"),
    ("settle_time_s", "settle < 1e-4 m [s]", ".2f"),
    ("peak_macro_torque", "peak |U| [N m]", ".0f"),
    ("peak_constraint_torque", "peak |C| [N m]", ".1f"),
)


def settle_time(result: SimulationResult, tolerance: float = SETTLE_TOLERANCE) -> float:
    """The time [s] from t = 0 after which the error |delta| stays below ``tolerance`` [m]: 0 when it
    never reaches it from t = 0 on, NaN when the run ends above it."""
    t, err = result.t, result.error
    after = t >= 0.0
    above = np.flatnonzero(after & (err >= tolerance))
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    return math.nan if last == len(t) - 1 else float(t[last + 1])


def metrics(outcome: Outcome) -> dict[str, object]:
    """The comparison's row of one case (its :class:`Outcome`): see :data:`COLUMNS`; the status and,
    with adaptation, the final payload estimate [kg]."""
    row: dict[str, object] = {"case": outcome.case, "status": str(outcome.status)}
    r = outcome.result
    if r is None:
        row["message"] = outcome.message
        return row
    s = outcome.summary
    motion = path_from_description(r.metadata["path"]).motion_time
    window = (r.t >= 0.0) & (r.t <= motion)
    row.update(
        {
            "maneuvers": s.get("maneuvers"),
            "start_error_m": s.get("start_error_m"),
            "peak_motion_error_m": float(r.error[window].max()) if window.any() else math.nan,
            "final_error_m": s.get("final_error_m"),
            "settle_time_s": settle_time(r),
            "peak_macro_torque": float(np.abs(r.U).max()),
            "peak_constraint_torque": float(np.abs(r.C).max()),
            "peak_torque": s.get("peak_torque"),  # [N m] per actuator, in actuator order
        }
    )
    if "payload_mass_final_kg" in s:
        row["payload_mass_final_kg"] = s["payload_mass_final_kg"]
    return row


def compare(cases: Iterable[str] = CASES) -> list[dict[str, object]]:
    """Run each case's whole procedure and return its :func:`metrics` row."""
    return [metrics(run(case, check_static=False)) for case in cases]


def table(rows: list[dict[str, object]]) -> str:
    """The rows as a Markdown table (the docs page's), one line per case."""
    head = ["case", *(title for _, title, _ in COLUMNS), "payload estimate [kg]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [str(row["case"])]
        for key, _, fmt in COLUMNS:
            v = row.get(key)
            cells.append("-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt))
        mass = row.get("payload_mass_final_kg")
        cells.append("-" if mass is None else f"{mass:.3f}")
        if row.get("status") != "ok":
            cells[0] += f" ({row['status']})"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_fractions(dirs: Iterable[str], tolerance: float = SETTLE_TOLERANCE) -> list[dict[str, object]]:
    """For each sweep directory (``micromacro sweep --out DIR``), on the grid points that all of
    them share (the varied values rounded to 1e-9): the points, how many ended ``ok`` and how many
    reached ``tolerance`` [m] at the final point (``final_error_m`` below it), and that fraction.

    Raises:
        ParameterError: a directory without ``sweep.parquet``, or with one that cannot be read or
            is not a sweep table, or sweeps that vary different parameters or share no point (one
            line naming it).
    """
    import pandas as pd

    from ..exceptions import ParameterError
    from ..results.status import Status

    tables, names = [], None
    for d in dirs:
        path = FilePath(d) / "sweep.parquet"
        if not path.is_file():
            raise ParameterError(f"--sweep {d}: no sweep.parquet there (run micromacro sweep --out {d})", name=d)
        try:
            t = pd.read_parquet(path)
        except Exception as e:  # pyarrow raises many kinds (ArrowInvalid, OSError, ...) for a damaged file
            raise ParameterError(
                f"--sweep {d}: {path} cannot be read, it is corrupt or not a sweep table "
                f"({type(e).__name__}); rebuild it with micromacro sweep ... --out {d} --resume",
                name=d,
            ) from None
        missing = [c for c in ("point", "status", "final_error_m") if c not in t.columns]
        if missing:
            raise ParameterError(
                f"--sweep {d}: {path} is not a sweep table (no column {', '.join(missing)}); "
                f"rebuild it with micromacro sweep ... --out {d} --resume",
                name=d,
            )
        varied = [c for c in t.columns if c not in (*SWEEP_COLUMNS, "point")]
        if names is not None and sorted(varied) != sorted(names):
            raise ParameterError(f"--sweep {d} varies {varied}, the first sweep {names}", name=d)
        names = varied
        t["key"] = [tuple(round(float(v), 9) for v in row) for row in t[sorted(varied)].to_numpy()]
        tables.append((d, t))
    if not tables:
        return []
    common = set.intersection(*(set(t["key"]) for _, t in tables))
    if not common:
        raise ParameterError("the sweeps share no grid point", name="--sweep")
    out = []
    for d, t in tables:
        t = t[t["key"].isin(common)]
        ok = t["status"] == Status.OK
        reached = ok & (t["final_error_m"] < tolerance)
        out.append(
            {
                "sweep": d,
                "points": len(t),
                "ok": int(ok.sum()),
                "reached": int(reached.sum()),
                "fraction": float(reached.sum()) / len(t),
                "statuses": {str(k): int(v) for k, v in t["status"].value_counts().items()},
            }
        )
    return out


# the columns of a sweep table that are not varied parameters (micromacro.studies.sweep.store)
SWEEP_COLUMNS = (
    "peak_error_m", "final_error_m", "peak_macro_deviation_m", "min_Mtilde_singular_value", "max_reach_fraction",
    "delta_st_m", "delta_ss_m", "static_final_error_m", "rest_mismatch_m", "status", "message", "wall_s",
)  # fmt: skip


__all__ = ["CASES", "SETTLE_TOLERANCE", "compare", "metrics", "settle_time", "sweep_fractions", "table"]
