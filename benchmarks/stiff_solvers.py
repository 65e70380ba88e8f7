"""Stiff integrators side by side (issue 18, item 2): scipy's Radau, BDF and LSODA, SUNDIALS CVODE
through scikit-sundae (BDF of maximum order 5 and 2, with the loop's forward-difference Jacobian or
CVODE's own difference-quotient one) and the compiled Radau when it is importable; then BDF, LSODA,
CVODE with STALD and the compiled Radau (``simulate``'s default) with the loop's closed-form
structured Jacobian (``ClosedLoop.structured_jacobian``, no evaluations).

    python benchmarks/stiff_solvers.py [--quick] [--json]

Two cases, each integrated from its rest state at t = 0 at the library's tolerances (rtol 1e-6,
atol 1e-9 on positions, 1e-7 on rates, first step 1e-4 s, as ``simulate``):

CVODE's stability limit detection (STALD: the BDF order cut back when a step nears the edge of
its stability region) is not among scikit-sundae's options: those rows call SUNDIALS's C interface
in the libraries the scikit-sundae wheel bundles through ctypes (benchmarks/cvode_ctypes.py).

(a) ``fig6a``: fig6a's compensated run (G2, benchmarks/fixtures.py) over its default span (motion
    time + 10 s);
(b) ``converged``: the converged plant (:meth:`~micromacro.model.robot.FlexibleRobot.converged`)
    under fig6a's G = 0 controller over 10 s (benchmarks/converged.py ``procedure``).

Per option (the options' runs interleaved, three repeats without ``--quick``): wall time [s] of the
integration (the fastest repeat: the least disturbed by the machine's load) and the process's CPU
time over it (the fastest repeat; on a shared machine it leaves out the time others held the core);
right-hand-side calls of the integrator and Jacobian calls (counted by a wrapper around the loop);
all loop evaluations (with the Jacobians' columns); steps; the end-effector path's largest
distance [m] at the 0.01 s output times to a tight reference (scipy Radau, rtol 1e-10, atol
(1e-12, 1e-9)); the path error |delta| [m] at the last sample and its difference to scipy Radau's
at the library's tolerances; the largest rate at the end [rad/s, m/s]; and ``overhead_ratio`` =
wall / (evaluations x rhs_us) (``overhead_ratio_cpu`` with the CPU time), rhs_us measured right
after each run in the same process on ~40 of the run's own states (the median, as in
benchmarks/rhs_cost.py; the fastest of the repeats' medians).

``rest_phase``: the G1 loop over the motion and 120 s, the largest rate in 10 s windows (BDF's
orders 3-5 are not stable near the imaginary axis: src/micromacro/simulation/loop.py's docstring).

``compensation``: the procedure's rest errors with each integrator. ``compensate`` takes only
scipy's methods, so its two stages are replayed here with each option: the G = 0 loop integrated
to motion time + ``DEFAULT_SETTLE`` s, delta_st the path error there (after the rates fell below
``DEFAULT_REST_VELOCITY``), G1 from it by ``gravity_term`` (18), the G1 loop to rest, delta_ss;
each against scipy Radau's and against the direct static solve (``closed_loop_equilibrium``).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import json
import sys
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
import scipy.integrate
from fixtures import compensation_terms, interleaved_medians, machine
from rhs_cost import rhs_call

from micromacro.control.controller import ConstraintController
from micromacro.exceptions import MicromacroError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.simulation.equilibrium import closed_loop_equilibrium
from micromacro.simulation.integrate import initial_state
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.compensation import DEFAULT_MAX_SETTLE, DEFAULT_REST_VELOCITY, DEFAULT_SETTLE, gravity_term
from micromacro.studies.scenarios import Scenario

try:
    from sksundae.cvode import CVODE

    SUNDAE_ERROR: str | None = None
except ImportError as _e:  # scikit-sundae is in the optional 'bench' extra
    CVODE = None
    SUNDAE_ERROR = f"scikit-sundae not installed ({_e}): pip install -e .[bench]"
try:
    from micromacro.simulation.radau import CompiledRadau  # type: ignore[import-not-found]
except ImportError:  # not merged yet
    CompiledRadau = None

Array = np.ndarray
RTOL = 1e-6  # simulate's defaults
ATOL = (1e-9, 1e-7)  # [rad, m], [rad/s, m/s]
FIRST_STEP = 1e-4  # [s] as simulate
REFERENCE = {"option": "scipy Radau", "rtol": 1e-10, "atol": (1e-12, 1e-9)}
OUTPUT_DT = 0.01  # [s]
CONVERGED_SPAN = 10.0  # [s]
BASELINE = "scipy Radau"


@dataclass
class Option:
    """One integrator setting: ``kind`` scipy (an OdeSolver class) or cvode."""

    name: str
    kind: str
    solver: type | None = None
    max_order: int = 5
    own_jacobian: bool = False  # CVODE's difference quotients instead of loop.jacobian
    tolerance_scale: float = 1.0  # rtol and atol times this (1: simulate's)
    stability_limit_detection: bool = False  # CVODE's STALD (through benchmarks/cvode_ctypes.py)
    structured: bool = False  # loop.structured_jacobian (simulate's default) instead of loop.jacobian


def options() -> list[Option]:
    out = [
        Option("scipy Radau", "scipy", scipy.integrate.Radau),
        Option("scipy BDF", "scipy", scipy.integrate.BDF),
        Option("scipy LSODA", "scipy", scipy.integrate.LSODA),
    ]
    if CompiledRadau is not None:
        out.append(Option("CompiledRadau", "scipy", CompiledRadau))
    for order in (5, 2):
        out.append(Option(f"CVODE BDF{order}, loop.jacobian", "cvode", max_order=order))
        out.append(Option(f"CVODE BDF{order}, own DQ Jacobian", "cvode", max_order=order, own_jacobian=True))
    # stability limit detection: scikit-sundae does not expose it; SUNDIALS's own call through ctypes
    out.append(Option("CVODE BDF5 + STALD, loop.jacobian", "cvode", stability_limit_detection=True))
    out.append(
        Option("CVODE BDF5 + STALD, own DQ Jacobian", "cvode", own_jacobian=True, stability_limit_detection=True)
    )
    # at tolerances ten times tighter: the same results as scipy Radau's at a lower cost?
    out.append(
        Option(
            "CVODE BDF5 + STALD, loop.jacobian, tol / 10", "cvode", stability_limit_detection=True, tolerance_scale=0.1
        )
    )
    # with the closed-form structured Jacobian (no evaluations): simulate's default beside the others
    out += [
        Option("scipy BDF, structured", "scipy", scipy.integrate.BDF, structured=True),
        Option("scipy LSODA, structured", "scipy", scipy.integrate.LSODA, structured=True),
        Option("CVODE BDF5 + STALD, structured", "cvode", stability_limit_detection=True, structured=True),
        Option(
            "CVODE BDF5 + STALD, structured, tol / 10",
            "cvode",
            stability_limit_detection=True,
            tolerance_scale=0.1,
            structured=True,
        ),
    ]
    if CompiledRadau is not None:
        out.append(Option("CompiledRadau, structured (the default)", "scipy", CompiledRadau, structured=True))
    return out


@dataclass
class Case:
    name: str
    plant: FlexibleRobot
    controller: ConstraintController
    x0: Array
    t_final: float  # [s]
    description: str


@dataclass
class Run:
    """One integration's samples y (N, 2 n) at ``t`` and its counts."""

    t: Array
    y: Array
    wall_s: float
    cpu_s: float  # the process's CPU time [s] over the run (time.process_time: not the time others had the core)
    rhs_calls: int  # the integrator's own right-hand-side calls (with CVODE's DQ Jacobian columns)
    jacobians: int
    steps: int
    evaluations: int  # every loop evaluation (with loop.jacobian's columns)
    loop: ClosedLoop
    notes: dict[str, object] = field(default_factory=dict)


