"""Parameter sweeps and Monte Carlo studies of a scenario, run on Dask.

:func:`sweep` runs a scenario's whole procedure (:func:`micromacro.studies.scenarios.run`) at every point
of a grid (the product of ``np.linspace(lo, hi, n)`` ranges) or at ``samples`` points drawn
uniformly in the box ``[lo, hi]`` (a seeded ``numpy`` Generator: the same seed gives the same
points). The points run on ``dask.distributed``: a :class:`~distributed.LocalCluster` of process
workers on this machine (one per core, one thread each) unless a client or a scheduler address is
given; the code path is otherwise the same.

The output directory ``DIR`` holds:

- ``sweep.json``: the sweep's arguments (scenario name and content hash, ranges, samples, seed);
- ``checkpoints/point-NNNNNN.json``: one small file per finished point, written atomically as
  soon as the point finishes, so that an interrupted sweep loses nothing;
- ``sweep.parquet``: the table, one row per point, folded from the checkpoints at the end;
- ``sweep.png``: final error over the varied parameters (a map for two, a curve for one, the
  distribution of log10 final error for samples or more than two).

Rules for an existing ``DIR``: a ``sweep.json`` with other arguments is refused (choose another
``DIR``); one with the same arguments is refused unless ``resume=True``, which runs only the
points that have no checkpoint (and, when none is missing, only rewrites the table and figure).
``resume=True`` on a new ``DIR`` simply starts the sweep. A point whose procedure fails is a row
with its status (``out-of-reach``, ``diverged``, ``unsettled``, ``singular``, ``error`` for an
unexpected exception). A point whose worker dies is run again on another worker by the scheduler (up to
``distributed.scheduler.allowed-failures`` times, 3 by default; the tasks are also submitted with
``retries=2`` for failures outside the point's own code, which catches every exception). A point
lost even so (its worker died every time, or the connection to the cluster broke) is a row with
status ``error`` and a message starting ``lost:``, but gets no checkpoint: ``resume`` runs it again.

On an existing cluster (``client`` or ``--scheduler``) the workers need micromacro installed (the
same version); a shipped case is found in the workers' own installation, while a scenario file of
your own is sent with the task, its robot file must be at the same path on the workers.

Each worker process keeps the robot models and controllers it built (keyed on everything in the
scenario they depend on), so the nominal model and the controller are built once per worker, and
the plant is rebuilt only when a point changes it. :func:`worker_stats` counts the builds.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import sys
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import MicromacroError
from ..files import write_atomic

if TYPE_CHECKING:
    from .scenarios import Scenario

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
STATUSES = ("ok", "infeasible", "out-of-reach", "singular", "diverged", "unsettled", "error")
DEFAULT_TIMEOUT = 10.0  # [s] to connect to a scheduler
MAX_POINTS = 1_000_000
SPEC_VERSION = 1
RETRIES = 2  # Dask retries of a task that raises (a dead worker's task is rescheduled by the scheduler)
WORKER_ENV_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_RANGE = re.compile(r"^\s*(?P<name>[A-Za-z_][A-Za-z0-9_]*)\s*=\s*(?P<body>.+)$")


class SweepError(MicromacroError):
    """A sweep's arguments are invalid, its output directory holds another sweep, or its
    cluster cannot be reached."""


# ------------------------------------------------------------------------------- arguments
@dataclass(frozen=True)
class Range:
    """A varied parameter: ``n`` values ``np.linspace(lo, hi, n)`` on a grid, or the interval
    ``[lo, hi]`` when sampling (``n`` is then ignored and may be None)."""

    name: str
    lo: float
    hi: float
    n: int | None = None

    @classmethod
    def parse(cls, text: str) -> Range:
        """``NAME=LO:HI:N`` (a grid axis) or ``NAME=LO:HI`` (a sampling interval)."""
        m = _RANGE.match(text)
        parts = m.group("body").split(":") if m else []
        if not m or len(parts) not in (2, 3):
            raise SweepError(f"--vary {text!r}: expected NAME=LO:HI:N (or NAME=LO:HI with --samples)")
        name = m.group("name")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise SweepError(f"--vary {text!r}: LO and HI must be numbers") from None
        n = None
        if len(parts) == 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise SweepError(f"--vary {text!r}: N must be an integer, got {parts[2]!r}") from None
        return cls(name, lo, hi, n)

    def __str__(self) -> str:
        return f"{self.name}={self.lo:g}:{self.hi:g}" + ("" if self.n is None else f":{self.n}")


def _as_range(name: str, spec: object) -> Range:
    if isinstance(spec, Range):
        return spec if spec.name == name else Range(name, spec.lo, spec.hi, spec.n)
    if isinstance(spec, str):
        return Range.parse(f"{name}={spec}")
    try:
        items = list(spec)  # type: ignore[call-overload]
    except TypeError:
        items = []
    if len(items) not in (2, 3):
        raise SweepError(f"vary[{name!r}] must be (lo, hi, n), (lo, hi) or 'LO:HI:N', got {spec!r}")
    n = items[2] if len(items) == 3 else None
    if n is not None and (isinstance(n, bool) or int(n) != n):
        raise SweepError(f"vary[{name!r}]: N must be an integer, got {n!r}")
    return Range(name, float(items[0]), float(items[1]), None if n is None else int(n))


def parse_ranges(vary: Mapping[str, object] | list[str] | list[Range]) -> list[Range]:
    """``{name: (lo, hi, n) | (lo, hi) | "LO:HI:N" | Range}`` or a list of ``NAME=LO:HI:N``
    strings or :class:`Range` objects -> ranges, in the given order (the first varies slowest)."""
    if isinstance(vary, Mapping):
        return [_as_range(k, v) for k, v in vary.items()]
    return [v if isinstance(v, Range) else Range.parse(str(v)) for v in vary]


def validate(scenario: Scenario, ranges: list[Range], samples: int | None) -> None:
    """Raise :class:`SweepError` (one line) for unknown names or unusable ranges."""
    if not ranges:
        raise SweepError("nothing to vary: give at least one --vary NAME=LO:HI:N")
    valid = scenario.parameter_names
    seen: set[str] = set()
    for r in ranges:
        if r.name not in valid:
            raise SweepError(f"unknown parameter {r.name!r} for {scenario.name}; valid: {', '.join(valid)}")
        if r.name in seen:
            raise SweepError(f"parameter {r.name!r} is varied twice")
        seen.add(r.name)
        if not (math.isfinite(r.lo) and math.isfinite(r.hi)):
            raise SweepError(f"{r}: LO and HI must be finite")
        if samples is None:
            if r.n is None:
                raise SweepError(f"{r}: a grid needs the number of values, {r.name}=LO:HI:N (or use --samples K)")
            if r.n < 1:
                raise SweepError(f"{r}: N must be >= 1, got {r.n}")
        n = 2 if samples is not None else r.n
        if r.lo > r.hi:
            raise SweepError(f"{r}: reversed range, LO = {r.lo:g} > HI = {r.hi:g} (give LO < HI)")
        if r.lo == r.hi and n is not None and n > 1:
            raise SweepError(f"{r}: empty range, LO = HI = {r.lo:g} (give LO < HI, or N = 1 for one value)")
    if samples is not None and (isinstance(samples, bool) or int(samples) != samples or samples < 1):
        raise SweepError(f"--samples must be an integer >= 1, got {samples!r}")
    count = int(samples) if samples is not None else math.prod(int(r.n or 1) for r in ranges)
    if count > MAX_POINTS:
        raise SweepError(f"{count} points is more than the limit of {MAX_POINTS}; use fewer values or --samples")
    for r in ranges:  # values the scenario itself refuses (e.g. motion_time <= 0)
        for v in (r.lo, r.hi):
            try:
                scenario.with_values({r.name: v})
            except MicromacroError as e:
                raise SweepError(f"{r}: {e}") from None


def make_points(ranges: list[Range], samples: int | None = None, seed: int = 0) -> list[dict[str, float]]:
    """The sweep's points: the grid (the first range varies slowest), or ``samples`` points
    uniform in the box, drawn with ``np.random.default_rng(seed)``."""
    names = [r.name for r in ranges]
    if samples is None:
        axes = [np.linspace(r.lo, r.hi, int(r.n)) for r in ranges]  # type: ignore[arg-type]
        return [dict(zip(names, map(float, combo), strict=True)) for combo in itertools.product(*axes)]
    rng = np.random.default_rng(seed)
    lo = np.array([r.lo for r in ranges])
    hi = np.array([r.hi for r in ranges])
    x = lo + (hi - lo) * rng.random((int(samples), len(ranges)))
    return [dict(zip(names, map(float, row), strict=True)) for row in x]


def _scenario_hash(sc: Scenario) -> str:
    return hashlib.sha256(json.dumps(sc.data, sort_keys=True, default=str).encode()).hexdigest()


def _arguments(sc: Scenario, ranges: list[Range], samples: int | None, seed: int, count: int) -> dict[str, object]:
    """What defines a sweep (and so its checkpoints): not the cluster, workers or output."""
    sampling = samples is not None
    return {
        "version": SPEC_VERSION,
        "scenario": sc.name,
        "scenario_sha256": _scenario_hash(sc),
        "vary": [{"name": r.name, "lo": r.lo, "hi": r.hi, "n": None if sampling else r.n} for r in ranges],
        "samples": int(samples) if sampling else None,  # type: ignore[arg-type]
        "seed": int(seed) if sampling else None,
        "points": count,
    }


def _describe(args: Mapping[str, Any]) -> str:
    vary = " ".join(
        f"--vary {v['name']}={v['lo']:g}:{v['hi']:g}" + ("" if v.get("n") is None else f":{v['n']}")
        for v in args.get("vary", [])
    )
    s = f"{args.get('scenario')} {vary}"
    if args.get("samples") is not None:
        s += f" --samples {args['samples']} --seed {args.get('seed')}"
    return s


# ------------------------------------------------------------------------------- the worker side
_STATS_LOCK = threading.Lock()
_STATS = {"nominal": 0, "plant": 0, "controller": 0, "points": 0}
_LOCAL = threading.local()  # the caches: robots keep a Pinocchio Data workspace, one per thread
_CACHE_SIZE = {"nominal": 2, "plant": 4, "controller": 4}
# sections of a scenario that do not affect what is built (every other key is part of the keys)
_NOT_MODEL = {"name", "description", "expect", "compensation", "rest", "integrator"}
_NOT_NOMINAL = _NOT_MODEL | {"plant", "path", "controller"}
_NOT_PLANT = _NOT_MODEL | {"path", "controller"}
_NOT_CONTROLLER = _NOT_MODEL | {"plant"}


def _count(kind: str) -> None:
    with _STATS_LOCK:
        _STATS[kind] += 1


def worker_stats() -> dict[str, object]:
    """This process's model builds and points since it started (or the last reset), its pid and
    BLAS thread settings. Run on every worker with ``client.run(worker_stats)``."""
    with _STATS_LOCK:
        out: dict[str, object] = dict(_STATS)
    out["pid"] = os.getpid()
    out["env"] = {v: os.environ.get(v) for v in WORKER_ENV_VARS}
    return out


def reset_worker_stats() -> None:
    with _STATS_LOCK:
        for k in _STATS:
            _STATS[k] = 0


def _model_key(sc: Scenario, leave_out: set[str]) -> str:
    robot = sc.robot_path
    try:
        st = os.stat(robot)
        stamp: object = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    data = {k: v for k, v in sc.data.items() if k not in leave_out}
    return json.dumps([str(robot), stamp, data], sort_keys=True, default=str)


def _cached(kind: str, key: str, build: Callable[[], Any]) -> Any:
    caches = getattr(_LOCAL, "caches", None)
    if caches is None:
        caches = _LOCAL.caches = {k: OrderedDict() for k in _CACHE_SIZE}
    cache: OrderedDict[str, Any] = caches[kind]
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = build()
    _count(kind)
    cache[key] = value
    while len(cache) > _CACHE_SIZE[kind]:
        cache.popitem(last=False)
    return value


@functools.cache
def _cached_scenario_class() -> type:
    """:class:`Scenario` with a :meth:`build` that reuses this thread's models: the nominal
    robot and the controller (they depend neither on the plant nor on the run's settings), and
    the plant when a point does not change it. (Defined on first use: importing micromacro
    must not import the scenarios.)"""
    from ..control.controller import ConstraintController
    from .scenarios import Scenario

    class CachedScenario(Scenario):
        def build(self):  # type: ignore[no-untyped-def]
            nominal = _cached("nominal", _model_key(self, _NOT_NOMINAL), self.nominal_robot)
            plant = _cached("plant", _model_key(self, _NOT_PLANT), lambda: self.plant_robot(nominal))
            controller = _cached(
                "controller",
                _model_key(self, _NOT_CONTROLLER),
                lambda: ConstraintController(nominal, self.path(), self.controller_config()),
            )
            return plant, nominal, controller

    return CachedScenario


@dataclass(frozen=True)
class _Task:
    """What a worker needs: the scenario's content, and where its file is (a shipped case is
    found in the worker's own installation)."""

    name: str
    data: dict[str, object]
    source: str
    shipped: bool

    @classmethod
    def of(cls, sc: Scenario) -> _Task:
        from .scenarios import models_dir

        shipped = sc.source.resolve().parent == models_dir().resolve()
        return cls(sc.name, sc.data, sc.source.name if shipped else str(sc.source), shipped)

    def scenario(self) -> Scenario:
        from .scenarios import models_dir

        source = models_dir() / self.source if self.shipped else Path(self.source)
        return _cached_scenario_class()(name=self.name, data=copy.deepcopy(self.data), source=source)


_run_scenario: Callable[[Any], Any] | None = None  # None: scenarios.run (tests replace it on the workers)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def run_point(task: _Task, index: int, values: dict[str, float]) -> dict[str, object]:
    """Run one point (in a worker): never raises; an unexpected exception is status ``error``."""
    start, cpu = time.perf_counter(), time.process_time()
    try:
        from .scenarios import run

        sc = task.scenario().with_values(values)
        sc = _cached_scenario_class()(name=sc.name, data=sc.data, source=sc.source)
        o = (_run_scenario or run)(sc)
        status, message, wall = o.status, o.message, float(o.wall_s)
        summary = {k: float(v) for k, v in o.summary.items() if isinstance(v, int | float)}
    except Exception as e:
        status, message, wall, summary = "error", f"{type(e).__name__}: {e}", time.perf_counter() - start, {}
    _count("points")
    return {
        "point": index,
        "values": values,
        "status": status,
        "message": _one_line(message),
        "summary": summary,
        "wall_s": wall,
        "cpu_s": time.process_time() - cpu,  # the worker process's CPU time on the point (every thread)
        "pid": os.getpid(),
    }


# ------------------------------------------------------------------------------- the client side
def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def connect(address: str, timeout: float = DEFAULT_TIMEOUT):  # type: ignore[no-untyped-def]
    """A :class:`distributed.Client` of the scheduler at ``address`` (``tcp://HOST:PORT``);
    :class:`SweepError` when it cannot be reached within ``timeout`` seconds."""
    from distributed import Client

    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)  # while connecting: the error below says it all
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except Exception as e:
        reason = _one_line(str(e)) or type(e).__name__
        raise SweepError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({reason}); "
            "is `dask scheduler` running there?"
        ) from None
    finally:
        log.setLevel(level)


