"""The cost of sampled-data control: one sample in units of the closed loop's right-hand side.

    python benchmarks/sampled.py [--json] [--quick]

For fig3a and fig6a, each with the paper's gains and with 5 kg m^2 of rotor inertia on every rigid
joint of plant and model (``armature``; the paper's gains need 7-10 kHz, the rotor inertia brings
the limit to about 150 Hz, docs/hardware.md), in one run and one process:

- ``rhs_us``: the median time [us] of one closed-loop right-hand side (``ClosedLoop.__call__``,
  what ``rhs_us`` of benchmarks/run.py times on fig6a) at states along the case's continuous run.
- **cost per sample** at 1, 10 and 100 kHz, in units of that case's ``rhs_us``: the marginal CPU
  time (``time.process_time``) of the sampled run between two spans of the motion, divided by the
  control samples between them (the fixed work of a run, its rest state, poles and result,
  cancels; the median of three such pairs), for the scheme between samples of the library
  (``holds="carried"``) and the one it replaced (``holds="restart"``, one solve_ivp per hold). A
  rate below the loop's stability limit (1 kHz with the paper's gains) diverges within
  milliseconds: reported as such.
- **whole run at 1 kHz** (the motion and 0.5 s of settling, fig3a's and fig6a's rotor-inertia
  variants, which hold at 1 kHz): CPU of the sampled run against the continuous one (``method`` of
  the scenario: the compiled Radau), both schemes.
- **agreement** of the two schemes' peak and final path errors on :data:`AGREEMENT` (the sampled
  cases of tests/test_sampled.py and the confirming runs of docs/hardware.md's rate table), the
  first also against a reference at rtol 1e-10.

One BLAS thread (single_thread). ``sampled_cost`` (fig6a, 1 kHz, wall times) is what
benchmarks/run.py reports under ``sampled_1khz``.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fixtures import machine

from micromacro.control.controller import ConstraintController
from micromacro.exceptions import Diverged, SimulationError
from micromacro.model.robot import FlexibleRobot
from micromacro.simulation.integrate import initial_state, simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario

RATE = 1000.0  # [Hz] sampled_cost's rate
ARMATURE = 5.0  # [kg m^2] per rigid joint
RATES = (1e3, 1e4, 1e5)  # [Hz]
# [s] the two spans whose difference gives the marginal cost per sample, per rate and scheme
SPANS = {
    ("carried", 1e3): (0.2, 1.0),
    ("carried", 1e4): (0.05, 0.25),
    ("carried", 1e5): (0.01, 0.05),
    ("restart", 1e3): (0.2, 0.6),
    ("restart", 1e4): (0.02, 0.08),
    ("restart", 1e5): (0.004, 0.012),
}
SETTLE = 0.5  # [s] after the motion, in the whole-run comparison
REPEATS = 3  # pairs of runs per cost per sample (their median)


def _timed(plant: object, ctrl: ConstraintController, span: float) -> dict[str, object]:
    start = time.perf_counter()
    try:
        r = simulate(plant, ctrl, t_final=span, output_dt=1e-3)  # type: ignore[arg-type]
    except Diverged as e:
        return {"wall_s": time.perf_counter() - start, "diverged_at_s": e.time, "peak_error_m": None}
    info = r.metadata["integrator"]
    return {
        "wall_s": time.perf_counter() - start,
        "diverged_at_s": None,
        "peak_error_m": float(np.linalg.norm(r.ee - r.desired, axis=1).max()),
        "rhs_evaluations": info["rhs_evaluations"],  # type: ignore[index]
        "njev": info["njev"],  # type: ignore[index]
    }


def sampled_cost(g2: np.ndarray, span: float) -> dict[str, object]:
    """Wall time [s] of fig6a over ``span`` [s] of its motion: continuous and sampled at 1 kHz, with
    the rotor inertia that holds at 1 kHz and with the paper's gains (cost until divergence)."""
    out: dict[str, object] = {"rate_hz": RATE, "span_s": span, "armature_kg_m2": ARMATURE}
    for key, values in (("armature", {"armature": ARMATURE}), ("paper_gains", {})):
        sc = Scenario.load("fig6a")
        plant, nominal, ctrl = (sc.with_values(values) if values else sc).build()
        ctrl = ctrl.with_G(g2)
        sampled = _at_rate(nominal, ctrl, RATE)
        cont = _timed(plant, ctrl, span)
        samp = _timed(plant, sampled, span)
        out[key] = {
            "continuous": cont,
            "sampled": samp,
            "cost_ratio": float(samp["wall_s"]) / float(cont["wall_s"]),  # type: ignore[arg-type]
            # [us] per control sample integrated (until the divergence when it diverged)
            "us_per_sample": 1e6 * float(samp["wall_s"]) / (RATE * float(samp["diverged_at_s"] or span)),  # type: ignore[arg-type]
        }
    return out


