"""The worker side of a sweep: one point run (:func:`run_point`, never raises), the models each
worker process keeps between points, and its build counts (:func:`worker_stats`).

Each worker process keeps the robot models and controllers it built (keyed on everything in the
scenario they depend on), so the nominal model and the controller are built once per worker, and
the plant is rebuilt only when a point changes it.

A point's record (as written to its checkpoint) is a dict: ``point`` (its index), ``values``
(the varied parameters), ``status`` (a :class:`~micromacro.results.status.Status`), ``message``
(one line), ``summary`` (the metrics), ``wall_s`` [s], and from a worker ``cpu_s`` [s] and
``pid``; a point lost with its worker has ``lost: True`` instead (:func:`lost_record`).
"""

from __future__ import annotations

import copy
import functools
import gc
import json
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...results.status import Status
from .spec import one_line

if TYPE_CHECKING:
    from ...control.controller import ConstraintController
    from ...model.robot import FlexibleRobot
    from ..scenarios import Scenario

WORKER_ENV_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")  # one BLAS thread per worker
STAT_KINDS = ("nominal", "plant", "controller", "points")

_STATS_LOCK = threading.Lock()
_STATS = dict.fromkeys(STAT_KINDS, 0)
_LOCAL = threading.local()  # the caches: robots keep a Pinocchio Data workspace, one per thread
_CACHE_SIZE = {"nominal": 2, "plant": 4, "controller": 4}
# sections of a scenario that do not affect what is built (every other key is part of the keys)
_NOT_MODEL = {"name", "description", "expect", "compensation", "rest", "integrator"}
_NOT_NOMINAL = _NOT_MODEL | {"plant", "path", "controller", "limits"}
_NOT_PLANT = _NOT_MODEL | {"path", "controller", "limits"}
_NOT_CONTROLLER = (_NOT_MODEL - {"compensation"}) | {"plant"}  # integral / adaptive change the controller

_run_scenario: Callable[[Any], Any] | None = None  # None: scenarios.run (tests replace it on the workers)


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


def warm_up(freeze: bool = False) -> int:
    """Import what a point runs (the scenarios, and through them Pinocchio, SciPy and the
    kernels) in this worker process, once; returns its pid. Run on every worker with
    ``client.run(warm_up)`` as the cluster starts, so that the library's import (seconds in a
    new process) is part of the start-up and not of the first point on each worker.

    ``freeze`` (for the worker processes of a sweep's own local cluster, which end with it):
    collect, then move every object alive now (the imported modules) out of the cyclic
    garbage collector's reach (:func:`gc.freeze`). The process's exit then skips them: closing
    a one-worker cluster takes about 0.2 s instead of 1 s (measured: the interpreter's
    finalisation after importing the scenarios is most of it), and the collections during the
    points do not traverse them. The points compute the same."""
    from .. import scenarios  # noqa: F401

    if freeze:
        gc.collect()
        gc.freeze()
    return os.getpid()


def reset_worker_stats() -> None:
    with _STATS_LOCK:
        for k in _STATS:
            _STATS[k] = 0


def builds_between(
    before: dict[str, dict[str, Any]] | None, after: dict[str, dict[str, Any]] | None
) -> dict[str, int] | None:
    """Model builds between two ``client.run(worker_stats)`` snapshots, summed over the workers
    that ran points (a worker restarted meanwhile counts from zero); None without snapshots."""
    if before is None or after is None:
        return None
    total = dict.fromkeys(STAT_KINDS, 0)
    workers = 0
    for addr, a in after.items():
        b = before.get(addr)
        if b is None or b.get("pid") != a.get("pid"):
            b = {}
        d = {k: int(a.get(k, 0)) - int(b.get(k, 0)) for k in STAT_KINDS}
        if d["points"] > 0:
            workers += 1
            for k in STAT_KINDS:
                total[k] += d[k]
    return {"workers": workers, **total}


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
    from ..scenarios import Scenario

    class CachedScenario(Scenario):
        def build(self) -> tuple[FlexibleRobot, FlexibleRobot, ConstraintController]:
            nominal = _cached("nominal", _model_key(self, _NOT_NOMINAL), self.nominal_robot)
            plant = _cached("plant", _model_key(self, _NOT_PLANT), lambda: self.plant_robot(nominal))
            controller = _cached(
                "controller",
                _model_key(self, _NOT_CONTROLLER),
                lambda: self.controller(nominal),
            )
            return plant, nominal, controller

    return CachedScenario


@dataclass(frozen=True)
class Task:
    """What a worker needs: the scenario's content, and where its file is (a shipped case is
    found in the worker's own installation)."""

    name: str
    data: dict[str, object]
    source: str
    shipped: bool

    @classmethod
    def of(cls, sc: Scenario) -> Task:
        from ..scenarios import models_dir

        shipped = sc.source.resolve().parent == models_dir().resolve()
        return cls(sc.name, sc.data, sc.source.name if shipped else str(sc.source), shipped)

    def scenario(self) -> Scenario:
        from ..scenarios import models_dir

        source = models_dir() / self.source if self.shipped else Path(self.source)
        return _cached_scenario_class()(name=self.name, data=copy.deepcopy(self.data), source=source)


def run_point(task: Task, index: int, values: dict[str, float]) -> dict[str, object]:
    """Run one point (in a worker): never raises; an unexpected exception is status ``error``."""
    start, cpu = time.perf_counter(), time.process_time()
    try:
        from ..scenarios import run

        sc = task.scenario().with_values(values)
        sc = _cached_scenario_class()(name=sc.name, data=sc.data, source=sc.source)
        o = (_run_scenario or run)(sc)
        status, message, wall = Status(o.status), o.message, float(o.wall_s)
        summary = {k: float(v) for k, v in o.summary.items() if isinstance(v, int | float)}
    except Exception as e:
        status, message, wall, summary = Status.ERROR, f"{type(e).__name__}: {e}", time.perf_counter() - start, {}
    _count("points")
    return {
        "point": index,
        "values": values,
        "status": status,
        "message": one_line(message),
        "summary": summary,
        "wall_s": wall,
        "cpu_s": time.process_time() - cpu,  # the worker process's CPU time on the point (every thread)
        "pid": os.getpid(),
    }


def lost_record(index: int, values: dict[str, float], exc: BaseException) -> dict[str, object]:
    """The record of a point whose worker died every time it ran it, or whose cluster went away:
    status ``error`` with a message starting ``lost:`` (it gets no checkpoint)."""
    return {
        "point": index,
        "values": values,
        "status": Status.ERROR,
        "message": one_line(f"lost: {type(exc).__name__}: {exc} (no checkpoint: --resume runs it again)"),
        "summary": {},
        "wall_s": float("nan"),
        "lost": True,
    }