class Counted:
    """The loop's right-hand side and Jacobian with call counters."""

    def __init__(self, loop: ClosedLoop, structured: bool = False) -> None:
        self.loop, self.rhs_calls, self.jacobians = loop, 0, 0
        self._jacobian = loop.structured_jacobian if structured else loop.jacobian

    def rhs(self, t: float, x: Array) -> Array:
        self.rhs_calls += 1
        return self.loop(t, x)

    def jac(self, t: float, x: Array) -> Array:
        self.jacobians += 1
        return self._jacobian(t, x)


def _atol(n: int, atol: tuple[float, float]) -> Array:
    return np.concatenate([np.full(n, atol[0]), np.full(n, atol[1])])


def run_scipy(
    solver_cls: type, loop: ClosedLoop, x0: Array, t_eval: Array, rtol: float, atol: Array, structured: bool = False
) -> Run:
    """An OdeSolver (scipy's, or one with its interface) stepped to t_eval[-1], dense output at t_eval."""
    c = Counted(loop, structured)
    e0 = loop.evaluations
    y = np.empty((t_eval.size, x0.size))
    y[0] = x0
    wall, cpu = time.perf_counter(), time.process_time()
    solver = solver_cls(
        c.rhs, float(t_eval[0]), x0, float(t_eval[-1]), rtol=rtol, atol=atol, jac=c.jac, first_step=FIRST_STEP
    )
    i, steps = 1, 0
    while solver.status == "running":
        message = solver.step()
        if solver.status == "failed":
            raise MicromacroError(f"{solver_cls.__name__} failed at t = {solver.t:g} s: {message}")
        steps += 1
        if i < t_eval.size and t_eval[i] <= solver.t:
            dense = solver.dense_output()
            while i < t_eval.size and t_eval[i] <= solver.t:
                y[i] = dense(t_eval[i])
                i += 1
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    y[i:] = solver.y  # rounding at the end
    return Run(t_eval, y, wall, cpu, c.rhs_calls, c.jacobians, steps, loop.evaluations - e0, loop)


