"""numba's ``njit`` as the library uses it: compiled once, cached on disk.

numba keys a function's disk cache on its own source file only, but a compiled function carries
inside it the compiled functions it calls and the module constants it reads (the closed loop's
kernels call the law in :mod:`micromacro.control.law`, the plant's eq. (1) in
:mod:`micromacro.simulation.plant`, ...). The cache is therefore keyed here on the sources of every
module of the package that uses ``njit``: editing any of them recompiles them all, never leaves a
stale kernel behind.
"""

from __future__ import annotations

import functools
import hashlib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np

PACKAGE = Path(__file__).resolve().parent


def compiled_sources() -> list[Path]:
    """The package's modules that use ``njit`` (their compiled functions, and the constants those
    read, live there), sorted."""
    return [f for f in sorted(PACKAGE.rglob("*.py")) if b"njit" in f.read_bytes()]


@functools.cache
def compiled_sources_digest() -> str:
    """sha256 of :func:`compiled_sources` (their relative paths and contents)."""
    digest = hashlib.sha256()
    for f in compiled_sources():
        digest.update(f.relative_to(PACKAGE).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()


def _key_cache_on_package(dispatcher: Any) -> None:
    """Add :func:`compiled_sources_digest` to the source stamp of ``dispatcher``'s cache index (numba
    discards an index whose stamp differs). numba offers no public hook for this: its cache objects
    are reached by name, and left as they are (keyed on the function's file) if they ever change."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    stamp = getattr(cache_file, "_source_stamp", None)
    if stamp is not None:
        setattr(cache_file, "_source_stamp", (stamp, compiled_sources_digest()))  # noqa: B010


def njit(f: Callable[..., Any] | None = None, *, inline: bool = False) -> Any:
    """numba's njit, cached on disk (next to this file, or in the user's cache when the package
    directory is read-only) and keyed on the package's compiled sources; uncached, with one
    warning, when no cache location is writable. ``inline``: inlined into its compiled callers
    (numba's ``inline="always"``), for the kernels' small accessors."""
    if f is None:
        return functools.partial(njit, inline=inline)
    options: dict[str, Any] = {"inline": "always"} if inline else {}
    try:
        dispatcher = numba.njit(cache=True, **options)(f)
    except RuntimeError as e:  # numba: "cannot cache function ...: no locator available"
        if not getattr(njit, "warned", False):
            warnings.warn(
                f"micromacro: numba cannot cache its kernels ({e}); they are compiled anew in every process "
                "(about half a minute for a closed loop): set NUMBA_CACHE_DIR to a writable directory",
                RuntimeWarning,
                stacklevel=2,
            )
            setattr(njit, "warned", True)  # noqa: B010 (a function attribute, which the tests reset)
        return numba.njit(**options)(f)
    _key_cache_on_package(dispatcher)
    return dispatcher


_ENTRY_POINTS: dict[tuple[object, ...], Callable[..., Any] | None] = {}  # by dispatcher and argument layouts


def layout(a: object) -> object:
    """What numba's type of ``a`` depends on, cheaply: an array's dtype, dimensions and flags, a
    tuple's fields', a scalar's Python type."""
    if isinstance(a, np.ndarray):
        return (a.dtype.str, a.ndim, a.flags.num)
    if isinstance(a, tuple):
        return (type(a), tuple(layout(f) for f in a))
    return type(a)


def entry_point(dispatcher: Any, args: tuple[object, ...]) -> Callable[..., Any] | None:
    """The compiled function of ``dispatcher`` for the types of ``args`` (after a call with them):
    called directly it skips numba's type dispatch, which costs about 2 us on a NamedTuple model
    (``None`` when numba keeps no overload of exactly those types). Kept per argument layout: a
    new plant of the same layout (every plant, in practice) skips numba's typeof (about 1 ms)."""
    key = (id(dispatcher), *(layout(a) for a in args))
    if key not in _ENTRY_POINTS:
        overload = dispatcher.overloads.get(tuple(numba.typeof(a) for a in args))
        _ENTRY_POINTS[key] = None if overload is None else overload.entry_point
    return _ENTRY_POINTS[key]
