"""BLAS threads where the library computes.

The library works on small dense matrices (n < 100): BLAS threads only add overhead there and, on
a 2-core machine running several workers, oversubscribe the cores (measured before: a 6 x 6 solve
took 1.8 ms instead of 5 us). Instead of writing ``OPENBLAS_NUM_THREADS`` into the environment at
import, the functions that compute (``simulate``, the rest-state solve) run with one BLAS thread
through threadpoolctl and restore the caller's setting when they return. threadpoolctl's
``threadpool_limits`` looks for the loaded BLAS libraries on every call (about 2 ms, as long as
a short plant run); its ``ThreadpoolController`` is kept here instead, and made anew only when a
module has been imported since (a new module may have loaded another BLAS): then a call costs
about 0.03 ms. A call inside another (``simulate`` within the rest-state solve) only runs.
"""

from __future__ import annotations

import functools
import sys
import threading
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")

_cache: dict[str, Any] = {"modules": -1, "controller": None}
_lock = threading.Lock()
_inside = threading.local()  # the depth of one_blas_thread calls in this thread


def _controller() -> Any:
    """threadpoolctl's ThreadpoolController, made anew when modules were imported since the last."""
    with _lock:
        if _cache["modules"] != len(sys.modules):
            from threadpoolctl import ThreadpoolController

            _cache["controller"] = ThreadpoolController()
            _cache["modules"] = len(sys.modules)
        return _cache["controller"]


def one_blas_thread(f: Callable[P, R]) -> Callable[P, R]:
    """Run ``f`` with one BLAS thread (threadpoolctl), the caller's limits restored afterwards."""

    @functools.wraps(f)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        depth = getattr(_inside, "depth", 0)
        if depth:  # within another call: its limit holds
            return f(*args, **kwargs)
        _inside.depth = 1
        try:
            with _controller().limit(limits=1, user_api="blas"):
                return f(*args, **kwargs)
        finally:
            _inside.depth = 0

    return wrapper
