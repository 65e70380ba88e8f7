"""Parameter sweeps and Monte Carlo studies of a scenario, run on Dask.

:func:`sweep` runs a scenario's whole procedure (:func:`micromacro.studies.scenarios.run`) at every
point of a grid (the product of ``np.linspace(lo, hi, n)`` ranges) or at ``samples`` points drawn
uniformly in the box ``[lo, hi]`` (a seeded ``numpy`` Generator: the same seed gives the same
points). The points run on ``dask.distributed``: a :class:`~distributed.LocalCluster` of process
workers on this machine (one per core, one thread each) unless a client or a scheduler address is
given; the code path is otherwise the same.

The output directory ``DIR`` holds ``sweep.json`` (the arguments), ``checkpoints/`` (one file per
finished point, written as it finishes), ``sweep.parquet`` (the table) and ``sweep.png`` (the
figure); see :mod:`~micromacro.studies.sweep.store`.

Rules for an existing ``DIR``: a ``sweep.json`` with other arguments is refused (choose another
``DIR``); one with the same arguments is refused unless ``resume=True``, which runs only the
points that have no checkpoint (and, when none is missing, only rewrites the table and figure).
``resume=True`` on a new ``DIR`` simply starts the sweep. An existing ``DIR`` without
``sweep.json`` must be empty (files of your own beside a sweep are refused). A point whose procedure fails is a row
with its :class:`~micromacro.results.status.Status` (``out-of-reach``, ``diverged``,
``unsettled``, ``singular``, ``error`` for an unexpected exception). A point whose worker dies is
run again on another worker (see :mod:`~micromacro.studies.sweep.cluster`); a point lost even so
is a row with status ``error`` and a message starting ``lost:``, but gets no checkpoint:
``resume`` runs it again. When every point fails, the summary's ``all_failed`` is true and
``micromacro sweep`` exits with status 1.

On an existing cluster (``client`` or ``--scheduler``) the workers need micromacro installed (the
same version); a shipped case is found in the workers' own installation, while a scenario file of
your own is sent with the task, its robot file must be at the same path on the workers.

Each worker process keeps the robot models and controllers it built, so the nominal model and
the controller are built once per worker (:mod:`~micromacro.studies.sweep.worker`;
:func:`worker_stats` counts the builds).

What a sweep costs beyond its points (``benchmarks/sweep_bench.py`` measures it): at start-up
every worker imports the library (:func:`~micromacro.studies.sweep.worker.warm_up`), while this
process loads pandas, pyarrow and matplotlib in a background thread; a point is one small task
and one checkpoint; at the end the table and the figure (drawn on matplotlib's Agg canvas,
without pyplot, laid out from its own texts) are written once while the cluster closes in a
background thread (the local cluster's workers' import-time objects are frozen out of the
garbage collector, so that they exit quickly); :func:`sweep` returns once both are done.

Modules: ``spec`` (ranges, validation, points, arguments), ``worker`` (a point, the per-worker
caches), ``cluster`` (the Dask lifecycle), ``store`` (output directory, checkpoints, table,
summary), ``figure`` (``sweep.png``).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...exceptions import SweepError
from .cluster import (
    DEFAULT_TIMEOUT,
    RETRIES,
    Closing,
    check_cluster_arguments,
    client_of,
    connect,
    default_workers,
    finish,
    run_points,
    warm_up_workers,
)
from .figure import load_figure_libraries, plot_sweep
from .spec import (
    MAX_POINTS,
    MAX_SEED,
    SPEC_VERSION,
    Range,
    arguments,
    check_seed,
    describe,
    make_points,
    parse_ranges,
    validate,
)
from .store import (
    METRICS,
    SweepResult,
    check_out,
    in_background,
    load_table_libraries,
    records_table,
    summarize,
    write_checkpoint,
    write_spec,
    write_table,
)
from .worker import WORKER_ENV_VARS, reset_worker_stats, run_point, worker_stats

if TYPE_CHECKING:
    from ..scenarios import Scenario

__all__ = [
    "DEFAULT_TIMEOUT",
    "MAX_POINTS",
    "MAX_SEED",
    "METRICS",
    "RETRIES",
    "SPEC_VERSION",
    "WORKER_ENV_VARS",
    "Range",
    "SweepError",
    "SweepResult",
    "check_seed",
    "connect",
    "default_workers",
    "make_points",
    "parse_ranges",
    "plot_sweep",
    "records_table",
    "reset_worker_stats",
    "run_point",
    "summarize",
    "sweep",
    "validate",
    "worker_stats",
]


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
            with ``samples``), or ``"LO:HI:N"`` strings; names from ``Scenario.parameter_names``,
            values in their units.
        samples, seed: draw ``samples`` points uniformly in the box instead of the grid
            (``0 <= seed < 2**32``).
        client: a :class:`distributed.Client`, or a scheduler address ``tcp://HOST:PORT``
            (connected within ``timeout`` [s]); default: a LocalCluster of ``workers``
            process workers (default one per core), one thread each, closed at the end.
        out: the output directory (see the module docstring), checked before any point runs
            (a directory, or a path where one can be created, writable); None: write nothing.
        resume: continue the sweep already in ``out`` (same arguments): run the missing points.
        progress: a progress bar on stderr.
        plot: write ``sweep.png``.

    Raises:
        SweepError: bad arguments, an output directory that cannot be written or holds another
            sweep (or this one without ``resume``), a scheduler that cannot be reached.
        ScenarioError: a name of the scenario that its robot lacks
            (:meth:`~micromacro.studies.scenarios.Scenario.preflight`), before the cluster starts.
    """
    from ..scenarios import Scenario

    t0 = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(str(scenario))
    ranges = parse_ranges(vary)
    validate(sc, ranges, samples)
    sc.preflight()  # the names against the robot, before the cluster starts
    check_cluster_arguments(client, workers)
    seed = check_seed(seed)
    points = make_points(ranges, samples, seed)
    names = [r.name for r in ranges]
    args = arguments(sc, ranges, samples, seed, len(points))
    out_dir = Path(out) if out is not None else None
    done, new = check_out(out_dir, args, resume, points) if out_dir is not None else ({}, False)
    resumed = len(done)
    records: dict[int, dict[str, object]] = dict(done)
    todo = [i for i in range(len(points)) if i not in done]
    startup = 0.0
    builds = None
    fold_imports = None
    ck = out_dir / "checkpoints" if out_dir is not None else None
    closing = None
    if todo:
        t_start = time.perf_counter()
        with contextlib.ExitStack() as stack:  # an error before the points are done: closed at once
            cl = stack.enter_context(client_of(client, workers, timeout))
            # this process loads the table's and figure's libraries while the workers import theirs
            steps = [lambda: load_table_libraries(parquet=out_dir is not None)]
            if out_dir is not None and plot:
                steps.append(load_figure_libraries)
            fold_imports = in_background(*steps)
            warm_up_workers(cl, own=client is None)
            startup = time.perf_counter() - t_start
            if new and out_dir is not None:  # new: a new output directory
                write_spec(out_dir, args)
            ran, builds = run_points(
                cl,
                sc,
                todo,
                points,
                finished=None if ck is None else lambda i, rec: write_checkpoint(ck, i, rec),
                progress=progress,
                total=len(points),
                initial=resumed,
            )
            records.update(ran)
            # the points are done: the cluster closes in the background while the fold runs
            closing = Closing(stack.pop_all())
    elif new and out_dir is not None:
        write_spec(out_dir, args)
    t_fold = time.perf_counter()

    def fold() -> tuple[Any, dict[str, object], float]:
        if fold_imports is not None:
            fold_imports.join()  # (usually long done; any wait counts in fold_s)
        table = records_table(list(records.values()), names)
        summary = summarize(table, len(points))
        summary["ran"] = len(todo)
        summary["resumed"] = resumed
        summary["model_builds"] = builds
        # every point failed (no ok point): the command line exits 1, as reproduce does for a failed case
        summary["all_failed"] = bool(len(points) > 0 and summary["failed"] == len(points))
        if out_dir is not None:
            write_table(out_dir, table)
            if plot:
                plot_sweep(table, ranges, samples, out_dir / "sweep.png", title=describe(args))
            summary["out"] = str(out_dir)
        return table, summary, time.perf_counter() - t_fold

    # returns once the cluster is closed too (its time beyond the fold's is in elapsed_s only)
    table, summary, fold_s = finish(closing, fold)
    now = time.perf_counter()
    return SweepResult(table, summary, out_dir, len(todo), resumed, startup, now - t0, fold_s, args)