def run_cvode_stald(
    loop: ClosedLoop, x0: Array, t_eval: Array, rtol: float, atol: Array, own_jacobian: bool, structured: bool = False
) -> Run:
    """CVODE BDF (maximum order 5) with stability limit detection through SUNDIALS's C interface
    (benchmarks/cvode_ctypes.py): its steps, Jacobians and order reductions from CVODE's counters."""
    if CVODE is None:
        raise ImportError(SUNDAE_ERROR)
    import cvode_ctypes

    c = Counted(loop, structured)
    e0 = loop.evaluations
    wall, cpu = time.perf_counter(), time.process_time()
    y, counts = cvode_ctypes.solve(
        c.rhs,
        None if own_jacobian else c.jac,
        t_eval,
        x0,
        rtol=rtol,
        atol=atol,
        max_order=5,
        stability_limit_detection=True,
        first_step=FIRST_STEP,
    )
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    jacobians = counts["jacobians"] if own_jacobian else c.jacobians
    run = Run(t_eval, y, wall, cpu, c.rhs_calls, jacobians, counts["steps"], loop.evaluations - e0, loop)
    run.notes = {"cvode_counters": counts}
    return run


def run_cvode(
    loop: ClosedLoop, x0: Array, t_eval: Array, rtol: float, atol: Array, max_order: int, own_jacobian: bool
) -> Run:
    """CVODE (BDF, Newton, dense direct solver) to t_eval; its steps from a second, untimed pass
    stepping one internal step at a time (the same steps: the output times do not change them,
    checked by the passes' equal right-hand-side counts)."""
    if CVODE is None:
        raise ImportError(SUNDAE_ERROR)
    c = Counted(loop)

    def rhsfn(t: float, x: Array, xp: Array) -> None:
        xp[:] = c.rhs(t, x)

    def jacfn(t: float, x: Array, xp: Array, jj: Array) -> None:
        jj[:, :] = c.jac(t, x)

    settings = {
        "rtol": rtol,
        "atol": atol,
        "max_order": max_order,
        "linsolver": "dense",
        "first_step": FIRST_STEP,
        "max_num_steps": 10**7,
        "jacfn": None if own_jacobian else jacfn,
    }
    e0 = loop.evaluations
    wall, cpu = time.perf_counter(), time.process_time()
    sol = CVODE(rhsfn, **settings).solve(t_eval, x0)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if not sol.success:
        raise MicromacroError(f"CVODE failed at t = {sol.t[-1]:g} s: {sol.message}")
    run = Run(t_eval, np.asarray(sol.y), wall, cpu, c.rhs_calls, int(sol.njev), 0, loop.evaluations - e0, loop)
    # the step count: the same integration one internal step at a time
    counter = Counted(loop)
    stepper = CVODE(lambda t, x, xp: xp.__setitem__(slice(None), counter.rhs(t, x)), **settings)
    stepper.init_step(float(t_eval[0]), x0)
    t, steps = float(t_eval[0]), 0
    while t < t_eval[-1]:
        r = stepper.step(float(t_eval[-1]), method="onestep", tstop=float(t_eval[-1]))  # as solve's stop time
        if not r.success:
            break
        t, steps = float(r.t), steps + 1
    run.steps = steps
    run.notes = {"cvode_nfev": int(sol.nfev), "steps_pass_same_rhs_count": counter.rhs_calls == c.rhs_calls}
    return run


