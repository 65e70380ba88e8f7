"""The locked paper arm's free response: the library against Exudyn at equal accuracy, in one run.

    python benchmarks/free_response.py [--json] [--repeats N]

The case (``models/free-response.toml``): models/micro_macro_4link.urdf with joint1..joint4 locked
at 0.3, 0.9, 0.2, 0.3 rad, the beams undamped, at rest at the static sag under gravity, released at
t = 0 with gravity off, 2 s of free vibration; the payload's world (x, y) [m] every 1 ms.

- The library: ``load_robot(..., locked_joints=...).converged()`` (two clamped-mass modes per
  beam), ``static_equilibrium`` under gravity, ``simulate(plant, None, method="DOP853")`` at the
  tolerances :data:`RTOLS` (atol = 1e-3 rtol); its reference: rtol :data:`REFERENCE_RTOL`.
- Exudyn: benchmarks/exudyn_arm.py (ANCF cables, generalized-alpha at a fixed step) over
  :data:`ELEMENTS` x :data:`STEPS`; its reference: :data:`REFERENCE` (elements, step).

Accuracy of a run = RMS over the samples of |payload - its own reference| [m]. At each accuracy
level of :data:`LEVELS`: the library's loosest tolerance and Exudyn's cheapest (elements, step)
(by the table's CPU) within it, each timed again: a warm-up, then ``repeats`` runs, the median
CPU time of this process (``time.process_time``) and wall time; only the integration is timed
(``simulate``; Exudyn's ``SolveDynamic`` with its sensor's samples): the models' builds and static
solves are outside. The library's floor: its right-hand-side evaluations x rhs_us, rhs_us the
median time of one ``mm.Plant.calc`` (eq. (1): crba + nonLinearEffects + the compiled solve) at the
run's own states in a tight loop, measured right after the run's timing. One BLAS thread
(single_thread); Exudyn runs on one thread (its default).

Without Exudyn installed (``pip install exudyn``, the ``bench`` extra) the script says so and stops.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import functools
import importlib.util
import itertools
import json
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import exudyn_arm
import numpy as np
from exudyn_arm import exudyn_free_response  # re-exported: (elements, step) -> (t, payload_xy); imports exudyn lazily
from numpy.typing import NDArray

import micromacro as mm
from micromacro.simulation.system import ControlledSystem

__all__ = ["exudyn_free_response", "library_free_response", "measure"]

Array = NDArray[np.float64]

URDF = Path(__file__).resolve().parents[1] / "models" / "micro_macro_4link.urdf"
LOCKED = {"joint1": 0.3, "joint2": 0.9, "joint3": 0.2, "joint4": 0.3}  # [rad]
T_FINAL = 2.0  # [s]
OUTPUT_DT = 1e-3  # [s]
FRAME = "payload"
METHOD = "DOP853"
RTOLS = (1.0, 0.3, 0.1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8)  # the library's tolerances [-] (loose: DOP853 is
# stability-bound here, ~1500 evaluations at any rtol >= 0.01; at rtol 1 its step control may let it
# diverge, which the table shows)
REFERENCE_RTOL = 1e-10  # [-]
ATOL_PER_RTOL = 1e-3  # atol = 1e-3 rtol [rad, m; rad/s, m/s] (the coordinates are ~0.2, the rates ~1)
ELEMENTS = (2, 4, 8, 16)  # ANCF elements per beam
STEPS = (8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)  # [s] Exudyn's fixed steps
REFERENCE = (16, 1.25e-4)  # Exudyn's converged run: (elements, step [s])
SPATIAL_CHECK = (32, 5e-4)  # 32 elements against 16 at the same step: the reference's mesh
AXIAL_CHECK = (1e4, 1e6)  # EA / (EI / L^2) [-] around exudyn_arm.AXIAL_FACTOR, at (16, 5e-4)
CONVERGED = 1e-5  # [m] RMS: a refinement that changes the path by less has converged
LEVELS = (1e-3, 1e-4, 1e-5)  # [m] RMS: the accuracy levels compared
REPEATS = 5
RHS_ROUNDS = 3  # passes over the run's states for rhs_us


def rms(a: Array, b: Array) -> float:
    """RMS over time of |a - b| [m] for two (N, 2) paths."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=1))))


