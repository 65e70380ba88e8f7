"""BLAS threads where the library computes.

The library works on small dense matrices (n < 100): BLAS threads only add overhead there and, on
a 2-core machine running several workers, oversubscribe the cores (measured before: a 6 x 6 solve
took 1.8 ms instead of 5 us). Instead of writing ``OPENBLAS_NUM_THREADS`` into the environment at
import, the functions that compute (``simulate``, the rest-state solve) run with one BLAS thread
through threadpoolctl and restore the caller's setting when they return (about 0.1 ms per call).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


def one_blas_thread(f: Callable[P, R]) -> Callable[P, R]:
    """Run ``f`` with one BLAS thread (threadpoolctl), the caller's limits restored afterwards."""

    @functools.wraps(f)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return f(*args, **kwargs)

    return wrapper
