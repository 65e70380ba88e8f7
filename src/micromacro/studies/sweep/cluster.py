"""The Dask side of a sweep: the cluster's lifecycle (a local cluster of process workers, or a
connection to an existing scheduler) and running the points on it.

A point whose worker dies is run again on another worker by the scheduler (up to
``distributed.scheduler.allowed-failures`` times, 3 by default; the tasks are also submitted with
``retries=2`` for failures outside the point's own code, which catches every exception). A point
lost even so (its worker died every time, or the connection to the cluster broke) is a record
from :func:`~micromacro.studies.sweep.worker.lost_record`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from ...exceptions import SweepError
from ...results.status import Status
from .spec import one_line
from .worker import WORKER_ENV_VARS, Task, builds_between, lost_record, run_point, worker_stats

if TYPE_CHECKING:
    from ..scenarios import Scenario

DEFAULT_TIMEOUT = 10.0  # [s] to connect to a scheduler
RETRIES = 2  # Dask retries of a task that raises (a dead worker's task is rescheduled by the scheduler)


def default_workers() -> int:
    """The local cluster's default size: one worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_cluster_arguments(client: object, workers: int | None) -> None:
    """Raise :class:`SweepError` for a local cluster size given with an existing cluster, or a
    size that is not an integer >= 1."""
    if client is not None and workers is not None:
        raise SweepError(
            "--workers sets the size of the local cluster; it cannot be used with --scheduler", argument="--workers"
        )
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise SweepError(f"--workers must be an integer >= 1, got {workers!r}", argument="--workers")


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
        reason = one_line(str(e)) or type(e).__name__
        raise SweepError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({reason}); "
            "is `dask scheduler` running there?",
            address=address,
        ) from None
    finally:
        log.setLevel(level)


@contextlib.contextmanager
def local_client(workers: int) -> Iterator[Any]:
    """A client of a new :class:`~distributed.LocalCluster` of ``workers`` process workers, one
    thread each (one BLAS thread each, no profiler, no dashboard), closed on exit."""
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


@contextlib.contextmanager
def client_of(client: Any, workers: int | None, timeout: float = DEFAULT_TIMEOUT) -> Iterator[Any]:
    """The client to run on: ``client`` itself (a :class:`distributed.Client`, left open), a
    connection to the scheduler address ``client`` (closed on exit), or, for None, a local
    cluster of ``workers`` (default :func:`default_workers`) closed on exit."""
    if client is None:
        with local_client(int(workers or default_workers())) as cl:
            yield cl
    elif isinstance(client, str):
        cl = connect(client, timeout)
        try:
            yield cl
        finally:
            cl.close()
    else:
        yield client


def run_points(
    client: Any,
    sc: Scenario,
    todo: list[int],
    points: list[dict[str, float]],
    *,
    finished: Callable[[int, dict[str, object]], None] | None = None,
    progress: bool = False,
    total: int | None = None,
    initial: int = 0,
) -> tuple[dict[int, dict[str, object]], dict[str, int] | None]:
    """Run the points ``todo`` (indices into ``points``) on ``client``; returns (their records by
    index, the model builds on the workers meanwhile, see
    :func:`~micromacro.studies.sweep.worker.builds_between`). ``finished(index, record)`` is
    called as each point finishes (not for a lost point); ``progress`` shows a bar on stderr
    counting from ``initial`` of ``total`` points."""
    from distributed import as_completed
    from tqdm import tqdm

    task = Task.of(sc)
    before = _cluster_stats(client)
    token = uuid.uuid4().hex[:8]
    futures = {}
    for i in todo:
        f = client.submit(
            run_point, task, i, points[i], key=f"sweep-{sc.name}-{token}-{i:06d}", pure=False, retries=RETRIES
        )
        futures[f] = i
    records: dict[int, dict[str, object]] = {}
    bar = tqdm(
        total=len(todo) if total is None else total,
        initial=initial,
        desc=f"sweep {sc.name}",
        unit="pt",
        file=sys.stderr,
        disable=not progress,
    )
    failed = 0
    try:
        for f in as_completed(list(futures), loop=client.loop):
            i = futures[f]
            try:
                rec = f.result()
            except Exception as e:  # the worker died RETRIES + 1 times, or the cluster went away
                rec = lost_record(i, points[i], e)
            else:
                if finished is not None:
                    finished(i, rec)
            records[i] = rec
            failed += rec["status"] != Status.OK
            bar.update(1)
            bar.set_postfix_str(f"failed {failed}")
            f.release()
    finally:
        bar.close()
        pending = [f for f, i in futures.items() if i not in records]
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(pending)
    return records, builds_between(before, _cluster_stats(client))


def _cluster_stats(client: Any) -> dict[str, dict[str, Any]] | None:
    try:
        return client.run(worker_stats)  # type: ignore[no-any-return]
    except Exception:  # a cluster that does not allow client.run: no statistics
        return None
