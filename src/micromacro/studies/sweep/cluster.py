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
import gc
import logging
import os
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from ...exceptions import SweepError
from ...results.status import Status
from .spec import one_line
from .worker import WORKER_ENV_VARS, Task, builds_between, lost_record, run_point, warm_up, worker_stats

if TYPE_CHECKING:
    from distributed import Client

    from ..scenarios import Scenario

DEFAULT_TIMEOUT = 10.0  # [s] to connect to a scheduler
SILENT_GRACE = 0.25  # [s] beyond the timeout before a server that accepted and said nothing is given up
PROBE_MARGIN = 2.0  # [s] beyond that, for the probe's thread to report its own timeout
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


def connect(address: str, timeout: float = DEFAULT_TIMEOUT) -> Client:
    """A :class:`distributed.Client` of the scheduler at ``address`` (``tcp://HOST:PORT``);
    :class:`SweepError` (one line, ``address`` set) when the address is malformed, or nothing
    there answers as a Dask scheduler within ``timeout`` [s] (a port where nothing listens, a
    server that accepts and says nothing, another service): the whole attempt takes at most
    about ``timeout``, and leaves no half-built client behind."""
    from distributed import Client

    deadline = time.monotonic() + timeout
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)  # while connecting: the error below says it all
    try:
        scheme = check_address(address)
        if scheme == "tcp":  # the handshake of distributed's own connect has no timeout: probe first
            _probe_scheduler(address, timeout)
        try:
            return Client(address, timeout=max(deadline - time.monotonic(), 1.0), set_as_default=False)
        except Exception as e:
            reason = one_line(str(e)) or type(e).__name__
            _discard_client(e)
            raise SweepError(_unreachable(address, timeout, reason), address=address) from None
    finally:
        log.setLevel(level)