# ----------------------------------------------------------------------------- the library
@functools.cache
def library_problem() -> tuple[mm.FlexibleRobot, Array]:
    """The released plant (converged structure, undamped, gravity off) and its start x0 = [q0; 0]
    (q0 the static sag under gravity), shape (2 n,)."""
    robot = mm.load_robot(str(URDF), gravity=True, locked_joints=LOCKED)
    robot = robot.converged().with_parameters(damping={"link1": 0.0, "link2": 0.0})
    q0 = robot.static_equilibrium(robot.neutral())
    plant = robot.with_parameters(gravity=False)
    return plant, np.concatenate([q0, np.zeros_like(q0)])


def library_run(rtol: float, method: str = METHOD) -> tuple[mm.SimulationResult, float, float]:
    """One run of the library's free response at ``rtol`` (atol = :data:`ATOL_PER_RTOL` rtol):
    (result, CPU [s], wall [s] of the ``simulate`` call)."""
    plant, x0 = library_problem()
    cpu, wall = time.process_time(), time.perf_counter()
    res = mm.simulate(
        plant,
        None,
        t_final=T_FINAL,
        x0=x0,
        method=method,
        rtol=rtol,
        atol=ATOL_PER_RTOL * rtol,
        output_dt=OUTPUT_DT,
        frames=[FRAME],
    )
    return res, time.process_time() - cpu, time.perf_counter() - wall


def library_free_response(rtol: float, method: str = METHOD) -> tuple[Array, Array, dict[str, float]]:
    """The payload's free response on the library at ``rtol`` [-].

    Returns:
        t [s] (N,); the payload's world (x, y) [m] (N, 2); stats: ``evaluations`` (right-hand
        sides), ``cpu_s`` and ``wall_s`` [s] of the ``simulate`` call, ``rtol``, ``atol``.
    """
    res, cpu, wall = library_run(rtol, method)
    stats = {
        "evaluations": float(res.metadata["integrator"]["rhs_evaluations"]),  # type: ignore[index]  # metadata is a dict of objects
        "cpu_s": cpu,
        "wall_s": wall,
        "rtol": rtol,
        "atol": ATOL_PER_RTOL * rtol,
    }
    return res.t, res.frames[FRAME][:, :2], stats


def rhs_costs(states: Array, rounds: int = RHS_ROUNDS) -> dict[str, float]:
    """Median time [us] of one right-hand side at each of ``states`` (N, 2 n), interleaved:
    ``plant_calc_us`` = ``mm.Plant.calc`` (the floor), ``system_call_us`` = the composed system as
    ``simulate`` integrates it (the plant under zero torque, with its evaluation count and copy)."""
    plant, _ = library_problem()
    model = mm.Plant(plant)
    data = model.create_data()
    tau = np.zeros(len(plant.actuator_names))
    system = ControlledSystem(mm.Plant(plant), mm.ZeroTorque(plant))
    xs = [np.ascontiguousarray(x, dtype=np.float64) for x in states]
    clock = time.perf_counter_ns
    calc, call = [], []
    for _ in range(rounds):
        for x in xs:
            t0 = clock()
            model.calc(data, x, tau)
            t1 = clock()
            system(0.0, x)
            t2 = clock()
            calc.append(t1 - t0)
            call.append(t2 - t1)
    return {"plant_calc_us": statistics.median(calc) / 1e3, "system_call_us": statistics.median(call) / 1e3}


# ----------------------------------------------------------------------------- Exudyn
def exudyn_run(elements: int, step: float, axial_factor: float | None = None) -> tuple[Array, float, float]:
    """Build, static sag, then the timed free vibration: (payload (N, 2) [m], CPU [s], wall [s] of
    :func:`exudyn_arm.solve`)."""
    model = exudyn_arm.build(elements, axial_factor=exudyn_arm.AXIAL_FACTOR if axial_factor is None else axial_factor)
    exudyn_arm.static_equilibrium(model)
    cpu, wall = time.process_time(), time.perf_counter()
    _, xy, _ = exudyn_arm.solve(model, step)
    return xy, time.process_time() - cpu, time.perf_counter() - wall


# ----------------------------------------------------------------------------- measurements
def _median_timing(run: Callable[[], tuple[float, float]], repeats: int) -> dict[str, float]:
    run()  # warm-up
    cpu, wall = zip(*(run() for _ in range(repeats)), strict=True)
    return {"cpu_s": statistics.median(cpu), "wall_s": statistics.median(wall), "repeats": repeats}