def _at_rate(nominal: FlexibleRobot, ctrl: ConstraintController, rate: float) -> ConstraintController:
    return ConstraintController(nominal, ctrl.path, ctrl.config.replace(rate_hz=rate), reference=ctrl.reference)


def rhs_us(plant: FlexibleRobot, ctrl: ConstraintController, rounds: int) -> float:
    """The median time [us] of one closed-loop right-hand side at 50 states of the continuous run."""
    r = simulate(plant, ctrl, t_final=ctrl.path.motion_time, output_dt=ctrl.path.motion_time / 50)
    states = [(float(t), np.ascontiguousarray(np.concatenate([q, v]))) for t, q, v in zip(r.t, r.q, r.v, strict=True)]
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    clock, samples = time.perf_counter_ns, []
    for _ in range(rounds):
        for t, x in states:
            t0 = clock()
            loop(t, x)
            samples.append(clock() - t0)
    return float(np.median(samples)) / 1e3


def _cpu(plant: FlexibleRobot, ctrl: ConstraintController, span: float, holds: str) -> tuple[float, str | None, object]:
    """(CPU [s] of one simulate over ``span`` [s], the hold method, the divergence time or None)."""
    start = time.process_time()
    try:
        r = simulate(plant, ctrl, t_final=span, output_dt=1e-3, holds=holds)
    except SimulationError as e:
        return time.process_time() - start, None, e.time
    method = r.metadata["integrator"].get("holds", {}).get("method")  # type: ignore[union-attr]
    return time.process_time() - start, method, None


def per_sample(plant: FlexibleRobot, nominal: FlexibleRobot, ctrl: ConstraintController, rate: float,
               holds: str, quick: bool) -> dict[str, object]:  # fmt: skip
    """The marginal CPU [us] per control sample between the two spans of :data:`SPANS`: the
    median of :data:`REPEATS` pairs of runs (one in quick mode), each pair's difference over the
    samples between them."""
    sampled = _at_rate(nominal, ctrl, rate)
    short, long_ = SPANS[(holds, rate)]
    if quick:
        long_ = short + (long_ - short) / 4
    _cpu(plant, sampled, max(2.0 / rate, 2e-3), holds)  # warm: the first run of a layout binds its kernels
    samples = round((long_ - short) * rate)
    costs, method = [], None
    for _ in range(1 if quick else REPEATS):
        c_short, _, div = _cpu(plant, sampled, short, holds)
        if div is not None:
            return {"diverged_at_s": div, "cpu_s": c_short}
        c_long, method, div = _cpu(plant, sampled, long_, holds)
        if div is not None:
            return {"diverged_at_s": div, "cpu_s": c_long}
        costs.append(1e6 * (c_long - c_short) / samples)
    return {"us_per_sample": float(np.median(costs)), "us_per_sample_all": costs, "method": method,
            "spans_s": [short, long_]}  # fmt: skip


def whole_run(
    plant: FlexibleRobot, nominal: FlexibleRobot, ctrl: ConstraintController, quick: bool
) -> dict[str, object]:
    """CPU [s] of the motion and :data:`SETTLE`: continuous, and sampled at 1 kHz by both schemes."""
    t_final = ctrl.path.motion_time + SETTLE if not quick else 0.5
    sampled = _at_rate(nominal, ctrl, 1e3)
    out: dict[str, object] = {"t_final_s": t_final}
    start = time.process_time()
    simulate(plant, ctrl, t_final=t_final, output_dt=1e-3)
    out["continuous_cpu_s"] = time.process_time() - start
    for holds in ("carried", "restart"):
        cpu, method, div = _cpu(plant, sampled, t_final, holds)
        out[holds] = {"cpu_s": cpu, "method": method, "diverged_at_s": div,
                      "ratio_to_continuous": cpu / float(out["continuous_cpu_s"])}  # type: ignore[arg-type]  # fmt: skip
    return out


