"""Which method for which problem (issue 24): each problem integrated with DOP853, RK45 and the
compiled Radau at one tolerance, the evaluations, the CPU time and the error against a tight
reference (DOP853, rtol 1e-11), and what ``method="auto"`` chose, from one run:

    python benchmarks/open_methods.py [--json]

The problems: the free response of the locked paper arm (the ``free-response`` case), the spin-up
(the ``spinup`` case), a stiff joint PD on the paper arm (kp = 1e5 N m/rad) and the paper's closed
loop (fig3a's motion, 2 s). Errors are the largest |difference| of the recorded coordinates [rad, m]
at the output times.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import json
import time

import numpy as np

import micromacro as mm
from micromacro.studies import open_scenarios
from micromacro.studies.scenarios import Scenario, models_dir

METHODS = ("DOP853", "RK45", "Radau")
RTOL, ATOL = 1e-8, (1e-10, 1e-8)


def _scenario_problem(case: str) -> tuple[object, object, dict[str, object]]:
    sc = Scenario.load(case)
    plant = sc.plant_robot(sc.nominal_robot())
    ctrl = open_scenarios.controller(sc, plant)
    x0 = open_scenarios.start_state(sc, plant, ctrl)
    run = sc.section("run")
    return plant, ctrl, {"t_final": float(run["t_final"]), "x0": x0, "output_dt": float(run.get("output_dt", 0.01))}


def problems() -> dict[str, tuple[object, object, dict[str, object]]]:
    out = {"free-response": _scenario_problem("free-response"), "spinup": _scenario_problem("spinup")}
    arm = mm.load_robot(str(models_dir() / "micro_macro_4link.urdf"), gravity=False)
    stiff = mm.JointPD(arm, kp=1e5, kd=2e3, setpoint=[0.3, 0.9, 0.2, 0.3])
    out["stiff joint PD"] = (arm, stiff, {"t_final": 1.0, "output_dt": 0.01})
    plant, _, ctrl = Scenario.load("fig3a").build()
    out["paper closed loop (fig3a)"] = (plant, ctrl, {"t_final": 2.0, "output_dt": 0.01})
    return out


def measure() -> dict[str, object]:
    table: dict[str, object] = {}
    for name, (plant, ctrl, opts) in problems().items():
        ref = mm.simulate(plant, ctrl, method="DOP853" if name.startswith(("free", "spin")) else "Radau",
                          rtol=1e-11, atol=(1e-13, 1e-11), max_evaluations=2_000_000, **opts)  # fmt: skip
        auto = mm.simulate(plant, ctrl, method="auto", rtol=RTOL, atol=ATOL, **opts)
        rows: dict[str, object] = {"auto": auto.metadata["integrator"]["method"],  # type: ignore[index]
                                   "spectral_radius_1_per_s": auto.metadata["integrator"].get(  # type: ignore[union-attr]
                                       "spectral_radius_1_per_s")}  # fmt: skip
        for method in METHODS:
            start = time.process_time()
            try:
                r = mm.simulate(plant, ctrl, method=method, rtol=RTOL, atol=ATOL, max_evaluations=400_000, **opts)
            except mm.MicromacroError as e:
                rows[method] = {"error": str(e)[:120]}
                continue
            cpu = time.process_time() - start
            rows[method] = {
                "evaluations": r.metadata["integrator"]["rhs_evaluations"],  # type: ignore[index]
                "cpu_s": cpu,
                "max_error": float(np.abs(r.q - ref.q).max()),
            }
        table[name] = rows
    return table


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    table = measure()
    if args.json:
        print(json.dumps(table, indent=2))
        return
    print(f"rtol {RTOL:g}, atol {ATOL}; evaluations / CPU [s] / largest error against rtol 1e-11")
    print(f"{'problem':28s} {'rho [1/s]':>10s} {'auto':>7s} " + " ".join(f"{m:>30s}" for m in METHODS))
    for name, rows in table.items():
        cells = []
        for m in METHODS:
            c = rows[m]  # type: ignore[index]
            cells.append(f"{'failed':>30s}" if "error" in c else
                         f"{c['evaluations']:>9d} {c['cpu_s']:>8.2f} {c['max_error']:>10.1e}")  # fmt: skip
        rho = rows["spectral_radius_1_per_s"]  # type: ignore[index]
        print(f"{name:28s} {rho:>10.3g} {rows['auto']:>7s} " + " ".join(cells))  # type: ignore[index]


if __name__ == "__main__":
    main()