def exudyn_table() -> dict[str, Any]:
    """Exudyn's convergence: every (elements, step) against :data:`REFERENCE`, the successive
    refinements, the reference's mesh (:data:`SPATIAL_CHECK`) and the axial stiffness
    (:data:`AXIAL_CHECK`)."""
    runs: dict[tuple[int, float], tuple[Array, float]] = {}
    for ne in ELEMENTS:
        for h in STEPS:
            xy, cpu, _ = exudyn_run(ne, h)
            runs[(ne, h)] = (xy, cpu)
    ref = runs[REFERENCE][0]
    table = [
        {"elements": ne, "step_s": h, "rms_m": rms(xy, ref), "cpu_s": cpu, "reference": (ne, h) == REFERENCE}
        for (ne, h), (xy, cpu) in runs.items()
    ]
    fine = STEPS[-1]
    by_elements = [
        {"elements": f"{a} -> {b}", "step_s": fine, "change_m": rms(runs[(a, fine)][0], runs[(b, fine)][0])}
        for a, b in itertools.pairwise(ELEMENTS)
    ]
    ne_ref = REFERENCE[0]
    by_step = [
        {"elements": ne_ref, "step_s": f"{a:g} -> {b:g}", "change_m": rms(runs[(ne_ref, a)][0], runs[(ne_ref, b)][0])}
        for a, b in itertools.pairwise(STEPS)
    ]
    for r in by_elements + by_step:
        r["converged"] = r["change_m"] < CONVERGED
    ne32, h32 = SPATIAL_CHECK
    xy32, _, _ = exudyn_run(ne32, h32)
    change = rms(runs[(ne_ref, h32)][0], xy32)
    spatial = {"elements": f"{ne_ref} -> {ne32}", "step_s": h32, "change_m": change, "converged": change < CONVERGED}
    axial = []
    for factor in AXIAL_CHECK:
        xy, _, _ = exudyn_run(ne_ref, h32, axial_factor=factor)
        axial.append(
            {
                "EA_over_EI_L2": f"{exudyn_arm.AXIAL_FACTOR:g} -> {factor:g}",
                "elements": ne_ref,
                "step_s": h32,
                "change_m": rms(runs[(ne_ref, h32)][0], xy),
            }
        )
    model = exudyn_arm.build(ne_ref)
    sag = exudyn_arm.static_equilibrium(model)
    return {
        "table": table,
        "refine_elements": by_elements,
        "refine_step": by_step,
        "refine_mesh_of_reference": spatial,
        "axial_stiffness": axial,
        "reference": {
            "elements": ne_ref,
            "step_s": REFERENCE[1],
            "coordinates": model.coordinates,
            "algebraic": model.constraints,
        },
        "sag_m": sag.tolist(),
        "_runs": runs,
    }


def library_table() -> dict[str, Any]:
    """The library's convergence: each tolerance of :data:`RTOLS` against :data:`REFERENCE_RTOL`."""
    library_run(1e-3)  # warm-up: the compiled functions
    _, ref, ref_stats = library_free_response(REFERENCE_RTOL)
    rows = []
    for rtol in RTOLS:
        try:
            _, xy, st = library_free_response(rtol)
        except mm.SimulationError as e:  # a tolerance too loose for the step control: shown, never picked
            rows.append({"rtol": rtol, "evaluations": 0, "cpu_s": math.nan, "rms_m": math.inf, "failed": str(e)[:60]})
            continue
        rows.append({"rtol": rtol, "evaluations": int(st["evaluations"]), "cpu_s": st["cpu_s"], "rms_m": rms(xy, ref)})
    plant, x0 = library_problem()
    sag = np.asarray(plant.frame_placement(x0[: plant.nq], FRAME).translation[:2])
    return {
        "table": rows,
        "reference": {
            "rtol": REFERENCE_RTOL,
            "evaluations": int(ref_stats["evaluations"]),
            "cpu_s": ref_stats["cpu_s"],
        },
        "sag_m": sag.tolist(),
        "_reference_path": ref,
    }