# the agreement runs: (case, rotor inertia [kg m^2], rate [Hz], span [s]): the sampled cases of
# tests/test_sampled.py and the confirming runs of docs/hardware.md's rate table
AGREEMENT = [
    ("fig3a", 0.0, 1e4, 0.5), ("fig3a", 0.0, 1e5, 0.2), ("fig6a", 0.0, 1e5, 0.1), ("fig3a", 5.0, 1e3, 2.5),
    ("fig3a", 0.0, 9710.0, 0.515), ("fig6a", 0.0, 6590.0, 0.759), ("fig3a", 0.5, 1920.0, 2.0),
    ("fig3a", 5.0, 160.0, 2.0), ("fig6a", 5.0, 160.0, 5.0), ("fig6a", 0.5, 1830.0, 4.12),
]  # fmt: skip
TIGHT = {"rtol": 1e-10, "atol": (1e-13, 1e-11)}  # the reference of the first agreement run


def agreement(quick: bool) -> list[dict[str, object]]:
    """Peak and final path errors [m] of the carried and the restarted holds on :data:`AGREEMENT`
    (the first also at :data:`TIGHT` tolerances, the reference both are measured against)."""
    rows = []
    for i, (case, armature, rate, span) in enumerate(AGREEMENT[:3] if quick else AGREEMENT):
        sc = Scenario.load(case)
        plant, nominal, ctrl = (sc.with_values({"armature": armature}) if armature else sc).build()
        sampled = _at_rate(nominal, ctrl, rate)
        row: dict[str, object] = {"case": case, "armature_kg_m2": armature, "rate_hz": rate, "span_s": span}
        runs = [("carried", {}), ("restart", {})] + ([("reference", TIGHT)] if i == 0 else [])
        for name, tol in runs:
            holds = "restart" if name == "restart" else "carried"
            r = simulate(plant, sampled, t_final=span, output_dt=1e-3, holds=holds, **tol)  # type: ignore[arg-type]
            e = np.linalg.norm(r.ee - r.desired, axis=1)
            row[name] = {"peak_m": float(e.max()), "final_m": float(e[-1]),
                         "method": r.metadata["integrator"]["holds"]["method"]}  # type: ignore[index]  # fmt: skip
        new, old = row["carried"], row["restart"]
        for key in ("peak_m", "final_m"):
            d = abs(new[key] - old[key])  # type: ignore[index, operator]
            row[f"{key[:-2]}_difference_m"] = d
            row[f"{key[:-2]}_agrees"] = bool(d <= max(1e-9, 1e-6 * abs(old[key])))  # type: ignore[index, arg-type]
        rows.append(row)
    return rows


def run(quick: bool) -> dict[str, object]:
    started = time.perf_counter()
    cases: list[dict[str, object]] = []
    for case in ("fig3a", "fig6a"):
        for armature in (0.0, ARMATURE):
            sc = Scenario.load(case)
            plant, nominal, ctrl = (sc.with_values({"armature": armature}) if armature else sc).build()
            loop = ClosedLoop(plant, ctrl, ctrl.path)
            x0 = initial_state(plant, ctrl, loop=loop)
            eig = np.linalg.eigvals(loop.plant_structured_jacobian(0.0, x0, np.zeros(plant.actuation_matrix.shape[1])))
            row: dict[str, object] = {
                "case": case,
                "armature_kg_m2": armature,
                "rhs_us": rhs_us(plant, ctrl, rounds=3 if quick else 10),
                "plant_spectral_radius_1_per_s": float(np.abs(eig).max()),
            }
            for holds in ("carried", "restart"):
                row[holds] = {f"{rate:g}": per_sample(plant, nominal, ctrl, rate, holds, quick) for rate in RATES}
            for holds in ("carried", "restart"):
                for v in row[holds].values():  # type: ignore[attr-defined]
                    if "us_per_sample" in v:
                        v["rhs_us_per_sample"] = v["us_per_sample"] / float(row["rhs_us"])  # type: ignore[arg-type]
            if armature:
                row["whole_run_1khz"] = whole_run(plant, nominal, ctrl, quick)
            cases.append(row)
            print(f"# {case} armature {armature:g}: done at {time.perf_counter() - started:.0f} s", file=sys.stderr)
    agree = agreement(quick)
    return {
        "cases": cases,
        "agreement": agree,
        "machine": machine(),
        "command": "python benchmarks/sampled.py" + (" --quick" if quick else ""),
        "wall_s": time.perf_counter() - started,
    }


