"""Gains for the rate a controller has: ``micromacro design CASE --rate HZ [--delay-samples K]``.

The paper's gains need 7-10 kHz on its arm (docs/hardware.md). This module searches a family of
gains for the ones a slower controller can run: the error gains (14) critically damped,
kp = w^2, kv = 2 w for w in :data:`ERROR_W` [rad/s], and the macro computed torque's PD on the
grid :data:`MACRO_KP` x :data:`MACRO_KD` [1/s^2, 1/s]. For each candidate:

1. **The sampled loop at rest** (the rate study's machinery, :func:`micromacro.studies.rates.linearise`
   and :func:`~micromacro.studies.rates.transition`, with the delay): its transition matrix over
   one period must have every eigenvalue inside the unit circle and, on the modes the sampling
   moves, inside the circle of radius :data:`RADIUS` (0.95).
2. **The sampled run** at the rate, with the delay, over the motion and :data:`SETTLE` s: it must
   end without divergence and inside the micro arm's reach; the same test as step 1 at
   :data:`PATH_POINTS` states along it (the loop linearised along the path).
3. Of the candidates that pass, the one with the smallest peak path error; its scenario is written
   (the case's file with those gains, ``rate_hz`` and ``delay_s``).

**The radius, as the issue states it and as it can be met.** Read literally, "spectral radius at
most 0.95" asks every eigenvalue z of the one-period transition to satisfy |z| <= 0.95, that is
Re(lambda) <= ln(0.95) x rate = -51 1/s at 1 kHz for the continuous pole lambda behind it. The
loop's slow poles cannot meet it at any rate: the error dynamics' -10 1/s, the macro PD's slow
root and the beams' lightly damped modes sit at |z| = e^{Re(lambda) T}, above 0.99 at 1 kHz and
closer to 1 the faster the controller (fig3a's paper gains at 100 kHz: |z| = 0.99999). The feasible
reading keeps the margin where sampling acts: eigenvalues with |ln z| > :data:`SLOW` (poles faster
than 5 % of the rate, which the hold and the delay move) must have |z| <= 0.95; the slow ones must
not exceed what the continuous loop gives them, max(1, |e^{lambda T}|) over its own slow poles (at
rest that is |z| < 1; along the path the frozen-time linearisation of the moving arm has slow poles
slightly right of the axis, 2 1/s on fig3a, which no rate removes). :func:`radii` reports both
radii; ``micromacro design --literal`` applies the literal test and says why nothing passes it.
The chosen gains' scenario is then run as ``micromacro run`` runs it (to rest, the rest test): a
candidate whose run does not end ``ok`` gives way to the next.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
from collections.abc import MutableMapping
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ..control.config import ErrorGains, MacroGains
from ..control.controller import ConstraintController
from ..exceptions import MicromacroError, ParameterError
from ..model.robot import FlexibleRobot
from ..results.status import Status
from ..simulation.integrate import simulate
from . import rates
from .scenarios import Outcome, Scenario, run

Array = NDArray[np.float64]

ERROR_W = (2.5, 5.0, 10.0, 20.0)  # [rad/s] the error dynamics' natural frequencies (kp = w^2, kv = 2 w)
MACRO_KP = (0.25, 1.0, 4.0, 25.0, 100.0)  # [1/s^2] the macro PD's stiffness
MACRO_KD = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0)  # [1/s] its damping
RADIUS = 0.95  # the sampled loop's spectral radius on the modes sampling moves
SLOW = 0.05  # |ln z| at or below it: a slow mode (slower than 5 % of the rate), only |z| < 1 asked
SETTLE = 1.0  # [s] after the motion in the sampled runs of step 2
PATH_POINTS = 5  # states along the sampled run where the loop is linearised again


@dataclasses.dataclass
class Candidate:
    """One member of the family and what the design found for it."""

    kp: float
    kv: float
    macro_kp: float
    macro_kd: float
    rest_radius: float | None = None  # the literal spectral radius at rest
    rest_margin: float | None = None  # max |z| over the modes sampling moves, at rest
    path_radius: float | None = None  # the largest literal radius along the path
    path_margin: float | None = None  # the largest margin radius along the path
    peak_error_m: float | None = None
    final_error_m: float | None = None
    status: str = "untried"  # untried | unstable at rest | no rest state | diverged | out of reach | ...
    message: str = ""

    @property
    def gains(self) -> dict[str, float]:
        return {"kp": self.kp, "kv": self.kv, "macro_kp": self.macro_kp, "macro_kd": self.macro_kd}


@dataclasses.dataclass
class Design:
    """The outcome: the chosen candidate (None when no member holds) and every candidate."""

    case: str
    rate_hz: float
    delay_samples: int
    literal: bool
    chosen: Candidate | None
    candidates: list[Candidate]
    scenario: Scenario | None = None
    outcome: Outcome | None = None  # the designed scenario's run (micromacro run's procedure)

    def statement(self) -> str:
        """One paragraph: the gains found, or why none in the family holds."""
        lit = "literal radius" if self.literal else f"radius {RADIUS} on the modes sampling moves"
        head = f"{self.case} at {self.rate_hz:g} Hz with {self.delay_samples} sample(s) of delay ({lit})"
        if self.chosen is not None:
            c = self.chosen
            run_note = ""
            if self.outcome is not None:
                summary = self.outcome.summary
                peak, final = summary.get("peak_error_m", math.nan), summary.get("final_error_m", math.nan)
                run_note = (
                    f"; its scenario's run ends {self.outcome.status.value} (peak path error {peak:.4g} m, final "
                    f"{final:.3g} m)"
                )
            return (
                f"{head}: kp = {c.kp:g} 1/s^2, kv = {c.kv:g} 1/s, macro_kp = {c.macro_kp:g} 1/s^2, macro_kd = "
                f"{c.macro_kd:g} 1/s; sampled run peak path error {c.peak_error_m:.4g} m; radius at rest "
                f"{c.rest_radius:.6f} (sampling's modes {c.rest_margin:.3f}), along the path {c.path_radius:.6f} "
                f"({c.path_margin:.3f}){run_note}"
            )
        counts: dict[str, int] = {}
        for c in self.candidates:
            counts[c.status] = counts.get(c.status, 0) + 1
        best = min((c for c in self.candidates if c.rest_margin is not None), key=lambda c: c.rest_margin or 0.0,
                   default=None)  # fmt: skip
        why = ", ".join(f"{n} {s}" for s, n in sorted(counts.items(), key=lambda kv: -kv[1]))
        tail = ""
        if best is not None:
            tail = (
                f"; the smallest radius at rest on sampling's modes is {best.rest_margin:.3f} (literal "
                f"{best.rest_radius:.6f}) with macro_kp = {best.macro_kp:g}, macro_kd = {best.macro_kd:g}, "
                f"kp = {best.kp:g}"
            )
        if self.literal:
            tail += (
                "; the literal radius cannot reach 0.95 here: the loop's slow poles sit at |z| = e^{Re(lambda) T} "
                "near 1 at any rate (module docstring of micromacro.studies.design)"
            )
        return f"{head}: no gains in the family hold ({len(self.candidates)} tried: {why}){tail}"


def radii(transition: Array, continuous: Array | None = None, rate_hz: float | None = None) -> tuple[float, float]:
    """(the spectral radius, the margin radius) of a sampled loop's transition matrix: the margin
    radius is the largest |z| over the eigenvalues with |ln z| > :data:`SLOW` (0 when there are
    none), or over the slow ones when they exceed what the continuous loop itself gives them:
    with ``continuous`` (the continuous loop's Jacobian A + B K) at ``rate_hz`` [Hz], a slow |z|
    above max(1, the largest slow |e^{lambda T}|) by more than 1e-4 counts as sampling's doing."""
    z = np.linalg.eigvals(transition)
    mag = np.abs(z)
    with np.errstate(divide="ignore"):
        fast = np.abs(np.log(z.astype(complex))) > SLOW
    margin = float(mag[fast].max()) if np.any(fast) else 0.0
    slow = float(mag[~fast].max()) if np.any(~fast) else 0.0
    own = 1.0
    if continuous is not None and rate_hz is not None:
        lam = np.linalg.eigvals(continuous) / rate_hz
        own = max(1.0, float(np.abs(np.exp(lam[np.abs(lam) <= SLOW])).max(initial=0.0)))
    if slow > own * (1.0 + 1e-4):  # sampling destabilises a slow mode: no margin at all
        margin = max(margin, 1.0 + (slow - own))
    return float(mag.max()), margin


def _holds(radius: float, margin: float, literal: bool) -> bool:
    return radius <= RADIUS if literal else margin <= RADIUS


def family() -> list[Candidate]:
    """Every member of the family, the error frequency varying slowest."""
    return [
        Candidate(kp=w * w, kv=2.0 * w, macro_kp=mkp, macro_kd=mkd)
        for w in ERROR_W
        for mkp in MACRO_KP
        for mkd in MACRO_KD
    ]


def _controller(
    base: ConstraintController, c: Candidate, rate_hz: float | None, delay_s: float
) -> ConstraintController:
    cfg = base.config.replace(
        error_gains=ErrorGains(kp=c.kp, kv=c.kv),
        macro_gains=MacroGains(kp=c.macro_kp, kd=c.macro_kd),
        rate_hz=rate_hz,
        delay_s=delay_s if rate_hz is not None else 0.0,
    )
    return ConstraintController(base.nominal, base.path, cfg, reference=base.reference)


def design(
    scenario: Scenario | str,
    rate_hz: float,
    delay_samples: int = 0,
    *,
    literal: bool = False,
    candidates: list[Candidate] | None = None,
) -> Design:
    """Search the family (module docstring) for ``scenario`` at ``rate_hz`` [Hz] with
    ``delay_samples`` whole samples of delay; the :class:`Design` (its ``scenario``: the case with
    the chosen gains, the rate and the delay, when one holds). ``candidates``: another family."""
    sc = Scenario.load(scenario) if isinstance(scenario, str) else scenario
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ParameterError(f"the rate must be a number > 0 [Hz], got {rate_hz!r}", name="rate")
    if not (isinstance(delay_samples, int) and delay_samples >= 0):
        raise ParameterError(f"delay_samples must be a whole number >= 0, got {delay_samples!r}", name="delay_samples")
    delay_s = delay_samples / rate_hz
    plant, _, base = sc.build()
    t_final = base.path.motion_time + SETTLE
    tried = family() if candidates is None else candidates
    log = logging.getLogger("micromacro")
    level = log.level
    log.setLevel(max(level, logging.WARNING))  # not the method choice of each candidate's rest solve
    try:
        for c in tried:
            _try(c, plant, base, rate_hz, delay_s, t_final, literal)
    finally:
        log.setLevel(level)
    out = Design(sc.name, float(rate_hz), delay_samples, literal, None, tried)
    for c in sorted((c for c in tried if c.status == "ok"), key=lambda c: c.peak_error_m or math.inf):
        designed = sc.with_values({**c.gains, "rate_hz": float(rate_hz), "delay_s": delay_s})
        outcome = run(designed)  # step 3: the scenario as micromacro run runs it
        if outcome.status == Status.OK:
            out.chosen, out.scenario, out.outcome = c, designed, outcome
            break
        c.status, c.message = f"run {outcome.status.value}", outcome.message
    return out


def _try(c: Candidate, plant: FlexibleRobot, base: ConstraintController, rate_hz: float, delay_s: float,
         t_final: float, literal: bool) -> None:  # fmt: skip
    """Steps 1 and 2 of the module docstring for one candidate (its fields filled)."""
    try:
        lin = rates.linearise(plant, _controller(base, c, None, 0.0))
    except MicromacroError as e:
        c.status, c.message = "no rest state", str(e).split(";")[0]
        return
    c.rest_radius, c.rest_margin = radii(rates.transition(lin, rate_hz, delay_s), lin.closed, rate_hz)
    if not _holds(c.rest_radius, c.rest_margin, literal):
        c.status = "unstable at rest" if c.rest_radius >= 1.0 else "radius above 0.95 at rest"
        return
    ctrl = _controller(base, c, rate_hz, delay_s)
    try:
        r = simulate(plant, ctrl, t_final=t_final, output_dt=0.01)
    except MicromacroError as e:
        c.status = "out of reach" if "reach" in str(e) else "diverged" if "diverged" in str(e) else "failed"
        c.message = str(e).split(" in state")[0]
        return
    err = np.linalg.norm(r.ee - r.desired, axis=1)
    c.peak_error_m, c.final_error_m = float(err.max()), float(err[-1])
    cont = _controller(base, c, None, 0.0)
    worst, worst_margin = c.rest_radius, c.rest_margin
    for i in np.linspace(0, len(r.t) - 1, PATH_POINTS + 2)[1:-1].round().astype(int):
        x = np.concatenate([r.q[i], r.v[i]])
        lin = rates.linearise(plant, cont, x, t=float(r.t[i]))
        radius, margin = radii(rates.transition(lin, rate_hz, delay_s), lin.closed, rate_hz)
        worst, worst_margin = max(worst, radius), max(worst_margin, margin)
    c.path_radius, c.path_margin = worst, worst_margin
    c.status = "ok" if _holds(worst, worst_margin, literal) else "radius above the limit along the path"


def write(d: Design, path: str | Path) -> Path:
    """The designed scenario as a TOML file at ``path``: the case's file with the chosen gains,
    ``rate_hz`` and ``delay_s`` in ``[controller]`` (tomlkit: the comments and layout kept), its
    name ``<case>-<rate>hz``; written atomically."""
    import tomlkit

    from ..files import write_atomic

    if d.scenario is None or d.chosen is None:
        raise ParameterError(f"{d.case}: no design to write ({d.statement()})", name="design")
    source = d.scenario.source
    doc = tomlkit.parse(Path(source).read_text(encoding="utf-8")) if source else tomlkit.document()
    _merge(doc, d.scenario.data)  # the design's changes (gains, rate, delay, the plant and model chosen)
    doc["name"] = f"{d.case}-{d.rate_hz:g}hz"
    robot = doc.get("robot")
    if isinstance(robot, str) and source and not Path(robot).is_absolute():  # the file may be written elsewhere
        doc["robot"] = tomlkit.item((Path(source).parent / str(robot)).resolve().as_posix())
    doc.add(tomlkit.comment(f"gains from: micromacro design {d.case} --rate {d.rate_hz:g} --delay-samples "
                            f"{d.delay_samples}: {d.statement()}"))  # fmt: skip
    out = Path(path)
    write_atomic(out, tomlkit.dumps(doc).encode("utf-8"))
    return out


def _merge(doc: MutableMapping[str, Any], data: dict[str, object]) -> None:
    """Set in the tomlkit document ``doc`` every value of ``data`` it lacks or holds otherwise
    (tables recursively), leaving the rest and the comments as they are."""
    import tomlkit

    for key, value in data.items():
        if isinstance(value, dict):
            if key not in doc or not isinstance(doc[key], dict):
                doc[key] = tomlkit.table()
            _merge(doc[key], value)
        elif key not in doc or doc[key] != value:
            item = tomlkit.item(value)  # a new item: the old value's comment no longer applies
            item.comment("set by micromacro design")
            doc[key] = item


def table(d: Design) -> str:
    """The candidates as a markdown table (the passing ones first, by peak error)."""
    rows = sorted(d.candidates, key=lambda c: (c.status != "ok", c.peak_error_m or math.inf, c.rest_margin or 9.0))
    lines = [
        "| kp [1/s^2] | kv [1/s] | macro_kp [1/s^2] | macro_kd [1/s] | radius at rest (sampling's modes) | "
        "along the path | peak error [m] | status |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in rows:
        rest = "-" if c.rest_radius is None else f"{c.rest_radius:.6f} ({c.rest_margin:.3f})"
        path = "-" if c.path_radius is None else f"{c.path_radius:.6f} ({c.path_margin:.3f})"
        peak = "-" if c.peak_error_m is None else f"{c.peak_error_m:.4g}"
        lines.append(
            f"| {c.kp:g} | {c.kv:g} | {c.macro_kp:g} | {c.macro_kd:g} | {rest} | {path} | {peak} | {c.status} |"
        )
    return "\n".join(lines)


def copy_with(sc: Scenario, **sections: dict[str, object]) -> Scenario:
    """``sc`` with the given sections' keys set (e.g. ``nominal={"modes": 2, "shape": "clamped-mass"}``)."""
    data = copy.deepcopy(sc.data)
    for name, keys in sections.items():
        cast("dict[str, object]", data.setdefault(name, {})).update(keys)  # a scenario's sections are tables
    return Scenario(name=sc.name, data=data, source=sc.source)