def equal_accuracy(lib: dict[str, Any], exu: dict[str, Any], repeats: int) -> list[dict[str, Any]]:
    """At each level of :data:`LEVELS`: each side's pick, timed, the ratio and the library's floor."""
    rows = []
    for level in LEVELS:
        row: dict[str, Any] = {"level_m": level}
        within = [r for r in lib["table"] if r["rms_m"] <= level]
        exu_within = [r for r in exu["table"] if r["rms_m"] <= level and not r["reference"]]
        if not within or not exu_within:
            row["note"] = "not reached by " + ("the library" if not within else "Exudyn (but its reference)")
            rows.append(row)
            continue
        pick = max(within, key=lambda r: r["rtol"])
        epick = min(exu_within, key=lambda r: r["cpu_s"])
        rtol, ne, h = pick["rtol"], epick["elements"], epick["step_s"]
        results: list[mm.SimulationResult] = []

        def lib_once(rtol: float = rtol, keep: list[mm.SimulationResult] = results) -> tuple[float, float]:
            res, cpu, wall = library_run(rtol)
            keep.append(res)
            return cpu, wall

        def exu_once(ne: int = ne, h: float = h) -> tuple[float, float]:
            _, cpu, wall = exudyn_run(ne, h)
            return cpu, wall

        lib_t = _median_timing(lib_once, repeats)
        res = results[-1]
        integration = statistics.median(float(r.metadata["wall_s"]) for r in results[1:])  # type: ignore[arg-type]  # metadata: objects
        states = np.hstack([res.q, res.v])
        costs = rhs_costs(states)
        exu_t = _median_timing(exu_once, repeats)
        evaluations = int(res.metadata["integrator"]["rhs_evaluations"])  # type: ignore[index]  # metadata: objects
        floor_s = evaluations * costs["plant_calc_us"] * 1e-6
        row |= {
            "library": {
                "rtol": rtol,
                "rms_m": pick["rms_m"],
                "evaluations": evaluations,
                **lib_t,
                "integration_wall_s": integration,
                **costs,
                "floor_s": floor_s,
                "run_over_floor": lib_t["cpu_s"] / floor_s,
                "integration_over_floor": integration / floor_s,
            },
            "exudyn": {"elements": ne, "step_s": h, "rms_m": epick["rms_m"], **exu_t},
            "exudyn_over_library_cpu": exu_t["cpu_s"] / lib_t["cpu_s"],
            "exudyn_over_library_wall": exu_t["wall_s"] / lib_t["wall_s"],
            "exudyn_over_library_integration_wall": exu_t["wall_s"] / integration,
        }
        rows.append(row)
    return rows


def model_difference(lib: dict[str, Any], exu: dict[str, Any]) -> dict[str, float]:
    """The library's reference against Exudyn's: RMS [m], relative to the payload's motion (its
    largest excursion from the start and its RMS about the mean path), and the sags' distance."""
    a, b = lib["_reference_path"], exu["_runs"][REFERENCE][0]
    diff = rms(a, b)
    excursion = float(np.max(np.linalg.norm(a - a[0], axis=1)))
    spread = float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1))))
    return {
        "rms_m": diff,
        "max_m": float(np.max(np.linalg.norm(a - b, axis=1))),
        "largest_excursion_m": excursion,
        "rms_about_mean_m": spread,
        "relative_to_excursion": diff / excursion,
        "relative_to_rms_motion": diff / spread,
        "sag_distance_m": float(np.linalg.norm(np.subtract(lib["sag_m"], exu["sag_m"]))),
    }


def measure(repeats: int = REPEATS) -> dict[str, Any]:
    """Everything, in one run."""
    import exudyn

    lib = library_table()
    exu = exudyn_table()
    out = {
        "case": "free-response (joints locked at 0.3, 0.9, 0.2, 0.3 rad; undamped; released from the sag, 2 s)",
        "exudyn_version": exudyn.__version__,
        "library": {k: v for k, v in lib.items() if not k.startswith("_")},
        "exudyn": {k: v for k, v in exu.items() if not k.startswith("_")},
        "model_difference": model_difference(lib, exu),
        "equal_accuracy": equal_accuracy(lib, exu, repeats),
    }
    return out


# ----------------------------------------------------------------------------- report
def _e(x: float) -> str:
    return f"{x:.2e}" if math.isfinite(x) else "-"


