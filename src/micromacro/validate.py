"""Checks of values given by a user (a scenario file, a keyword argument), one line each.

Every function returns the value normalised (``as_float`` a Python float, ``as_names`` a tuple of
strings, ...) or raises :class:`~micromacro.exceptions.ParameterError` whose message names the
item (``where``: ``"gravity"``, ``"[controller] kp"``, ``"masses['link3']"``), the expected type,
the valid values and the value refused, and whose ``name`` / ``value`` attributes carry them.
Callers that speak of a file or a setting re-raise it as their own error with the message.
TOML and JSON booleans are refused where a number is expected and numbers where a boolean is, so
``gravity = "no"`` or ``gravity = 0`` never silently mean something else.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, TypeGuard

import numpy as np

from .exceptions import ParameterError

__all__ = [
    "Number",
    "as_bool",
    "as_choice",
    "as_float",
    "as_float_map",
    "as_floats",
    "as_int",
    "as_names",
    "is_number",
    "shown",
]


def shown(value: object) -> str:
    """``value`` as a message quotes it: its repr (cut at 60 characters) and its type."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def _refuse(where: str, expected: str, value: object) -> ParameterError:
    return ParameterError(f"{where} must be {expected}, got {shown(value)}", name=where, value=value)


Number = int | float | np.integer[Any] | np.floating[Any]
"""What :func:`is_number` accepts (a type checker narrows to it after the check)."""


def is_number(value: object) -> TypeGuard[Number]:
    """True for an int or float (Python or numpy), False for a boolean, a string, anything else."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool | np.bool_)


def _range(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def as_bool(value: object, where: str) -> bool:
    """``value`` when it is a boolean (``true`` / ``false``; not a string, not 0 / 1)."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise _refuse(where, "a boolean: true or false", value)


def as_float(
    value: object,
    where: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite float within [lo, hi] (open ends with ``lo_open`` / ``hi_open``).

    ``unit`` (e.g. ``"[s]"``) is quoted in the message."""
    bounds = _range(lo, hi, lo_open, hi_open)
    units = f" {unit}" if unit else ""
    expected = f"{bounds}{units} (a finite number)" if bounds else f"a finite number{units}"
    if not is_number(value):
        raise _refuse(where, expected, value)
    x = float(value)
    if not math.isfinite(x):
        raise _refuse(where, expected, value)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise _refuse(where, expected, value)
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise _refuse(where, expected, value)
    return x


def as_int(value: object, where: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` when it is an integer within [lo, hi] (not a float, not a boolean)."""
    bounds = _range(lo, hi, False, False)
    expected = "an integer" + (f" {bounds}" if bounds else "")
    if not isinstance(value, int | np.integer) or isinstance(value, bool | np.bool_):
        raise _refuse(where, expected, value)
    n = int(value)
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        raise _refuse(where, expected, value)
    return n


def as_choice(value: object, where: str, choices: Iterable[str]) -> str:
    """``value`` when it is one of ``choices`` (exactly: case matters)."""
    valid = tuple(choices)
    if isinstance(value, str) and value in valid:
        return value
    raise _refuse(where, f"one of {', '.join(map(repr, valid))}", value)


def as_names(value: object, where: str, valid: Iterable[str] | None = None, *, example: str = "") -> tuple[str, ...]:
    """``value`` as a tuple of names: a list of strings (one string is refused: it is not a
    list of its characters), each among ``valid`` when given."""
    hint = f", e.g. {example}" if example else ""
    if isinstance(value, str) or not isinstance(value, Sequence) or not all(isinstance(v, str) for v in value):
        raise _refuse(where, f"a list of names{hint}", value)
    names = tuple(value)
    if valid is not None:
        allowed = tuple(valid)
        for name in names:
            if name not in allowed:
                raise _refuse(where, f"a list of names among {', '.join(map(repr, allowed))}", value)
    return names


def as_floats(
    value: object,
    where: str,
    *,
    length: int | None = None,
    lo: float | None = None,
    lo_open: bool = False,
    unit: str = "",
) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (a list; ``length`` of them when given, each
    ``>= lo`` (``> lo`` with ``lo_open``) when given)."""
    count = f"{length} " if length is not None else ""
    bounds = _range(lo, None, lo_open, False)
    expected = f"a list of {count}finite numbers" + (f" {bounds}" if bounds else "") + (f" {unit}" if unit else "")
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
        raise _refuse(where, expected, value)
    items = list(value)
    if length is not None and len(items) != length:
        raise _refuse(where, expected, value)
    try:
        return tuple(as_float(v, where, lo=lo, lo_open=lo_open) for v in items)
    except ParameterError:
        raise _refuse(where, expected, value) from None


def as_float_map(
    value: object,
    where: str,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    unit: str = "",
) -> dict[str, float]:
    """``value`` as a dict name -> finite float (each ``>= lo``, ``> lo`` with ``lo_open``); an
    item refused is named ``where['name']``."""
    if not isinstance(value, Mapping):
        raise _refuse(where, "a table of name = number", value)
    out: dict[str, float] = {}
    for key, item in value.items():
        if not isinstance(key, str):
            raise _refuse(where, "a table of name = number", value)
        out[key] = as_float(item, f"{where}[{key!r}]", lo=lo, lo_open=lo_open, unit=unit)
    return out