def _cell(v: dict[str, object]) -> str:
    if "diverged_at_s" in v:
        return f"diverged at {float(v['diverged_at_s']):.4f} s"  # type: ignore[arg-type]
    return f"{float(v['rhs_us_per_sample']):.2f} ({v['method'] or '-'})"  # type: ignore[arg-type]


def table(r: dict[str, object]) -> str:
    lines = [
        "cost per control sample [rhs_us] (carried: the hold method; restart: the scheme before)",
        f"  {'case':6s} {'armature':>8s} {'rhs_us':>7s} {'scheme':8s} {'1 kHz':>22s} {'10 kHz':>22s} {'100 kHz':>22s}",
    ]
    for c in r["cases"]:  # type: ignore[attr-defined]
        for holds in ("carried", "restart"):
            cells = [_cell(c[holds][f"{rate:g}"]) for rate in RATES]
            lines.append(
                f"  {c['case']:6s} {c['armature_kg_m2']:8g} {c['rhs_us']:7.1f} {holds:8s} "
                + " ".join(f"{x:>22s}" for x in cells)
            )
    lines.append("whole run at 1 kHz (the motion and 0.5 s of settling), CPU [s]")
    lines.append(f"  {'case':6s} {'armature':>8s} {'continuous':>10s} {'carried':>16s} {'restart':>16s}")
    for c in r["cases"]:  # type: ignore[attr-defined]
        w = c.get("whole_run_1khz")
        if w:
            cells = [f"{w[h]['cpu_s']:.2f} ({w[h]['ratio_to_continuous']:.2f}x)" for h in ("carried", "restart")]
            lines.append(f"  {c['case']:6s} {c['armature_kg_m2']:8g} {w['continuous_cpu_s']:10.2f} "
                         f"{cells[0]:>16s} {cells[1]:>16s}")  # fmt: skip
    lines.append("agreement with the restarted holds: peak and final path error [m] (1e-9 m or 1e-6 of it)")
    lines.append(f"  {'case':6s} {'armature':>8s} {'rate [Hz]':>9s} {'span [s]':>8s} {'peak carried':>13s} "
                 f"{'peak restart':>13s} {'d peak':>8s} {'d final':>8s} {'agree':>5s} {'methods':>14s}")  # fmt: skip
    for a in r.get("agreement", []):  # type: ignore[attr-defined]
        ok = "yes" if a["peak_agrees"] and a["final_agrees"] else "NO"
        lines.append(
            f"  {a['case']:6s} {a['armature_kg_m2']:8g} {a['rate_hz']:9g} {a['span_s']:8g} "
            f"{a['carried']['peak_m']:13.6e} {a['restart']['peak_m']:13.6e} {a['peak_difference_m']:8.1e} "
            f"{a['final_difference_m']:8.1e} {ok:>5s} {a['carried']['method'] + '/' + a['restart']['method']:>14s}"
        )
        if "reference" in a:
            ref = a["reference"]["peak_m"]
            off_new, off_old = abs(a["carried"]["peak_m"] - ref), abs(a["restart"]["peak_m"] - ref)
            lines.append(f"  {'':6s} reference (rtol 1e-10) peak {ref:.6e}: carried off by {off_new:.1e}, "
                         f"restart by {off_old:.1e}")  # fmt: skip
    lines.append(f"({r['command']}; {r['wall_s']:.0f} s; load {r['machine']['load_average_1min']:.2f})")  # type: ignore[index]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--quick", action="store_true", help="shorter spans, fewer rounds (a smoke run)")
    args = parser.parse_args(argv)
    r = run(args.quick)
    print(json.dumps(r, indent=1) if args.json else table(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