def integrate(
    option: Option,
    case: Case,
    rtol: float = RTOL,
    atol: tuple[float, float] = ATOL,
    *,
    span: float | None = None,
) -> Run:
    """One run of ``case`` with ``option`` on a fresh loop, from t = 0 to ``span`` [s] (default the case's)."""
    loop = ClosedLoop(case.plant, case.controller, case.controller.path)
    t_final = case.t_final if span is None else span
    t_eval = np.linspace(0.0, t_final, round(t_final / OUTPUT_DT) + 1)
    rtol, at = rtol * option.tolerance_scale, _atol(case.plant.nq, atol) * option.tolerance_scale
    if option.kind == "cvode" and option.stability_limit_detection:
        return run_cvode_stald(loop, case.x0, t_eval, rtol, at, option.own_jacobian, option.structured)
    if option.kind == "cvode":
        return run_cvode(loop, case.x0, t_eval, rtol, at, option.max_order, option.own_jacobian)
    return run_scipy(cast(type, option.solver), loop, case.x0, t_eval, rtol, at, option.structured)


def end_effector(plant: FlexibleRobot, y: Array) -> Array:
    """The plant's end-effector positions [m] (N, 3) of the samples y (N, 2 n)."""
    return np.array([plant.end_effector_position(x[: plant.nq]) for x in y])


def rest_delta(run: Run) -> Array:
    """The path error delta [m] (p,) at the last sample."""
    run.loop.evaluate(float(run.t[-1]), run.y[-1], diagnose=False)
    return np.array(run.loop.delta)


