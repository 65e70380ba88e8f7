"""What control rate does the method need? The sampled-data loop's stability limit from the loop
linearised at rest, confirmed by simulation (docs/hardware.md; issue 13, item 4).

The closed loop at rest x' = f(x, tau), tau = g(x) (the law, eqs. 5-17) is linearised into the
plant part and the controller part,

    A = df/dx at fixed tau (2 n, 2 n),  B = df/dtau (2 n, m),  K = dg/dx (m, 2 n),

(A + B K is the continuous closed loop's Jacobian: checked in tests/test_rates.py). With the
torque held (ZOH) over T = 1 / rate and applied D = d T + f later (0 <= f < T), over one period

    x_{k+1} = Phi x_k + Phi(T - f) Gamma(f) u_{k-d-1} + Gamma(T - f) u_{k-d},  u_j = K x_j,

Phi(h) = e^{A h}, Gamma(h) = int_0^h e^{A s} ds B (one matrix exponential of [[A, B], [0, 0]] h).
With the past torques u_{k-1} ... u_{k-d-1} as extra states, the sampled loop is linear and
time-invariant; it is stable when its transition matrix has spectral radius < 1. The lowest
stable rate is found on a logarithmic grid and refined by bisection (:func:`stability_limit`);
:func:`confirm` then simulates the motion at the found rate and above it (the peak end-effector
error against the continuous run's) and below it (the run must diverge).

Run ``python -m micromacro.studies.rates nominal fig3a fig6a`` for the table of docs/hardware.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import SupportsFloat

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ..control.config import SensorConfig
from ..control.controller import ConstraintController
from ..exceptions import Diverged, MicromacroError, ParameterError
from ..model.robot import FlexibleRobot
from ..simulation.integrate import initial_state, loop_torques, simulate
from ..simulation.loop import ClosedLoop
from .compensation import compensate
from .scenarios import Scenario

Array = NDArray[np.float64]
_STEP = 1e-7  # relative central-difference step of the linearisation (as ClosedLoop's Jacobian)
REALISTIC_SENSORS = SensorConfig(  # the study's "realistic" sensors (docs/hardware.md says why)
    encoder_counts=2**20,  # a 20-bit absolute encoder: 6.0e-6 rad per count
    rate_noise=1e-3,  # [rad/s] a filtered joint-rate estimate
    elastic_noise=1e-5,  # [m] strain-gauge modal amplitudes
    elastic_rate_noise=1e-3,  # [m/s]
    endpoint_noise=1e-5,  # [m] a laser tracker / camera at 10 um
    endpoint_rate_noise=1e-3,  # [m/s]
    seed=1,
)


@dataclasses.dataclass(frozen=True)
class Linearised:
    """The loop at rest split into plant and controller: x' = A x + B tau, tau = K x (deviations
    from the rest state x0 and its torque tau0)."""

    A: Array
    B: Array
    K: Array
    x0: Array
    tau0: Array

    @property
    def closed(self) -> Array:
        """A + B K: the continuous closed loop's Jacobian (2 n, 2 n) [1/s]."""
        return self.A + self.B @ self.K


def linearise(
    plant: FlexibleRobot, controller: ConstraintController, x0: Array | None = None, *, t: float = 0.0
) -> Linearised:
    """A, B, K of the loop at the state ``x0`` and time ``t`` [s] (default the rest state at t = 0;
    a state of a run: the loop linearised along the path, the law's time held) by central
    differences (relative step 1e-7) of :meth:`ClosedLoop.plant_rhs` and of the law's torques."""
    loop = ClosedLoop(plant, controller, controller.path)
    x0 = initial_state(plant, controller) if x0 is None else np.asarray(x0, dtype=np.float64)
    tau0 = loop_torques(loop, t, x0)
    nx, m = x0.size, tau0.size
    a, b, k = np.empty((nx, nx)), np.empty((nx, m)), np.empty((m, nx))
    for i in range(nx):
        h = _STEP * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        a[:, i] = (loop.plant_rhs(t, xp, tau0) - loop.plant_rhs(t, xm, tau0)) / (2 * h)
        k[:, i] = (loop_torques(loop, t, xp) - loop_torques(loop, t, xm)) / (2 * h)
    for j in range(m):
        h = _STEP * max(1.0, abs(tau0[j]))
        tp, tm = tau0.copy(), tau0.copy()
        tp[j] += h
        tm[j] -= h
        b[:, j] = (loop.plant_rhs(t, x0, tp) - loop.plant_rhs(t, x0, tm)) / (2 * h)
    return Linearised(a, b, k, x0, tau0)


