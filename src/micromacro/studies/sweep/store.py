"""A sweep's output directory: its checks, the checkpoints, resuming, the table and the summary.

The output directory ``DIR`` holds:

- ``sweep.json``: the sweep's arguments (:func:`~micromacro.studies.sweep.spec.arguments`);
- ``checkpoints/point-NNNNNN.json``: one small file per finished point (its record), written
  atomically as soon as the point finishes, so that an interrupted sweep loses nothing;
- ``sweep.parquet``: the table (:func:`records_table`), folded from the records at the end;
- ``sweep.png``: the figure (:func:`~micromacro.studies.sweep.figure.plot_sweep`).

Rules for an existing ``DIR`` (:func:`check_out`): a ``sweep.json`` with other arguments is
refused; one with the same arguments is refused unless resuming, which runs only the points that
have no checkpoint; a directory without ``sweep.json`` is refused unless it is empty (or holds
only what a sweep stopped before writing it left: an empty ``checkpoints/``, temporaries).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict, cast

from ...exceptions import ParameterError, SweepError
from ...files import TEMPORARY_SUFFIX, check_output_dir, write_atomic
from ...results.status import Status
from .spec import describe, one_line

if TYPE_CHECKING:
    import pandas as pd

# the metrics of a row (NaN when the scenario does not produce them, or the point failed)
METRICS = (
    "peak_error_m",
    "final_error_m",
    "peak_macro_deviation_m",
    "min_Mtilde_singular_value",
    "max_reach_fraction",
    "delta_st_m",
    "delta_ss_m",
    "static_final_error_m",
    "rest_mismatch_m",
)


@dataclass(repr=False)
class SweepResult:
    """A finished sweep.

    Attributes:
        table: one row per point (pandas DataFrame, sorted by ``point``).
        summary: points, done, failed, statuses, worst and median final error, ...
        out: the output directory (None when nothing was written).
        ran: points computed by this call; resumed: points read from checkpoints.
        startup_s: time to start (or connect to) the cluster and import the library in its
            workers [s]; elapsed_s: the whole call [s]; fold_s: building the table and writing
            sweep.parquet and sweep.png [s] (the sweep's cluster closes meanwhile: any wait
            for it beyond the fold is in elapsed_s only).
        arguments: what defines the sweep (as in ``sweep.json``).
    """

    table: Any
    summary: dict[str, object]
    out: Path | None = None
    ran: int = 0
    resumed: int = 0
    startup_s: float = 0.0
    elapsed_s: float = 0.0
    fold_s: float = 0.0
    arguments: dict[str, object] = field(default_factory=dict)

    def __repr__(self) -> str:
        """One line: points, statuses, worst and median final error, where it was written (not the table)."""
        s = self.summary

        def err(key: str) -> str:
            v = s.get(key)
            return f"{v:.3g} m" if isinstance(v, float) else "-"

        return (
            f"SweepResult({s.get('points')} points, {s.get('done')} done, statuses {s.get('statuses')}, "
            f"worst final error {err('worst_final_error_m')}, median {err('median_final_error_m')}, "
            f"out={None if self.out is None else str(self.out)!r})"
        )


def checkpoint_path(ck: Path, index: int) -> Path:
    """The checkpoint of point ``index`` in the checkpoint directory ``ck``."""
    return ck / f"point-{index:06d}.json"


def write_checkpoint(ck: Path, index: int, record: dict[str, object]) -> None:
    """Write the record of point ``index`` atomically (its statuses as their strings)."""
    write_atomic(checkpoint_path(ck, index), (json.dumps(record, sort_keys=True) + "\n").encode())


def load_checkpoints(ck: Path, points: list[dict[str, float]]) -> dict[int, dict[str, object]]:
    """The records in the checkpoint directory ``ck``, by point; an unreadable checkpoint is
    left out (its point runs again), one of another sweep raises :class:`SweepError`."""
    done: dict[int, dict[str, object]] = {}
    if not ck.is_dir():
        return done
    for tmp in ck.glob(".point-*.tmp"):  # left by a process killed while writing
        with contextlib.suppress(OSError):
            tmp.unlink()
    for p in sorted(ck.glob("point-*.json")):
        try:
            rec = json.loads(p.read_text())
            index = int(rec["point"])
            Status(rec["status"])
        except (OSError, ValueError, KeyError, TypeError):
            continue  # unreadable: the point runs again
        if not (0 <= index < len(points)) or rec.get("values") != points[index]:
            raise SweepError(
                f"{p} does not belong to this sweep (its point is not the sweep's point {index})", out=str(ck.parent)
            )
        done[index] = rec
    return done


def check_out(
    out: Path, arguments: dict[str, object], resume: bool, points: list[dict[str, float]]
) -> tuple[dict[int, dict[str, object]], bool]:
    """The checkpoints already in ``out`` (raises :class:`SweepError` for a directory that
    cannot be written, another sweep, this one without ``resume``, or files that are no sweep's);
    writes nothing. Returns (done, is_new)."""
    where = str(out)
    spec = out / "sweep.json"
    ck = out / "checkpoints"
    try:
        check_output_dir(out, "--out")
        if ck.exists():
            check_output_dir(ck, "--out")
    except ParameterError as e:
        raise SweepError(str(e), argument="--out", out=where) from None
    args_json = json.loads(json.dumps(arguments))
    if spec.exists():
        try:
            old = json.loads(spec.read_text())["arguments"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SweepError(f"{spec} is unreadable ({one_line(str(e))}); choose another --out", out=where) from None
        if old != args_json:
            if describe(old) != describe(args_json):
                what = describe(old)
            elif old.get("scenario_sha256") != args_json["scenario_sha256"]:
                what = "the same ranges on another version of the scenario file"
            else:
                what = "other arguments"
            raise SweepError(
                f"{out} holds another sweep ({what}); choose another --out, or remove it to start over", out=where
            )
        done = load_checkpoints(ck, points)
        if not resume:
            raise SweepError(
                f"{out} already holds this sweep ({len(done)}/{len(points)} points done); "
                "use --resume to continue it (or to rebuild its table), or choose another --out",
                out=where,
            )
        return done, False
    if ck.is_dir() and any(ck.glob("point-*.json")):
        raise SweepError(f"{ck} holds checkpoints but {spec} is missing; choose another --out", out=where)
    foreign = sorted(p.name for p in out.iterdir() if not _own_entry(p)) if out.is_dir() else []
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise SweepError(
            f"{out} holds files that are not a sweep's ({shown}); choose another --out (a new or empty "
            "directory, or one that holds this very sweep, with --resume)",
            out=where,
        )
    return {}, True


# what a sweep writes into its directory (OUTPUTS) and, while it writes them, their temporaries
OUTPUTS = ("sweep.json", "sweep.parquet", "sweep.png")


def _own_entry(p: Path) -> bool:
    """An entry of a sweep directory that a sweep (perhaps one stopped before its sweep.json)
    may have made: its empty checkpoints/, or the temporary of one of its outputs."""
    if p.name == "checkpoints":
        return p.is_dir()
    return any(p.name.startswith(f".{name}.") and p.name.endswith(TEMPORARY_SUFFIX) for name in OUTPUTS)


def write_spec(out: Path, arguments: dict[str, object]) -> None:
    """Write ``sweep.json`` (the arguments, the time, the version) and make ``checkpoints/``."""
    from ...version import __version__

    info = {"arguments": arguments, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "micromacro": __version__}
    write_atomic(out / "sweep.json", (json.dumps(info, indent=2) + "\n").encode())
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)


def in_background(*steps: Callable[[], object]) -> threading.Thread:
    """Run ``steps`` (in order) in a daemon thread, and return the (started) thread: the sweep
    loads the libraries of its table and figure this way while the workers start and run the
    points, instead of after the last point. A step that fails is skipped; the fold then does
    the same work itself and reports the error there."""

    def run() -> None:
        for step in steps:
            with contextlib.suppress(Exception):
                step()

    thread = threading.Thread(target=run, name="micromacro-sweep-load", daemon=True)
    thread.start()
    return thread


def load_table_libraries(parquet: bool = True) -> None:
    """Import what :func:`records_table` (pandas) and, with ``parquet``, :func:`write_table`
    (pyarrow, pandas' Parquet engine) use: about a second in a new process."""
    import pandas  # noqa: F401

    if parquet:
        import pyarrow.parquet  # noqa: F401


class Record(TypedDict, total=False):
    """One point's record as :mod:`~micromacro.studies.sweep.worker` writes it (and a checkpoint
    holds it): the point's index, its parameter values, status, message, summary metrics, wall [s]."""

    point: int
    values: dict[str, float]
    status: str
    message: str
    summary: dict[str, float] | None
    wall_s: float


def records_table(records: list[dict[str, object]], names: list[str]) -> pd.DataFrame:
    """Records (as in the checkpoints) -> the table, sorted by point: ``point``, the varied
    parameters ``names``, :data:`METRICS`, ``status``, ``message``, ``wall_s``."""
    import pandas as pd

    rows = []
    typed = cast("list[Record]", records)  # the worker's records (Record), as JSON gives them back
    for rec in sorted(typed, key=lambda r: int(r["point"])):
        values = rec["values"]
        summary = rec.get("summary") or {}
        row: dict[str, object] = {"point": int(rec["point"])}
        row.update({n: float(values[n]) for n in names})
        row.update({m: float(summary.get(m, math.nan)) for m in METRICS})
        row.update(
            status=str(Status(rec["status"])),
            message=str(rec.get("message", "")),
            wall_s=float(rec["wall_s"]),
        )
        rows.append(row)
    columns = ["point", *names, *METRICS, "status", "message", "wall_s"]
    table = pd.DataFrame(rows, columns=columns)
    table["point"] = table["point"].astype("int64")
    for c in [*names, *METRICS, "wall_s"]:
        table[c] = table[c].astype("float64")
    table["status"] = table["status"].astype("string")
    table["message"] = table["message"].astype("string")
    return table


def write_table(out: Path, table: Any) -> None:
    """Write ``sweep.parquet`` atomically."""
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    write_atomic(out / "sweep.parquet", buf.getvalue())


def summarize(table: Any, points: int) -> dict[str, object]:
    """The sweep's summary: points, done, failed (status other than ok), worst and median final
    error over the ok points [m], and the count of each status."""
    ok = table[table["status"] == Status.OK]["final_error_m"].dropna()
    statuses = {str(k): int(v) for k, v in table["status"].value_counts().items()}
    return {
        "points": int(points),
        "done": len(table),
        "failed": int((table["status"] != Status.OK).sum()),
        "statuses": dict(sorted(statuses.items())),
        "worst_final_error_m": float(ok.max()) if len(ok) else None,
        "median_final_error_m": float(ok.median()) if len(ok) else None,
    }
