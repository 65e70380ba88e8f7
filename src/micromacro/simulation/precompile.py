"""The first run's compilation, split over two processes where there are two cores.

The closed loop's compiled kernels are built by numba on the first run after an installation (or
after an edit of a compiled module), then loaded from its disk cache. Two groups of them do not
depend on each other: the loop's right-hand side (``kernels.bind``, ``kernels.prepare``,
``kernels.closed_loop`` and what they call: the law, eq. (1)), which the first
:class:`~micromacro.simulation.ClosedLoop` compiles as it is built, and the structured Jacobian
a stiff integration evaluates before its first step (``kernels.jacobian_inputs``,
``kernels.structured_jacobian`` and their callees: the law's derivative, eq. (1)'s). When the
kernels are not in the cache yet, the first loop starts :func:`start` before it compiles its
own: a second Python process (:mod:`micromacro.simulation.compile_worker`) that receives the
loop's plant, controller and path (pickled), compiles the second group by signature for exactly
the argument types the loop will pass, and writes it to the shared disk cache while this process
compiles the first group. The loop's warm-up then waits for it (:func:`finish`), and the
integration loads what it wrote instead of compiling it again: the same functions compiled for
the same types, in another process. The compiled Radau's algebra (which does not depend on the
robot) is compiled by the first step, as without the second process.

On the 2-core machine it was measured on, the compilation before the integration's first step
fell from 21.5 s in one process to 13.9 s in two (``python benchmarks/first_run.py --rounds 3``,
docs/benchmarks.md "The first run"). It is on by default. It is not started with
``MICROMACRO_BACKGROUND_COMPILE=0``, on a single core, in a child process of
:mod:`multiprocessing` (a Dask or pool worker, whose siblings compile too), when numba cannot
cache (no writable cache location), when the kernels are cached already, or for a loop without a
structured Jacobian. When it fails, the run compiles the group itself; when the first loop's
warm-up fails, it is stopped.

``python -m micromacro.studies.warm [CASE ...]`` compiles the kernels of the named cases (default:
``fig3a``) now: what the test suite runs once before its workers start.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .loop import ClosedLoop

Worker = subprocess.Popen[bytes]  # the second process, as :func:`start` returns it
_log = logging.getLogger("micromacro")
ENV = "MICROMACRO_BACKGROUND_COMPILE"
WAIT_S = 600.0  # [s] the longest the warm-up waits for the second process (a hang guard)


def _has_cached_overloads(dispatcher: Any) -> bool:
    """Whether numba's disk cache holds an overload of ``dispatcher`` for the current sources
    (numba's cache index, reached by name as :mod:`micromacro.jit` does; False when unknown)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    load = getattr(cache_file, "_load_index", None)
    if load is None:
        return False
    try:
        return bool(load())
    except Exception:  # an unreadable index: numba recompiles, and so do we
        return False


def wanted() -> bool:
    """Whether to start the second process: not switched off (``MICROMACRO_BACKGROUND_COMPILE=0``),
    two cores or more for this process, not a child of :mod:`multiprocessing`, the cache writable,
    the structured Jacobian not cached yet."""
    from . import kernels

    if os.environ.get(ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if cores < 2 or multiprocessing.parent_process() is not None:
        return False
    if getattr(kernels.structured_jacobian, "_cache", None) is None:
        return False
    return not _has_cached_overloads(kernels.structured_jacobian)


def start(loop: ClosedLoop) -> Worker | None:
    """Start the second process on ``loop``'s plant, controller and path (None when there is
    nothing for it to compile, the loop's parts do not pickle, or no process can be created). A
    loop with integral action or adaptation, or on an engine without derivatives, has no
    structured Jacobian (finite differences of the right-hand side): nothing to compile."""
    if loop.jacobian_engine is None:
        return None
    try:
        payload = pickle.dumps((loop.plant, loop.controller, loop.path), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:  # a user's controller or path that does not pickle: compile here
        _log.debug("background compilation not started: the loop does not pickle (%s)", e)
        return None
    env = dict(os.environ)
    env[ENV] = "0"  # the second process starts no third one
    package_root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([package_root, *filter(None, [env.get("PYTHONPATH")])])
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "micromacro.simulation.compile_worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    except OSError as e:
        _log.debug("background compilation not started (%s)", e)
        return None
    # fed from a thread: the payload (about 0.5 MB for fig3a) is larger than a pipe holds, and the
    # second process reads it only after its imports (seconds this process would wait)
    threading.Thread(target=_feed, args=(proc, payload), daemon=True).start()
    return proc


def _feed(proc: Worker, payload: bytes) -> None:
    """Write ``payload`` to ``proc``'s standard input and close it (nothing when the process has
    gone: this process then compiles the kernels itself)."""
    assert proc.stdin is not None
    try:
        proc.stdin.write(payload)
        proc.stdin.close()
    except OSError as e:
        _log.debug("background compilation: the second process did not read its input (%s)", e)


@contextlib.contextmanager
def compiling(second: Worker | None) -> Iterator[None]:
    """Around the first loop's warm-up (the loop's own compilation): announced on the
    ``micromacro`` logger when it takes longer than half a second; then the ``second`` process
    waited for (:func:`finish`: its kernels are then loaded from the cache, not compiled again),
    or stopped when the warm-up fails (:func:`stop`)."""
    timer = threading.Timer(
        0.5, _log.info, ("compiling the closed loop's kernels (numba: once, then cached on disk) ...",)
    )
    timer.daemon = True
    timer.start()
    try:
        yield
    except BaseException:
        stop(second)  # the run fails: nothing to wait for
        raise
    finally:
        timer.cancel()
    finish(second)


def stop(proc: Worker | None) -> None:
    """End the second process now (numba writes each cache file whole, under a temporary name: a
    stopped process leaves none half-written)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def finish(proc: Worker | None) -> None:
    """Wait for the second process (at most :data:`WAIT_S`); whatever it did not write is
    compiled here when first needed."""
    if proc is None:
        return
    try:
        proc.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        stop(proc)