def _zoh(a: Array, b: Array, h: float) -> tuple[Array, Array]:
    """(Phi, Gamma) = (e^{A h}, int_0^h e^{A s} ds B) of a hold of h [s]."""
    nx, m = b.shape
    big = np.zeros((nx + m, nx + m))
    big[:nx, :nx], big[:nx, nx:] = a * h, b * h
    e = scipy.linalg.expm(big)
    return e[:nx, :nx], e[:nx, nx:]


def transition(lin: Linearised, rate_hz: float, delay_s: float = 0.0) -> Array:
    """The sampled loop's transition matrix over one period 1 / rate_hz [s] with the delay
    ``delay_s`` [s] (module docstring), on z_k = [x_k; u_{k-1}; ...; u_{k-L}], L = the number of
    past torques the delay needs."""
    if not rate_hz > 0 or not delay_s >= 0:
        raise ParameterError(f"rate_hz must be > 0 and delay_s >= 0, got {rate_hz!r}, {delay_s!r}", name="rate_hz")
    period = 1.0 / rate_hz
    samples = delay_s * rate_hz
    if abs(samples - round(samples)) <= 1e-9 * max(1.0, samples):
        d, f = round(samples), 0.0  # a whole number of samples
    else:
        d = math.floor(samples)
        f = delay_s - d * period  # [s] 0 < f < period
    a, b, k = lin.A, lin.B, lin.K
    nx, m = b.shape
    big_l = d + (1 if f > 0 else 0)  # past torques held as states
    size = nx + big_l * m
    phi, _ = _zoh(a, b, period)
    parts: list[tuple[int, Array]] = []  # (j: the torque u_{k-j}, its input matrix)
    if f > 0:
        phi2, g2 = _zoh(a, b, period - f)
        _, g1 = _zoh(a, b, f)
        parts = [(d + 1, phi2 @ g1), (d, g2)]
    else:
        _, g = _zoh(a, b, period)
        parts = [(d, g)]
    t = np.zeros((size, size))
    t[:nx, :nx] = phi
    for j, g in parts:
        if j == 0:
            t[:nx, :nx] += g @ k
        else:
            t[:nx, nx + (j - 1) * m : nx + j * m] += g
    if big_l:
        t[nx : nx + m, :nx] = k  # the new u_k
        for i in range(1, big_l):  # shift the history
            t[nx + i * m : nx + (i + 1) * m, nx + (i - 1) * m : nx + i * m] = np.eye(m)
    return t


def spectral_radius(lin: Linearised, rate_hz: float, delay_samples: float = 0.0) -> float:
    """max |eig| of :func:`transition` at ``rate_hz`` [Hz] with a delay of ``delay_samples``
    control periods (< 1: the sampled loop is stable at rest)."""
    return float(np.abs(np.linalg.eigvals(transition(lin, rate_hz, delay_samples / rate_hz))).max())


def stability_limit(
    lin: Linearised, delay_samples: float = 0.0, lo: float = 10.0, hi: float = 1e6, points: int = 120
) -> float:
    """The lowest rate [Hz] in [lo, hi] above which the sampled loop (with ``delay_samples``
    periods of delay) is stable on a logarithmic grid of ``points`` rates, refined by bisection
    to 0.1 %; ``inf`` when it is unstable at ``hi``, ``lo`` when stable everywhere."""
    grid = np.geomspace(lo, hi, points)
    stable = np.array([spectral_radius(lin, f, delay_samples) < 1.0 for f in grid])
    if not stable[-1]:
        return math.inf
    unstable = np.flatnonzero(~stable)
    if unstable.size == 0:
        return float(lo)
    a, b = float(grid[unstable[-1]]), float(grid[unstable[-1] + 1])  # unstable at a, stable at b
    while b / a > 1.001:
        mid = math.sqrt(a * b)
        if spectral_radius(lin, mid, delay_samples) < 1.0:
            b = mid
        else:
            a = mid
    return b


@dataclasses.dataclass
class Variant:
    """One row of the study: a name and the scenario changes it makes (:meth:`Scenario.with_values`)."""

    name: str
    values: dict[str, float] = dataclasses.field(default_factory=dict)


