"""What a sweep is: its varied parameters (:class:`Range`), their validation, its points (a grid
or seeded Monte Carlo samples) and the arguments that identify it (``sweep.json``)."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ...exceptions import MicromacroError, SweepError

if TYPE_CHECKING:
    from ..scenarios import Scenario

MAX_POINTS = 1_000_000
MAX_CHECKED_VALUES = 1000  # a grid axis with up to this many values has each checked (beyond: LO and HI only)
MAX_SEED = 2**32  # seeds are 0 <= seed < MAX_SEED (numpy's SeedSequence takes any, the command line 32 bits)
SPEC_VERSION = 1  # of the arguments recorded in sweep.json

_RANGE = re.compile(r"^\s*(?P<name>[A-Za-z_][A-Za-z0-9_]*)\s*=\s*(?P<body>.+)$")


@dataclass(frozen=True)
class Range:
    """A varied parameter: ``n`` values ``np.linspace(lo, hi, n)`` on a grid, or the interval
    ``[lo, hi]`` when sampling (``n`` is then ignored and may be None). ``lo`` and ``hi`` are in
    the parameter's unit (see :data:`micromacro.studies.scenarios.Scenario.parameter_names`)."""

    name: str
    lo: float
    hi: float
    n: int | None = None

    @classmethod
    def parse(cls, text: str) -> Range:
        """``NAME=LO:HI:N`` (a grid axis) or ``NAME=LO:HI`` (a sampling interval)."""
        m = _RANGE.match(text)
        parts = m.group("body").split(":") if m else []
        if not m or len(parts) not in (2, 3):
            raise SweepError(f"--vary {text!r}: expected NAME=LO:HI:N (or NAME=LO:HI with --samples)", argument=text)
        name = m.group("name")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise SweepError(f"--vary {text!r}: LO and HI must be numbers", argument=name) from None
        n = None
        if len(parts) == 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise SweepError(f"--vary {text!r}: N must be an integer, got {parts[2]!r}", argument=name) from None
        return cls(name, lo, hi, n)

    def __str__(self) -> str:
        return f"{self.name}={self.lo:g}:{self.hi:g}" + ("" if self.n is None else f":{self.n}")

    @property
    def grid_n(self) -> int:
        """``n`` of a grid axis; :class:`SweepError` naming the range when it has none."""
        if self.n is None:
            raise SweepError(
                f"--vary {self}: a grid axis needs its number of values (NAME=LO:HI:N)", argument=self.name
            )
        return int(self.n)


def _as_range(name: str, spec: object) -> Range:
    if isinstance(spec, Range):
        return spec if spec.name == name else Range(name, spec.lo, spec.hi, spec.n)
    if isinstance(spec, str):
        return Range.parse(f"{name}={spec}")
    try:
        items = list(cast("Iterable[Any]", spec))  # the user's values, int() / float() below (TypeError: caught)
    except TypeError:
        items = []
    if len(items) not in (2, 3):
        raise SweepError(f"vary[{name!r}] must be (lo, hi, n), (lo, hi) or 'LO:HI:N', got {spec!r}", argument=name)
    n = items[2] if len(items) == 3 else None
    if n is not None and (isinstance(n, bool) or int(n) != n):
        raise SweepError(f"vary[{name!r}]: N must be an integer, got {n!r}", argument=name)
    return Range(name, float(items[0]), float(items[1]), None if n is None else int(n))


def parse_ranges(vary: Mapping[str, object] | list[str] | list[Range]) -> list[Range]:
    """``{name: (lo, hi, n) | (lo, hi) | "LO:HI:N" | Range}`` or a list of ``NAME=LO:HI:N``
    strings or :class:`Range` objects -> ranges, in the given order (the first varies slowest)."""
    if isinstance(vary, Mapping):
        return [_as_range(k, v) for k, v in vary.items()]
    return [v if isinstance(v, Range) else Range.parse(str(v)) for v in vary]