def rhs_us(run: Run, rounds: int) -> float:
    """Median wall time [us] of one loop evaluation on ~40 of the run's own states."""
    k = max(1, run.t.size // 40)
    states = [(float(t), np.array(x)) for t, x in zip(run.t[::k], run.y[::k], strict=True)]
    return interleaved_medians({"rhs": rhs_call(run.loop, states)}, len(states), rounds)["rhs"]


def cases(quick: bool) -> list[Case]:
    plant, _, controller = Scenario.load("fig6a").build()
    g2 = controller.with_G(compensation_terms(plant, controller))  # benchmarks/fixtures.py fig6a()'s
    g0 = controller.with_G(np.zeros(controller.p))
    conv = plant.converged()
    motion = controller.path.motion_time
    return [
        Case(
            "fig6a",
            plant,
            g2,
            initial_state(plant, g2),
            2.0 if quick else motion + 10.0,
            "fig6a compensated (G2), the paper's model",
        ),
        Case(
            "converged",
            conv,
            g0,
            initial_state(conv, g0),
            2.0 if quick else CONVERGED_SPAN,
            "converged plant (2 clamped-mass modes per link), fig6a's G = 0 controller",
        ),
    ]


def compare_case(case: Case, opts: list[Option], rounds: int, repeats: int = 1) -> dict[str, object]:
    """Every option on ``case``, the options' runs interleaved ``repeats`` times (wall: the fastest
    repeat; rhs_us: the fastest of the medians measured right after each repeat), their results
    against the reference's and scipy Radau's."""
    ref_opt = Option("reference", "scipy", scipy.integrate.Radau)
    ref = integrate(ref_opt, case, REFERENCE["rtol"], REFERENCE["atol"])  # type: ignore[arg-type]
    ee_ref = end_effector(case.plant, ref.y)
    delta_ref = rest_delta(ref)
    runs: dict[str, Run] = {}
    errors: dict[str, str] = {}
    walls: dict[str, list[float]] = {o.name: [] for o in opts}
    cpus: dict[str, list[float]] = {o.name: [] for o in opts}
    costs: dict[str, list[float]] = {o.name: [] for o in opts}
    for _ in range(repeats):
        for opt in opts:
            if opt.name in errors:
                continue
            try:
                run = integrate(opt, case)
            except (ImportError, MicromacroError, RuntimeError) as e:
                errors[opt.name] = str(e)[:300]
                continue
            runs.setdefault(opt.name, run)
            walls[opt.name].append(run.wall_s)
            cpus[opt.name].append(run.cpu_s)
            costs[opt.name].append(rhs_us(run, rounds))
    rows: dict[str, dict[str, object]] = {}
    base_delta: Array | None = None
    n = case.plant.nq
    for opt in opts:
        if opt.name in errors:
            rows[opt.name] = {"error": errors[opt.name]}
            continue
        run = runs[opt.name]
        wall, cpu, us = min(walls[opt.name]), min(cpus[opt.name]), min(costs[opt.name])
        delta = rest_delta(run)
        if opt.name == BASELINE:
            base_delta = delta
        rows[opt.name] = {
            "wall_s": wall,
            "wall_s_repeats": walls[opt.name],
            "cpu_s": cpu,
            "cpu_s_repeats": cpus[opt.name],
            "rhs_calls": run.rhs_calls,
            "jacobians": run.jacobians,
            "steps": run.steps,
            "evaluations": run.evaluations,
            "ee_error_m": float(np.linalg.norm(end_effector(case.plant, run.y) - ee_ref, axis=1).max()),
            "rest_delta_m": float(np.linalg.norm(delta)),
            "rest_delta_vs_reference_m": float(np.linalg.norm(delta - delta_ref)),
            "rest_delta_vs_scipy_radau_m": None if base_delta is None else float(np.linalg.norm(delta - base_delta)),
            "final_max_rate": float(np.abs(run.y[-1, n : 2 * n]).max()),
            "rhs_us": us,
            "overhead_ratio": wall / (run.evaluations * us * 1e-6),
            "overhead_ratio_cpu": cpu / (run.evaluations * us * 1e-6),
            **run.notes,
        }
    return {
        "description": case.description,
        "coordinates": case.plant.nq,
        "span_s": case.t_final,
        "reference": {
            "option": REFERENCE["option"],
            "rtol": REFERENCE["rtol"],
            "atol": list(REFERENCE["atol"]),  # type: ignore[call-overload]
            "evaluations": ref.evaluations,
            "rest_delta_m": float(np.linalg.norm(delta_ref)),
            "final_max_rate": float(np.abs(ref.y[-1, case.plant.nq : 2 * case.plant.nq]).max()),
        },
        "options": rows,
    }


def _to_rest(
    option: Option, plant: FlexibleRobot, controller: ConstraintController
) -> tuple[Array, Array, float, float]:
    """(q, delta, largest rate, settle [s]) at the end of a run from rest with ``option``, to rest as
    ``run_to_rest`` does: the motion and ``settle`` s, settle doubled from DEFAULT_SETTLE up to
    DEFAULT_MAX_SETTLE while a rate is above DEFAULT_REST_VELOCITY (the last run's state when never)."""
    case = Case("rest", plant, controller, initial_state(plant, controller), 0.0, "")
    n, settle = plant.nq, DEFAULT_SETTLE
    while True:
        run = integrate(option, case, span=controller.path.motion_time + settle)
        rate = float(np.abs(run.y[-1, n : 2 * n]).max())
        if rate < DEFAULT_REST_VELOCITY or settle * 2 > DEFAULT_MAX_SETTLE:
            return run.y[:, :n], rest_delta(run), rate, settle
        settle *= 2


def compensation(opts: list[Option]) -> dict[str, object]:
    """delta_st and delta_ss of the procedure's two stages with each option (see the module's docstring)."""
    plant, _, controller = Scenario.load("fig6a").build()
    base = controller.with_G(np.zeros(controller.p))
    q_eq, st_eq = closed_loop_equilibrium(plant, base)
    g1_eq = base.effective_inertia(q_eq) @ (base.gains.kp * st_eq)
    _, ss_eq = closed_loop_equilibrium(plant, base.with_G(g1_eq), q_guess=q_eq)
    rows: dict[str, dict[str, object]] = {}
    radau: tuple[Array, Array] | None = None
    for opt in opts:
        try:
            q, delta_st, rate_st, settle_st = _to_rest(opt, plant, base)
            rest = cast(SimulationResult, types.SimpleNamespace(q=q))  # gravity_term reads rest.q[-1] only
            g1 = gravity_term(base, rest, delta_st, plant)  # (18)
            _, delta_ss, rate_ss, settle_ss = _to_rest(opt, plant, base.with_G(g1))
        except (ImportError, MicromacroError, RuntimeError) as e:
            rows[opt.name] = {"error": str(e)[:300]}
            continue
        if opt.name == BASELINE:
            radau = (delta_st, delta_ss)
        rows[opt.name] = {
            "delta_st_m": delta_st.tolist(),
            "delta_ss_m": delta_ss.tolist(),
            "at_rest": bool(max(rate_st, rate_ss) < DEFAULT_REST_VELOCITY),
            "final_max_rate": [rate_st, rate_ss],
            "settle_s": [settle_st, settle_ss],
            "delta_st_vs_scipy_radau_m": None if radau is None else float(np.linalg.norm(delta_st - radau[0])),
            "delta_ss_vs_scipy_radau_m": None if radau is None else float(np.linalg.norm(delta_ss - radau[1])),
            "delta_st_vs_static_solve_m": float(np.linalg.norm(delta_st - st_eq)),
            "delta_ss_vs_static_solve_m": float(np.linalg.norm(delta_ss - ss_eq)),
        }
    for row in rows.values():
        if "error" not in row:
            for k in ("st", "ss"):
                d = row[f"delta_{k}_vs_scipy_radau_m"]
                row[f"delta_{k}_agrees_1e-9"] = None if d is None else bool(d <= 1e-9)  # type: ignore[operator]
    return {
        "motion_s": controller.path.motion_time,
        "static_solve": {"delta_st_m": st_eq.tolist(), "delta_ss_m": ss_eq.tolist()},
        "options": rows,
    }


REST_WINDOWS = tuple(range(5, 125, 20))  # [s] starts of the 10 s windows of rest_phase


def rest_phase(opts: list[Option]) -> dict[str, object]:
    """The G1 loop (G1 of the direct static solve, eq. 18) from rest over the motion and 120 s:
    the largest coordinate rate [rad/s, m/s] in 10 s windows after the motion (BDF's orders 3-5
    are not stable near the imaginary axis: does the integrated arm come to rest?)."""
    plant, _, controller = Scenario.load("fig6a").build()
    base = controller.with_G(np.zeros(controller.p))
    q_eq, st_eq = closed_loop_equilibrium(plant, base)
    ctrl = base.with_G(base.effective_inertia(q_eq) @ (base.gains.kp * st_eq))
    span = controller.path.motion_time + DEFAULT_MAX_SETTLE
    case = Case("G1", plant, ctrl, initial_state(plant, ctrl), span, "")
    n = plant.nq
    rows: dict[str, object] = {}
    for opt in opts:
        try:
            run = integrate(opt, case)
        except (ImportError, MicromacroError, RuntimeError) as e:
            rows[opt.name] = {"error": str(e)[:300]}
            continue
        rate = np.abs(run.y[:, n : 2 * n]).max(axis=1)
        rows[opt.name] = {
            "window_max_rate": [float(rate[(run.t >= a) & (run.t < a + 10)].max()) for a in REST_WINDOWS],
            "evaluations": run.evaluations,
            "steps": run.steps,
            **({"cvode_counters": run.notes["cvode_counters"]} if "cvode_counters" in run.notes else {}),
        }
    return {"span_s": span, "windows_s": [[a, a + 10] for a in REST_WINDOWS], "options": rows}


def side_by_side(quick: bool) -> dict[str, object]:
    """The side-by-side comparison on both cases (and, unless ``quick``, the compensation check)."""
    start = time.perf_counter()
    opts = options()
    rounds, repeats = (3, 1) if quick else (10, 3)
    out: dict[str, object] = {
        "quick": quick,
        "settings": {"rtol": RTOL, "atol": list(ATOL), "first_step_s": FIRST_STEP, "output_dt_s": OUTPUT_DT},
        "compiled_radau": CompiledRadau is not None,
        "scikit_sundae": SUNDAE_ERROR or "installed",
        "load_average_before": list(_load()),
    }
    out["repeats"] = repeats
    out["cases"] = {c.name: compare_case(c, opts, rounds, repeats) for c in cases(quick)}
    out["compensation"] = "skipped (--quick)" if quick else compensation(opts)
    out["rest_phase"] = "skipped (--quick)" if quick else rest_phase(opts)
    out["machine"] = machine()
    out["load_average_after"] = list(_load())
    out["command"] = "python benchmarks/stiff_solvers.py" + (" --quick" if quick else "")
    out["wall_s"] = time.perf_counter() - start
    return out


def _load() -> tuple[float, float, float]:
    import os

    return os.getloadavg()


def _f(x: object, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)  # type: ignore[arg-type]


def table(r: dict) -> str:
    """Markdown tables of :func:`side_by_side`'s result."""
    lines = [f"stiff integrators side by side ({r['command']}, {r['wall_s']:.0f} s)", ""]
    head = (
        "| option | wall [s] | CPU [s] | RHS calls | Jacobians | evaluations | steps | end-effector error [m] | "
        "rest abs(delta) [m] | vs scipy Radau [m] | final rate | wall / (evals x rhs_us) | CPU / (evals x rhs_us) |"
    )
    for name, case in r["cases"].items():
        ref = case["reference"]
        lines += [
            f"**{name}**: {case['description']}, {case['coordinates']} coordinates, {case['span_s']:g} s; reference "
            f"scipy Radau rtol {ref['rtol']:g} ({ref['evaluations']} evaluations, rest abs(delta) "
            f"{ref['rest_delta_m']:.3e} m, final rate {ref['final_max_rate']:.1e})",
            "",
            head,
            "|" + " --- |" * 13,
        ]
        for opt, row in case["options"].items():
            if "error" in row:
                lines.append(f"| {opt} | error: {row['error'][:120]} |" + " |" * 11)
                continue
            lines.append(
                f"| {opt} | {row['wall_s']:.2f} | {row['cpu_s']:.2f} | {row['rhs_calls']} | {row['jacobians']} | "
                f"{row['evaluations']} | {row['steps']} | {row['ee_error_m']:.1e} | {row['rest_delta_m']:.4e} | "
                f"{_f(row['rest_delta_vs_scipy_radau_m'], '.1e')} | {row['final_max_rate']:.1e} | "
                f"{row['overhead_ratio']:.2f} | {row['overhead_ratio_cpu']:.2f} |"
            )
        lines.append("")
    comp = r["compensation"]
    if isinstance(comp, dict):
        lines += [
            f"**compensation procedure** (fig6a, each stage from rest to rest: the {comp['motion_s']:g} s motion and "
            "the settle s shown): rest errors against scipy Radau's and the static solve's",
            "",
            "| option | delta_st vs Radau [m] | delta_ss vs Radau [m] | delta_st vs static [m] | "
            "delta_ss vs static [m] | settle [s] | final rates | at rest |",
            "|" + " --- |" * 8,
        ]
        for opt, row in comp["options"].items():
            if "error" in row:
                lines.append(f"| {opt} | error: {row['error'][:120]} |" + " |" * 6)
                continue
            lines.append(
                f"| {opt} | {_f(row['delta_st_vs_scipy_radau_m'], '.1e')} | "
                f"{_f(row['delta_ss_vs_scipy_radau_m'], '.1e')} | {row['delta_st_vs_static_solve_m']:.1e} | "
                f"{row['delta_ss_vs_static_solve_m']:.1e} | {row['settle_s'][0]:g}, {row['settle_s'][1]:g} | "
                f"{row['final_max_rate'][0]:.1e}, {row['final_max_rate'][1]:.1e} | {row['at_rest']} |"
            )
    else:
        lines.append(f"compensation procedure: {comp}")
    rest = r.get("rest_phase")
    if isinstance(rest, dict):
        wins = rest["windows_s"]
        lines += [
            "",
            f"**rest phase** (fig6a G1 loop over {rest['span_s']:g} s): the largest rate in each window [rad/s, m/s]",
            "",
            "| option | " + " | ".join(f"{a:g}-{b:g} s" for a, b in wins) + " | evaluations |",
            "|" + " --- |" * (len(wins) + 2),
        ]
        for opt, row in rest["options"].items():
            if "error" in row:
                lines.append(f"| {opt} | error: {row['error'][:120]} |" + " |" * len(wins))
                continue
            rates = " | ".join(f"{v:.1e}" for v in row["window_max_rate"])
            lines.append(f"| {opt} | {rates} | {row['evaluations']} |")
    m = r["machine"]
    lines += [
        "",
        f"load average (1, 5, 15 min) before {r['load_average_before']}, after {r['load_average_after']}; "
        f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, scipy {m['scipy']}; scikit-sundae: "
        f"{r['scikit_sundae']}; CompiledRadau importable: {r['compiled_radau']}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 s spans, fewer rounds, no compensation check")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    args = ap.parse_args(argv)
    result = side_by_side(args.quick)
    print(json.dumps(result, indent=1) if args.json else table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