def check_address(address: str) -> str:
    """The scheme of the scheduler address ``address`` (``tcp://HOST:PORT``, ``HOST:PORT``, or
    another of distributed's schemes); :class:`SweepError` when it is not an address."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:
        scheme, loc = parse_address(str(address))
        get_backend(scheme)
        if scheme in ("tcp", "tls"):
            host, port = parse_host_port(loc)
            if not host or port is None:
                raise ValueError("no host")
    except (ValueError, TypeError):
        raise SweepError(
            f"--scheduler {address!r} is not a scheduler address; expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)",
            argument="--scheduler",
            address=str(address),
        ) from None
    return scheme


def _unreachable(address: str, timeout: float, reason: str) -> str:
    return (
        f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({reason}); "
        "is `dask scheduler` running there?"
    )


def _probe_scheduler(address: str, timeout: float) -> None:
    """Ask ``address`` who it is (distributed's ``identity``), all within ``timeout`` [s], in a
    thread of its own (its own event loop: works under a running one, e.g. in a notebook);
    :class:`SweepError` unless a Dask scheduler answers."""
    import asyncio

    from distributed.comm import connect as open_comm

    outcome: dict[str, Any] = {}  # Any: "reply", the scheduler's identity message; "error", what probe raised

    async def identity() -> object:
        comm = await open_comm(address, timeout=timeout)  # retries until timeout, then OSError
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def probe() -> None:
        try:  # a little longer than open_comm's own timeout: this one fires for a silent server
            outcome["reply"] = asyncio.run(asyncio.wait_for(identity(), timeout + SILENT_GRACE))
        except BaseException as e:  # reported by the caller
            outcome["error"] = e

    thread = threading.Thread(target=probe, name="micromacro-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout + SILENT_GRACE + PROBE_MARGIN)
    if "reply" not in outcome:
        error = outcome.get("error")
        if error is None or isinstance(error, TimeoutError):
            reason = "something accepted the connection but did not answer as a Dask scheduler"
        else:
            reason = one_line(str(error)) or type(error).__name__
            cause = one_line(str(error.__cause__ or ""))  # e.g. the last attempt's "connection refused"
            if cause:
                reason += f": {cause}"
        raise SweepError(_unreachable(address, timeout, reason), address=address)
    reply = outcome["reply"]
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if isinstance(kind, str) else "another service"
        raise SweepError(
            f"{address} is {what}, not a Dask scheduler; give the scheduler's address (tcp://HOST:PORT)",
            address=address,
        )


def _discard_client(error: BaseException) -> None:
    """Close the half-built :class:`distributed.Client` whose constructor raised ``error`` (found
    in its traceback) now, quietly and briefly, rather than in its ``__del__`` later: that would
    wait twice the timeout and print an ``Exception ignored in Client.__del__`` traceback."""
    from distributed import Client

    clients: list[Client] = []
    tb = error.__traceback__
    while tb is not None:
        found = tb.tb_frame.f_locals.get("self")
        if isinstance(found, Client) and all(found is not c for c in clients):
            clients.append(found)
        tb = tb.tb_next
    error.__traceback__ = None
    hook = sys.unraisablehook
    sys.unraisablehook = lambda _unraisable: None  # a __del__ would report the close's timeout
    try:
        for client in clients:
            with contextlib.suppress(Exception):
                client.close(timeout=1.0)
        clients.clear()
        gc.collect()
    finally:
        sys.unraisablehook = hook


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


class Closing:
    """Close ``stack`` (what :func:`client_of` opened: the sweep's own local cluster, or its
    connection to a scheduler) in a thread of its own, so that this process folds the table and
    draws the figure meanwhile: closing a local cluster is mostly waiting for its worker
    processes to exit. :meth:`join` waits for it and returns what it raised (None if nothing)."""

    def __init__(self, stack: contextlib.ExitStack[Any]) -> None:
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._close, args=(stack,), name="micromacro-sweep-close", daemon=True)
        self._thread.start()

    def _close(self, stack: contextlib.ExitStack[Any]) -> None:
        try:
            stack.close()
        except BaseException as e:  # returned by join, raised by the sweep
            self.error = e

    def join(self) -> BaseException | None:
        """Wait until the cluster is closed; what closing it raised, or None."""
        self._thread.join()
        return self.error


def finish(closing: Closing | None, fold: Callable[[], Any]) -> Any:
    """``fold()``'s result, once ``closing`` (None: nothing to close) is done too: an error of
    the close is raised (after a fold that succeeded), or noted on the fold's own error."""
    try:
        result = fold()
    except BaseException as e:
        error = closing.join() if closing is not None else None
        if error is not None:
            e.add_note(f"closing the cluster failed too: {one_line(str(error)) or type(error).__name__}")
        raise
    error = closing.join() if closing is not None else None
    if error is not None:
        raise error
    return result


def warm_up_workers(client: Any, own: bool = False) -> None:
    """Import the library in every worker of ``client`` now (a worker that has it already
    returns at once): part of the start-up, so that no point waits for it. ``own``: the
    workers belong to the sweep's own local cluster (their import-time objects are frozen
    out of the garbage collector: see :func:`~micromacro.studies.sweep.worker.warm_up`). A
    cluster that does not allow ``client.run`` is left as it is (its first points import it)."""
    with contextlib.suppress(Exception):
        client.run(warm_up, own)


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
    bar = _progress_bar(progress, total=len(todo) if total is None else total, initial=initial, desc=f"sweep {sc.name}")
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


class _NoBar:
    """What :func:`run_points` calls on a progress bar, doing nothing (no tqdm import)."""

    def update(self, n: int) -> None:
        pass

    def set_postfix_str(self, s: str) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(show: bool, *, total: int, initial: int, desc: str) -> Any:
    """A tqdm bar on stderr counting points from ``initial`` of ``total``; without ``show``, a
    stand-in that does nothing."""
    if not show:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="pt", file=sys.stderr)


def _cluster_stats(client: Any) -> dict[str, dict[str, Any]] | None:
    try:
        return client.run(worker_stats)
    except Exception:  # a cluster that does not allow client.run: no statistics
        return None