def validate(scenario: Scenario, ranges: list[Range], samples: int | None) -> None:
    """Raise :class:`SweepError` (one line, ``argument`` the offending parameter) for unknown
    names or unusable ranges: LO and HI of each range, and each value of a grid axis (up to
    :data:`MAX_CHECKED_VALUES` of them, the other ranges at LO), are checked as the scenario
    file's values are (:meth:`~micromacro.studies.scenarios.Scenario.with_values`: types, ranges,
    the work budgets, the controller's settings together)."""
    if not ranges:
        raise SweepError("nothing to vary: give at least one --vary NAME=LO:HI:N", argument="--vary")
    valid = scenario.parameter_names
    seen: set[str] = set()
    for r in ranges:
        if r.name not in valid:
            raise SweepError(
                f"unknown parameter {r.name!r} for {scenario.name}; valid: {', '.join(valid)}", argument=r.name
            )
        if r.name in seen:
            raise SweepError(f"parameter {r.name!r} is varied twice", argument=r.name)
        seen.add(r.name)
        if not (math.isfinite(r.lo) and math.isfinite(r.hi)):
            raise SweepError(f"{r}: LO and HI must be finite", argument=r.name)
        if samples is None:
            if r.n is None:
                raise SweepError(
                    f"{r}: a grid needs the number of values, {r.name}=LO:HI:N (or use --samples K)", argument=r.name
                )
            if r.n < 1:
                raise SweepError(f"{r}: N must be >= 1, got {r.n}", argument=r.name)
        n = 2 if samples is not None else r.n
        if r.lo > r.hi:
            raise SweepError(f"{r}: reversed range, LO = {r.lo:g} > HI = {r.hi:g} (give LO < HI)", argument=r.name)
        if r.lo == r.hi and n is not None and n > 1:
            raise SweepError(
                f"{r}: empty range, LO = HI = {r.lo:g} (give LO < HI, or N = 1 for one value)", argument=r.name
            )
    if samples is not None and (isinstance(samples, bool) or int(samples) != samples or samples < 1):
        raise SweepError(f"--samples must be an integer >= 1, got {samples!r}", argument="--samples")
    count = int(samples) if samples is not None else math.prod(int(r.n or 1) for r in ranges)
    if count > MAX_POINTS:
        raise SweepError(
            f"{count} points is more than the limit of {MAX_POINTS}; use fewer values or --samples", argument="--vary"
        )
    for r in ranges:  # values the scenario itself refuses (e.g. motion_time <= 0)
        for v in (r.lo, r.hi):
            try:
                scenario.with_values({r.name: v}, check_sampled=False)
            except MicromacroError as e:
                raise SweepError(f"{r}: {e}", argument=r.name) from None
    try:  # the ranges together (sensor noise needs rate_hz, in the scenario or among the ranges)
        scenario.with_values({r.name: r.lo for r in ranges})
    except MicromacroError as e:
        raise SweepError(f"{' '.join(map(str, ranges))}: {e}", argument=ranges[0].name) from None
    low = {r.name: r.lo for r in ranges}
    for r in ranges:  # every value of a grid axis, with the others at LO (rate_hz must suit the sensors' rate)
        if samples is not None or r.n is None or r.n > MAX_CHECKED_VALUES:
            continue
        for v in np.linspace(r.lo, r.hi, r.n)[1:-1]:
            try:
                scenario.with_values({**low, r.name: float(v)})
            except MicromacroError as e:
                raise SweepError(f"{r}: at {r.name} = {v:g}: {e}", argument=r.name) from None


def check_seed(seed: object) -> int:
    """``seed`` as an int; :class:`SweepError` (``argument="--seed"``) unless it is an integer
    with 0 <= seed < 2**32."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= int(seed) < MAX_SEED:
        raise SweepError(f"--seed must be an integer with 0 <= seed < 2**32, got {seed!r}", argument="--seed")
    return int(seed)


def make_points(ranges: list[Range], samples: int | None = None, seed: int = 0) -> list[dict[str, float]]:
    """The sweep's points: the grid (the first range varies slowest), or ``samples`` points
    uniform in the box, drawn with ``np.random.default_rng(seed)``."""
    names = [r.name for r in ranges]
    if samples is None:
        axes = [np.linspace(r.lo, r.hi, r.grid_n) for r in ranges]
        return [dict(zip(names, map(float, combo), strict=True)) for combo in itertools.product(*axes)]
    rng = np.random.default_rng(seed)
    lo = np.array([r.lo for r in ranges])
    hi = np.array([r.hi for r in ranges])
    x = lo + (hi - lo) * rng.random((int(samples), len(ranges)))
    return [dict(zip(names, map(float, row), strict=True)) for row in x]


def scenario_hash(sc: Scenario) -> str:
    """SHA-256 of the scenario's content (its parsed TOML): another version of the file is
    another sweep."""
    return hashlib.sha256(json.dumps(sc.data, sort_keys=True, default=str).encode()).hexdigest()


def arguments(sc: Scenario, ranges: list[Range], samples: int | None, seed: int, count: int) -> dict[str, object]:
    """What defines a sweep (and so its checkpoints), as recorded in ``sweep.json``: not the
    cluster, workers or output."""
    sampling = samples is not None
    return {
        "version": SPEC_VERSION,
        "scenario": sc.name,
        "scenario_sha256": scenario_hash(sc),
        "vary": [{"name": r.name, "lo": r.lo, "hi": r.hi, "n": None if sampling else r.n} for r in ranges],
        "samples": int(samples) if samples is not None else None,
        "seed": int(seed) if sampling else None,
        "points": count,
    }


def describe(args: Mapping[str, Any]) -> str:
    """The sweep's arguments as the command line would give them (for messages and titles)."""
    vary = " ".join(
        f"--vary {v['name']}={v['lo']:g}:{v['hi']:g}" + ("" if v.get("n") is None else f":{v['n']}")
        for v in args.get("vary", [])
    )
    s = f"{args.get('scenario')} {vary}"
    if args.get("samples") is not None:
        s += f" --samples {args['samples']} --seed {args.get('seed')}"
    return s


def one_line(text: str) -> str:
    """``text`` with its whitespace runs (newlines included) folded into single spaces."""
    return " ".join(str(text).split())