def report(out: dict[str, Any]) -> str:
    lines = [f"free response, {out['case']}; Exudyn {out['exudyn_version']}", ""]
    lib = out["library"]
    lines += [
        f"library ({METHOD}, atol = {ATOL_PER_RTOL:g} rtol): RMS vs rtol {REFERENCE_RTOL:g} "
        f"({lib['reference']['evaluations']} evaluations)",
        "  rtol      evaluations  CPU [s]  RMS [m]",
    ]
    for r in lib["table"]:
        if "failed" in r:
            lines.append(f"  {r['rtol']:<8g}  failed: {r['failed']}")
            continue
        lines.append(f"  {r['rtol']:<8g}  {r['evaluations']:>11}  {r['cpu_s']:7.3f}  {_e(r['rms_m'])}")
    exu = out["exudyn"]
    ne_ref, h_ref = exu["reference"]["elements"], exu["reference"]["step_s"]
    lines += [
        "",
        f"Exudyn (generalized-alpha, fixed step): RMS [m] vs {ne_ref} elements at {h_ref:g} s "
        f"({exu['reference']['coordinates']} ODE2 + {exu['reference']['algebraic']} algebraic coordinates); "
        "CPU [s] of one run",
    ]
    lines.append("  elements  " + "  ".join(f"{h:>17g}" for h in STEPS))
    for ne in ELEMENTS:
        cells = []
        for h in STEPS:
            r = next(x for x in exu["table"] if x["elements"] == ne and x["step_s"] == h)
            cells.append(f"{'(ref)' if r['reference'] else _e(r['rms_m']):>9} {r['cpu_s']:6.2f} s")
        lines.append(f"  {ne:>8}  " + "  ".join(cells))
    lines.append(f"  refinements (converged below {CONVERGED:g} m):")
    for r in [*exu["refine_elements"], exu["refine_mesh_of_reference"]]:
        mark = " (converged)" if r["converged"] else ""
        lines.append(f"    elements {r['elements']:<9} at {r['step_s']:g} s: {_e(r['change_m'])} m{mark}")
    for r in exu["refine_step"]:
        mark = " (converged)" if r["converged"] else ""
        lines.append(f"    step {r['step_s']:<17} at {r['elements']} elements: {_e(r['change_m'])} m{mark}")
    for r in exu["axial_stiffness"]:
        lines.append(
            f"    EA/(EI/L^2) {r['EA_over_EI_L2']:<10} at {r['elements']} elements, {r['step_s']:g} s: "
            f"{_e(r['change_m'])} m"
        )
    d = out["model_difference"]
    lines += [
        "",
        f"model difference (library rtol {REFERENCE_RTOL:g} vs Exudyn {ne_ref} elements, {h_ref:g} s): "
        f"RMS {_e(d['rms_m'])} m, max {_e(d['max_m'])} m = {100 * d['relative_to_excursion']:.3f} % of the "
        f"payload's largest excursion ({d['largest_excursion_m']:.3f} m), {100 * d['relative_to_rms_motion']:.3f} "
        f"% of its RMS motion ({d['rms_about_mean_m']:.3f} m); sags {_e(d['sag_distance_m'])} m apart",
    ]
    lines += ["", "equal accuracy (median of the repeats after a warm-up; CPU = time.process_time):"]
    for r in out["equal_accuracy"]:
        if "note" in r:
            lines.append(f"  {r['level_m']:g} m: {r['note']}")
            continue
        a, b = r["library"], r["exudyn"]
        lines += [
            f"  within {r['level_m']:g} m RMS:",
            f"    library rtol {a['rtol']:g}: RMS {_e(a['rms_m'])} m, CPU {a['cpu_s']:.4f} s, wall {a['wall_s']:.4f} s "
            f"({a['evaluations']} evaluations)",
            f"    Exudyn {b['elements']} elements, step {b['step_s']:g} s: RMS {_e(b['rms_m'])} m, CPU "
            f"{b['cpu_s']:.4f} s, wall {b['wall_s']:.4f} s",
            f"    Exudyn / library: CPU {r['exudyn_over_library_cpu']:.1f}x, wall {r['exudyn_over_library_wall']:.1f}x "
            "(target >= 5x)",
            f"    floor: {a['evaluations']} x rhs_us {a['plant_calc_us']:.2f} us (Plant.calc; the composed call "
            f"{a['system_call_us']:.2f} us) = {a['floor_s']:.4f} s; run / floor = {a['run_over_floor']:.2f} "
            f"(target <= 1.3); the integration alone (metadata wall_s) {a['integration_wall_s']:.4f} s = "
            f"{a['integration_over_floor']:.2f} x floor (Exudyn / it: "
            f"{r['exudyn_over_library_integration_wall']:.1f}x)",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print the measurements as JSON")
    p.add_argument("--repeats", type=int, default=REPEATS, help="timed runs per side and level (after a warm-up)")
    a = p.parse_args(argv)
    if importlib.util.find_spec("exudyn") is None:
        print("free_response: exudyn is not installed (pip install exudyn, or the bench extra): skipped")
        return 0
    out = measure(a.repeats)
    print(json.dumps(out, indent=1, default=float) if a.json else report(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
