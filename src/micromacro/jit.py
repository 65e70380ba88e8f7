"""numba's ``njit`` as the library uses it: compiled once, cached on disk."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numba


def njit(f: Callable[..., Any]) -> Any:
    """numba's njit, cached on disk (next to this file, or in the user's cache when the package
    directory is read-only); uncached, with one warning, when no cache location is writable."""
    try:
        return numba.njit(cache=True)(f)
    except RuntimeError as e:  # numba: "cannot cache function ...: no locator available"
        if not getattr(njit, "warned", False):
            warnings.warn(
                f"micromacro: numba cannot cache its kernels ({e}); they are compiled anew in every process "
                "(about 10 s): set NUMBA_CACHE_DIR to a writable directory",
                RuntimeWarning,
                stacklevel=2,
            )
            njit.warned = True  # type: ignore[attr-defined]
        return numba.njit(f)