VARIANTS = (
    Variant("paper gains"),
    Variant("macro_kd = 1 1/s, macro_kp = 2.5 1/s^2", {"macro_kd": 1.0, "macro_kp": 2.5}),
    Variant("armature 0.5 kg m^2", {"armature": 0.5}),
    Variant("armature 5 kg m^2", {"armature": 5.0}),
)


def _float(value: object) -> float:
    """A number of a study row (the rows hold numbers, None and names): TypeError otherwise."""
    if not isinstance(value, SupportsFloat):
        raise TypeError(f"a study row's value is not a number: {value!r}")
    return float(value)


def _controller(sc: Scenario) -> tuple[FlexibleRobot, ConstraintController]:
    """The plant and the case's final controller (with the G of its compensation procedure,
    computed with the continuous law)."""
    plant, _, ctrl = sc.build()
    kind = sc.data.get("compensation", "none")
    if kind != "none":
        comp = compensate(plant, ctrl, stages=1 if kind == "delta_st" else 2)
        ctrl = ctrl.with_G(comp.G1 if comp.G2 is None else comp.G2)  # G2 with two stages (kind "delta_ss")
    return plant, ctrl


def _with(ctrl: ConstraintController, **changes: object) -> ConstraintController:
    return ConstraintController(ctrl.nominal, ctrl.path, ctrl.config.replace(**changes), reference=ctrl.reference)


def peak_error(plant: FlexibleRobot, ctrl: ConstraintController, span: float) -> tuple[float, float | None]:
    """(peak end-effector error [m] over [0, span] s, or inf, the time [s] it diverged or None)."""
    try:
        r = simulate(plant, ctrl, t_final=span, output_dt=1e-3)
    except Diverged as e:
        return math.inf, e.time
    except MicromacroError:
        return math.inf, None
    return float(np.linalg.norm(r.ee - r.desired, axis=1).max()), None


def study(
    case: str,
    variants: Sequence[Variant] = VARIANTS,
    *,
    confirm: bool = True,
    ladder: Sequence[float] = (1.0, 1.5, 2.0, 3.0),
    below: float = 0.8,
    periods: int = 400,
    max_samples: int = 5000,
    on_row: Callable[[dict[str, object]], None] | None = None,
) -> list[dict[str, object]]:
    """The rate study of one case: per variant, the stability limit [Hz] with no delay and with
    one sample of delay (:func:`stability_limit`), the fastest pole at rest [1/s]; with
    ``confirm``, simulated over the motion: the continuous peak error [m], the lowest rate of
    ``ladder`` x limit whose peak error stays within 2x of it (without delay, with one sample of
    delay, and with :data:`REALISTIC_SENSORS`), and whether ``below`` x limit diverges within
    ``periods`` control periods (at most the motion). The confirming runs cover the motion or its
    first ``max_samples`` control periods at the limit (``span_s``), whichever is shorter: at the
    paper gains' 10 kHz the first 0.5 s (a sampled run costs about 3 ms of wall time per
    simulated ms there); the continuous peak error is over the same span. A variant that cannot
    run (no rest state, say) gives a row with its ``error``; ``on_row`` is called with each row
    as it is done."""
    rows: list[dict[str, object]] = []
    base = Scenario.load(case)
    for var in variants:
        sc = base.with_values(var.values) if var.values else base
        try:
            plant, ctrl = _controller(sc)
        except MicromacroError as e:  # e.g. no rest state with that variant: a row saying why
            rows.append({"case": case, "variant": var.name, "error": f"{type(e).__name__}: {e}"})
            if on_row is not None:
                on_row(rows[-1])
            continue
        lin = linearise(plant, ctrl)
        poles = np.linalg.eigvals(lin.closed)
        row: dict[str, object] = {
            "case": case,
            "variant": var.name,
            "fastest_pole_1_per_s": float(np.real(poles).min()),
            "limit_hz": stability_limit(lin),
            "limit_delay1_hz": stability_limit(lin, 1.0),
            # the variant's cost in accuracy: the continuous run's peak error over the whole motion [m]
            "motion_peak_error_m": peak_error(plant, ctrl, ctrl.path.motion_time)[0],
        }
        if confirm:
            span = min(ctrl.path.motion_time, max_samples / _float(row["limit_hz"]))
            row["span_s"] = span
            start = time.perf_counter()
            cont, _ = peak_error(plant, ctrl, span)
            row["continuous_peak_error_m"] = cont
            for key, limit, extra in (
                ("", row["limit_hz"], {}),
                ("_delay1", row["limit_delay1_hz"], {"delay": 1}),
                ("_noise", row["limit_hz"], {"sensors": REALISTIC_SENSORS}),
            ):
                found, err = None, None
                for factor in ladder if math.isfinite(cont) else ():  # no 2x criterion when the continuous run fails
                    rate = float(math.ceil(factor * _float(limit) / 10.0) * 10.0)  # [Hz] rounded up to 10 Hz
                    changes: dict[str, object] = {"rate_hz": rate, "sensors": extra.get("sensors")}
                    if extra.get("delay"):
                        changes["delay_s"] = 1.0 / rate
                    peak, _ = peak_error(plant, _with(ctrl, **changes), span)
                    if peak <= 2.0 * cont:
                        found, err = rate, peak
                        break
                row[f"within_2x{key}_hz"] = found
                row[f"within_2x{key}_peak_error_m"] = err
            slow = float(math.floor(below * _float(row["limit_hz"]) / 10.0) * 10.0)
            _, t_div = peak_error(plant, _with(ctrl, rate_hz=slow), min(span, periods / slow))
            row["below_rate_hz"] = slow
            row["below_spectral_radius"] = spectral_radius(lin, slow)
            row["below_diverged_at_s"] = t_div
            row["wall_s"] = time.perf_counter() - start
        rows.append(row)
        if on_row is not None:
            on_row(row)
    return rows