@contextlib.contextmanager
def _local_client(workers: int) -> Iterator[Any]:
    import dask
    from distributed import Client, LocalCluster

    env = {v: os.environ.get(v, "1") for v in WORKER_ENV_VARS}
    # no statistical profiler: it samples the running point's stack every 10 ms for a dashboard
    # that is not started (measured: 0.1 s of the worker's CPU per 3 s point)
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # no dashboard; the scheduler's small HTTP server (health, metrics) on a free local port
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
            env=env,
        )
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


@dataclass
class SweepResult:
    """A finished sweep.

    Attributes:
        table: one row per point (pandas DataFrame, sorted by ``point``).
        summary: points, done, failed, statuses, worst and median final error, ...
        out: the output directory (None when nothing was written).
        ran: points computed by this call; resumed: points read from checkpoints.
        startup_s: time to start (or connect to) the cluster; elapsed_s: the whole call;
            fold_s: building the table and writing sweep.parquet and sweep.png.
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


def _checkpoint_path(ck: Path, index: int) -> Path:
    return ck / f"point-{index:06d}.json"


def _load_checkpoints(ck: Path, points: list[dict[str, float]]) -> dict[int, dict[str, object]]:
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
        except (OSError, ValueError, KeyError, TypeError):
            continue  # unreadable: the point runs again
        if not (0 <= index < len(points)) or rec.get("values") != points[index]:
            raise SweepError(f"{p} does not belong to this sweep (its point is not the sweep's point {index})")
        done[index] = rec
    return done


def _check_out(out: Path, arguments: dict[str, object], resume: bool, points: list[dict[str, float]]):  # type: ignore[no-untyped-def]
    """The checkpoints already in ``out`` (raises for another sweep, or this one without
    ``resume``); writes nothing. Returns (done, is_new)."""
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file, not a directory; choose another --out")
    spec = out / "sweep.json"
    ck = out / "checkpoints"
    args_json = json.loads(json.dumps(arguments))
    if spec.exists():
        try:
            old = json.loads(spec.read_text())["arguments"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SweepError(f"{spec} is unreadable ({_one_line(str(e))}); choose another --out") from None
        if old != args_json:
            if _describe(old) != _describe(args_json):
                what = _describe(old)
            elif old.get("scenario_sha256") != args_json["scenario_sha256"]:
                what = "the same ranges on another version of the scenario file"
            else:
                what = "other arguments"
            raise SweepError(f"{out} holds another sweep ({what}); choose another --out, or remove it to start over")
        done = _load_checkpoints(ck, points)
        if not resume:
            raise SweepError(
                f"{out} already holds this sweep ({len(done)}/{len(points)} points done); "
                "use --resume to continue it (or to rebuild its table), or choose another --out"
            )
        return done, False
    if ck.is_dir() and any(ck.glob("point-*.json")):
        raise SweepError(f"{ck} holds checkpoints but {spec} is missing; choose another --out")
    return {}, True


def _write_spec(out: Path, arguments: dict[str, object]) -> None:
    from .. import __version__

    info = {"arguments": arguments, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "micromacro": __version__}
    write_atomic(out / "sweep.json", (json.dumps(info, indent=2) + "\n").encode())
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)


def _lost(index: int, values: dict[str, float], exc: BaseException) -> dict[str, object]:
    return {
        "point": index,
        "values": values,
        "status": "error",
        "message": _one_line(f"lost: {type(exc).__name__}: {exc} (no checkpoint: --resume runs it again)"),
        "summary": {},
        "wall_s": float("nan"),
        "lost": True,
    }


def records_table(records: list[dict[str, object]], names: list[str]):  # type: ignore[no-untyped-def]
    """Records (as in the checkpoints) -> the table, sorted by point."""
    import pandas as pd

    rows = []
    for rec in sorted(records, key=lambda r: int(r["point"])):  # type: ignore[call-overload]
        values: dict[str, float] = rec["values"]  # type: ignore[assignment]
        summary: dict[str, float] = rec.get("summary") or {}  # type: ignore[assignment]
        row: dict[str, object] = {"point": int(rec["point"])}  # type: ignore[call-overload]
        row.update({n: float(values[n]) for n in names})
        row.update({m: float(summary.get(m, math.nan)) for m in METRICS})
        row.update(status=str(rec["status"]), message=str(rec.get("message", "")), wall_s=float(rec["wall_s"]))  # type: ignore[arg-type]
        rows.append(row)
    columns = ["point", *names, *METRICS, "status", "message", "wall_s"]
    table = pd.DataFrame(rows, columns=columns)
    table["point"] = table["point"].astype("int64")
    for c in [*names, *METRICS, "wall_s"]:
        table[c] = table[c].astype("float64")
    table["status"] = table["status"].astype("string")
    table["message"] = table["message"].astype("string")
    return table


def summarize(table: Any, points: int) -> dict[str, object]:
    """The sweep's summary: points, done, failed (status other than ok), worst and median final
    error over the ok points [m], and the count of each status."""
    ok = table[table["status"] == "ok"]["final_error_m"].dropna()
    statuses = {str(k): int(v) for k, v in table["status"].value_counts().items()}
    return {
        "points": int(points),
        "done": len(table),
        "failed": int((table["status"] != "ok").sum()),
        "statuses": dict(sorted(statuses.items())),
        "worst_final_error_m": float(ok.max()) if len(ok) else None,
        "median_final_error_m": float(ok.median()) if len(ok) else None,
    }


def sweep(
    scenario: Scenario | str,
    vary: Mapping[str, object] | list[str] | list[Range],
    samples: int | None = None,
    seed: int = 0,
    client: Any = None,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    workers: int | None = None,
    *,
    progress: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
    plot: bool = True,
) -> SweepResult:
    """Run ``scenario`` at every point of a grid or of ``samples`` random points.

    Args:
        scenario: a :class:`Scenario`, a shipped case name or a scenario ``.toml`` path.
        vary: ``{name: (lo, hi, n)}`` (a grid axis ``np.linspace(lo, hi, n)``; ``(lo, hi)``
            with ``samples``), or ``"LO:HI:N"`` strings; names from ``Scenario.parameter_names``.
        samples, seed: draw ``samples`` points uniformly in the box instead of the grid.
        client: a :class:`distributed.Client`, or a scheduler address ``tcp://HOST:PORT``
            (connected within ``timeout`` seconds); default: a LocalCluster of ``workers``
            process workers (default one per core), one thread each, closed at the end.
        out: the output directory (see the module docstring); None: write nothing.
        resume: continue the sweep already in ``out`` (same arguments): run the missing points.
        progress: a progress bar on stderr.
        plot: write ``sweep.png``.
    """
    from .scenarios import Scenario

    t0 = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(str(scenario))
    ranges = parse_ranges(vary)
    validate(sc, ranges, samples)
    if client is not None and workers is not None:
        raise SweepError("--workers sets the size of the local cluster; it cannot be used with --scheduler")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise SweepError(f"--workers must be an integer >= 1, got {workers!r}")
    points = make_points(ranges, samples, seed)
    names = [r.name for r in ranges]
    arguments = _arguments(sc, ranges, samples, seed, len(points))
    out_dir = Path(out) if out is not None else None
    done, new = _check_out(out_dir, arguments, resume, points) if out_dir is not None else ({}, False)
    resumed = len(done)
    records: dict[int, dict[str, object]] = dict(done)
    todo = [i for i in range(len(points)) if i not in done]
    startup = 0.0
    builds = None
    ck = out_dir / "checkpoints" if out_dir is not None else None
    if todo:
        t_start = time.perf_counter()
        with contextlib.ExitStack() as stack:
            if client is None:
                cl = stack.enter_context(_local_client(int(workers or default_workers())))
            elif isinstance(client, str):
                cl = connect(client, timeout)
                stack.callback(cl.close)
            else:
                cl = client
            startup = time.perf_counter() - t_start
            if new:
                _write_spec(out_dir, arguments)  # type: ignore[arg-type]
            ran, builds = _run_points(cl, sc, todo, points, ck, progress, len(points), resumed)
            records.update(ran)
    elif new:
        _write_spec(out_dir, arguments)  # type: ignore[arg-type]
    t_fold = time.perf_counter()
    table = records_table(list(records.values()), names)
    summary = summarize(table, len(points))
    summary["ran"] = len(todo)
    summary["resumed"] = resumed
    summary["model_builds"] = builds
    if out_dir is not None:
        buf = io.BytesIO()
        table.to_parquet(buf, index=False)
        write_atomic(out_dir / "sweep.parquet", buf.getvalue())
        if plot:
            plot_sweep(table, ranges, samples, out_dir / "sweep.png", title=_describe(arguments))
        summary["out"] = str(out_dir)
    now = time.perf_counter()
    return SweepResult(table, summary, out_dir, len(todo), resumed, startup, now - t0, now - t_fold, arguments)


def _run_points(
    client: Any,
    sc: Scenario,
    todo: list[int],
    points: list[dict[str, float]],
    ck: Path | None,
    progress: bool,
    total: int,
    initial: int,
) -> tuple[dict[int, dict[str, object]], dict[str, int] | None]:
    from distributed import as_completed
    from tqdm import tqdm

    task = _Task.of(sc)
    before = _cluster_stats(client)
    token = uuid.uuid4().hex[:8]
    futures = {}
    for i in todo:
        f = client.submit(
            run_point, task, i, points[i], key=f"sweep-{sc.name}-{token}-{i:06d}", pure=False, retries=RETRIES
        )
        futures[f] = i
    records: dict[int, dict[str, object]] = {}
    bar = tqdm(total=total, initial=initial, desc=f"sweep {sc.name}", unit="pt", file=sys.stderr, disable=not progress)
    failed = 0
    try:
        for f in as_completed(list(futures), loop=client.loop):
            i = futures[f]
            try:
                rec = f.result()
            except Exception as e:  # the worker died RETRIES + 1 times, or the cluster went away
                rec = _lost(i, points[i], e)
            else:
                if ck is not None:
                    write_atomic(_checkpoint_path(ck, i), (json.dumps(rec, sort_keys=True) + "\n").encode())
            records[i] = rec
            failed += rec["status"] != "ok"
            bar.update(1)
            bar.set_postfix_str(f"failed {failed}")
            f.release()
    finally:
        bar.close()
        pending = [f for f, i in futures.items() if i not in records]
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(pending)
    return records, _builds(before, _cluster_stats(client))


def _cluster_stats(client: Any) -> dict[str, dict[str, Any]] | None:
    try:
        return client.run(worker_stats)  # type: ignore[no-any-return]
    except Exception:  # a cluster that does not allow client.run: no statistics
        return None


def _builds(before: dict[str, dict[str, Any]] | None, after: dict[str, dict[str, Any]] | None) -> dict[str, int] | None:
    """Model builds during the sweep, summed over the workers that ran points (a worker
    restarted meanwhile counts from zero)."""
    if before is None or after is None:
        return None
    total = {k: 0 for k in _STATS}
    workers = 0
    for addr, a in after.items():
        b = before.get(addr)
        if b is None or b.get("pid") != a.get("pid"):
            b = {}
        d = {k: int(a.get(k, 0)) - int(b.get(k, 0)) for k in _STATS}
        if d["points"] > 0:
            workers += 1
            for k in _STATS:
                total[k] += d[k]
    return {"workers": workers, **total}


# ------------------------------------------------------------------------------- the figure
_UNITS = {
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
    "out-of-reach": ("x", "tab:red"),
    "diverged": ("X", "black"),
    "unsettled": ("s", "tab:gray"),
    "singular": ("+", "tab:purple"),
    "infeasible": ("x", "tab:orange"),
    "error": ("*", "tab:orange"),
}


def _label(name: str) -> str:
    unit = _UNITS.get(name) or ("m" if name.endswith("_length") else "N m^2" if name.endswith("_EI") else "")
    return f"{name} [{unit}]" if unit else name


def plot_sweep(
    table: Any, ranges: list[Range], samples: int | None, path: str | os.PathLike[str], title: str = ""
) -> Path:
    """Final end-effector error over the sweep: a map (log colour scale, each cell labelled
    with its value) for a grid of two parameters, the error against the parameter for one, the
    distribution of log10 error for samples (or more than two parameters). Failed points are
    marked (x, by status)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    status = table["status"].astype(str).to_numpy()
    ok = status == "ok"
    err = table["final_error_m"].to_numpy(dtype=float)
    good = ok & np.isfinite(err) & (err > 0)
    dims = [r for r in ranges if samples is not None or (r.n or 1) > 1]
    failed = sorted(set(status[~ok]))
    counts = {st: int((status == st).sum()) for st in failed}
    kind = "map" if samples is None and len(dims) == 2 else "curve" if samples is None and len(dims) == 1 else "hist"
    fig, ax = plt.subplots(figsize=(8.0, 6.2) if kind == "map" else (7.5, 5.2))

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
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return Path(path)


def _half_step(v: np.ndarray) -> float:
    return float(v[1] - v[0]) / 2 if len(v) > 1 else 0.5