def markdown(rows: Sequence[dict[str, object]]) -> str:
    """The study's table (docs/hardware.md); an error of "fails" is a run that did not finish
    (diverged, or left the micro arm's reach)."""

    def hz(v: object) -> str:
        return "-" if v is None else "unstable" if v == math.inf else f"{_float(v):,.0f}"

    def m(v: object) -> str:
        return "-" if v is None else "fails" if v == math.inf else f"{_float(v):.3g}"

    head = (
        "| case | variant | continuous peak error over the motion [m] | fastest pole [1/s] | stable from [Hz] | "
        "... 1 sample delay [Hz] | span [s] | continuous peak error over the span [m] | within 2x [Hz] (error [m]) "
        "| ... 1 sample delay | ... realistic noise | 0.8x limit |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | {r['variant']} | {r['error']} |" + " |" * 9)
            continue
        div = r.get("below_diverged_at_s")
        below = "-" if "below_rate_hz" not in r else (
            f"{hz(r['below_rate_hz'])} Hz: diverged at {_float(div):.4f} s" if div is not None else
            f"{hz(r['below_rate_hz'])} Hz: no divergence"
        )  # fmt: skip
        cells = [
            str(r["case"]),
            str(r["variant"]),
            m(r.get("motion_peak_error_m")),
            f"{_float(r['fastest_pole_1_per_s']):.3g}",
            hz(r["limit_hz"]),
            hz(r["limit_delay1_hz"]),
            m(r.get("span_s")),
            m(r.get("continuous_peak_error_m")),
            *(
                f"{hz(r.get(f'within_2x{k}_hz'))} ({m(r.get(f'within_2x{k}_peak_error_m'))})"
                for k in ("", "_delay1", "_noise")
            ),
            below,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m micromacro.studies.rates CASE ... [--no-confirm] [--json]``."""
    p = argparse.ArgumentParser(prog="python -m micromacro.studies.rates", description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="+", help="case names or scenario files")
    p.add_argument("--no-confirm", action="store_true", help="the linear analysis only (seconds)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of the Markdown table")
    p.add_argument("--variant", type=int, action="append", help="only these rows of VARIANTS (0-based; repeatable)")
    args = p.parse_args(argv)
    variants = VARIANTS if not args.variant else [VARIANTS[i] for i in args.variant]

    def progress(row: dict[str, object]) -> None:  # one JSON line per row on stderr, as it is done
        print(json.dumps(row), file=sys.stderr, flush=True)

    rows = [row for case in args.cases for row in study(case, variants, confirm=not args.no_confirm, on_row=progress)]
    print(json.dumps(rows, indent=2) if args.json else markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
