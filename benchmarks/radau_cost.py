"""The stiff solver's own cost (issue 18): scipy's Radau against :class:`CompiledRadau` (the same
algorithm with its algebra compiled) on whole runs, each against its right-hand-side floor.

    python benchmarks/radau_cost.py [--rounds N] [--span S] [--json]

Two runs, each integrated with both solvers, the compiled one also through
:meth:`CompiledRadau.integrate` ("integrate": the same run without solve_ivp's per-step output
handling) (``solve_ivp`` as ``simulate`` calls it: rtol 1e-6,
atol 1e-9 on positions and 1e-7 on rates, first step 1e-4 s, the loop's forward-difference
Jacobian, outputs every 0.01 s), the solvers alternating within each round:

- the paper model: fig6a's compensated run (G2) over its default span (the motion + 10 s);
- the converged plant (:meth:`~micromacro.model.robot.FlexibleRobot.converged`) under fig6a's
  G = 0 controller (the compensation procedure's first run), over 10 s.

Per solver: wall time [s] (median over the rounds), the solver's counts (nfev, njev, nlu, steps),
the right-hand-side evaluations of the run (the solver's and the Jacobians'), the RHS time
nfev x rhs_us, the Jacobians' time (measured around each call), the solver's own time = wall -
RHS time - Jacobian time, and the ratio wall / (evaluations x rhs_us) (the issue's
``integration_overhead_ratio``; also with the run's CPU time in place of its wall time, which
leaves out the time other processes held the cores). The solver's own time is also measured
directly: the CPU time of the run replayed with its recorded right-hand sides and Jacobians
(:class:`_Recording`), which includes solve_ivp's own handling of the output times. rhs_us is
one right-hand side's median wall time [us], measured in each round between the runs (fig6a's
states along the compensated motion, as ``rhs_cost.rhs_and_floor``; the converged plant's along
its own run). Also the largest difference between the two solvers' states at the output times
[m, rad; m/s, rad/s], beside scipy's own from the initial state moved by one ulp and on the
states reordered (other rounding of the same arithmetic); and the LU
kernels' cost against LAPACK's (:func:`lu_costs`).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fixtures import Fig6a, fig6a, interleaved_medians, machine
from rhs_cost import rhs_call
from scipy.integrate import OdeSolver, Radau, solve_ivp

from micromacro.simulation.integrate import initial_state
from micromacro.simulation.loop import ClosedLoop
from micromacro.simulation.radau import CompiledRadau
from micromacro.studies.scenarios import Scenario

RTOL = 1e-6  # simulate's defaults
ATOL = (1e-9, 1e-7)  # positions [m, rad], rates [m/s, rad/s]
OUTPUT_DT = 0.01  # [s]
CONVERGED_SPAN = 10.0  # [s] the converged plant's run (as benchmarks/converged.py's procedure)


class _TimedJacobian:
    """The loop's Jacobian, its calls' wall time accumulated [s]."""

    def __init__(self, jac: Callable[[float, np.ndarray], np.ndarray]) -> None:
        self.jac, self.seconds = jac, 0.0

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        out = self.jac(t, x)
        self.seconds += time.perf_counter() - start
        return out


def _counting(cls: type[OdeSolver]) -> type[OdeSolver]:
    """``cls`` counting its steps in the class attribute ``steps`` (solve_ivp does not report them)."""

    def step(self: OdeSolver) -> str | None:
        type(self).steps += 1  # type: ignore[attr-defined]
        return cls.step(self)

    return type(f"Counting{cls.__name__}", (cls,), {"step": step, "steps": 0})


SOLVERS: dict[str, type[OdeSolver]] = {
    "scipy": _counting(Radau),
    "compiled": _counting(CompiledRadau),
    "integrate": _counting(CompiledRadau),  # through CompiledRadau.integrate in place of solve_ivp
}


def _solve(name: str, fun: Callable, span: float, y0: np.ndarray, t_eval: np.ndarray, **kw: object) -> object:
    """solve_ivp(fun, (0, span), y0, method=SOLVERS[name], t_eval=t_eval, **kw), or for
    "integrate" the same run through :meth:`CompiledRadau.integrate` (the same result to the bit)."""
    if name == "integrate":
        return SOLVERS[name](fun, 0.0, y0, span, **kw).integrate(t_eval)  # type: ignore[attr-defined]
    return solve_ivp(fun, (0.0, span), y0, method=SOLVERS[name], t_eval=t_eval, **kw)  # type: ignore[arg-type]


def _run(
    loop: ClosedLoop, x0: np.ndarray, span: float, name: str, start_at: np.ndarray | None = None
) -> dict[str, object]:
    """One integration over [0, span] s from x0 (or ``start_at``) as ``simulate`` calls solve_ivp;
    its counts and times."""
    n = loop.n
    atol = np.concatenate([np.full(n, ATOL[0]), np.full(n, ATOL[1])])
    t_eval = np.linspace(0.0, span, round(span / OUTPUT_DT) + 1)
    jac = _TimedJacobian(loop.jacobian)
    loop.evaluations, loop.budget = 0, np.inf
    method = SOLVERS[name]
    method.steps = 0  # type: ignore[attr-defined]
    start, cpu = time.perf_counter(), time.process_time()
    sol = _solve(
        name, loop, span, x0 if start_at is None else start_at, t_eval, rtol=RTOL, atol=atol, first_step=1e-4, jac=jac
    )
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    if sol.status != 0:  # type: ignore[attr-defined]
        raise RuntimeError(f"{name} failed: {sol.message}")  # type: ignore[attr-defined]
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "jacobian_s": jac.seconds,
        "nfev": int(sol.nfev),
        "njev": int(sol.njev),
        "nlu": int(sol.nlu),
        "steps": method.steps,  # type: ignore[attr-defined]
        "evaluations": loop.evaluations,
        "y": sol.y,
    }


class _Recording:
    """``f(t, x)`` whose outputs are recorded (``replay`` False), then given back in the same order
    whatever the arguments (``replay`` True): a solver fed the recording retraces the recorded run
    exactly (it is deterministic) while the right-hand side and the Jacobian cost almost nothing,
    so that its wall time is the solver's own (with the list reads)."""

    def __init__(self, f: Callable[[float, np.ndarray], np.ndarray]) -> None:
        self.f, self.out, self.i, self.replay = f, [], 0, False

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.replay:
            self.i += 1
            return self.out[self.i - 1]
        out = self.f(t, x)
        self.out.append(np.array(out))
        return out


def _replayed(loop: ClosedLoop, x0: np.ndarray, span: float, name: str, repeats: int) -> float:
    """The solver's own time [s] over the run: the least CPU time of ``repeats`` replays of one
    recorded run (:class:`_Recording`), each checked to retrace it exactly."""
    n = loop.n
    atol = np.concatenate([np.full(n, ATOL[0]), np.full(n, ATOL[1])])
    t_eval = np.linspace(0.0, span, round(span / OUTPUT_DT) + 1)
    f, jac = _Recording(loop), _Recording(loop.jacobian)
    loop.evaluations, loop.budget = 0, np.inf
    kw = {"rtol": RTOL, "atol": atol, "first_step": 1e-4, "jac": jac}
    ref = _solve(name, f, span, x0, t_eval, **kw)
    f.replay = jac.replay = True
    best = np.inf
    for _ in range(repeats):
        f.i = jac.i = 0
        start = time.process_time()
        sol = _solve(name, f, span, x0, t_eval, **kw)
        best = min(best, time.process_time() - start)
        if f.i != len(f.out) or jac.i != len(jac.out) or not np.array_equal(sol.y, ref.y):  # type: ignore[attr-defined]
            raise RuntimeError(f"{name}: the replayed run departed from the recorded one")
    return best


def _states_along(sol_y: np.ndarray, count: int = 30) -> list[tuple[float, np.ndarray]]:
    idx = np.linspace(1, sol_y.shape[1] - 1, count).round().astype(int)
    return [(float(i * OUTPUT_DT), np.ascontiguousarray(sol_y[:, i])) for i in idx]


def _permuted_scipy(loop: ClosedLoop, x0: np.ndarray, span: float) -> dict[str, object]:
    """scipy's Radau on y = x[perm] (a fixed random reordering of the states): the counts, and
    the states at the output times put back in the loop's order."""
    n = loop.n
    perm = np.random.default_rng(0).permutation(2 * n)
    inv = np.argsort(perm)
    atol = np.concatenate([np.full(n, ATOL[0]), np.full(n, ATOL[1])])
    t_eval = np.linspace(0.0, span, round(span / OUTPUT_DT) + 1)
    sol = solve_ivp(
        lambda t, y: loop(t, np.ascontiguousarray(y[inv]))[perm],
        (0.0, span),
        x0[perm],
        method="Radau",
        t_eval=t_eval,
        rtol=RTOL,
        atol=atol[perm],
        first_step=1e-4,
        jac=lambda t, y: loop.jacobian(t, np.ascontiguousarray(y[inv]))[np.ix_(perm, perm)],
    )
    return {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu), "y": sol.y[inv]}


def _rest_error(loop: ClosedLoop, span: float, y: object) -> np.ndarray:
    """delta [m] (p,) of the loop at the run's last output state."""
    loop.evaluate(span, np.asarray(y)[:, -1], diagnose=False)
    return np.array(loop.delta)


def _compare_loop(
    loop: ClosedLoop, x0: np.ndarray, span: float, rounds: int, states: list[tuple[float, np.ndarray]] | None
) -> dict[str, object]:
    runs: dict[str, list[dict[str, object]]] = {k: [] for k in SOLVERS}
    rhs: list[float] = []
    for r in range(rounds):
        order = list(SOLVERS) if r % 2 == 0 else list(reversed(SOLVERS))
        for name in order:
            runs[name].append(_run(loop, x0, span, name))
            if states is None:  # the run's own trajectory
                states = _states_along(runs[name][-1]["y"])  # type: ignore[arg-type]
            rhs.append(interleaved_medians({"rhs": rhs_call(loop, states)}, len(states), 10)["rhs"])
    rhs_us = float(np.median(rhs))
    out: dict[str, object] = {"rhs_us": rhs_us, "rhs_us_per_round": rhs, "coordinates": loop.n, "span_s": span}
    for name in SOLVERS:
        rs = runs[name]
        last = rs[-1]
        wall = float(np.median([x["wall_s"] for x in rs]))  # type: ignore[misc]
        cpu = float(np.median([x["cpu_s"] for x in rs]))  # type: ignore[misc]
        jac_s = float(np.median([x["jacobian_s"] for x in rs]))  # type: ignore[misc]
        nfev, evaluations = int(last["nfev"]), int(last["evaluations"])  # type: ignore[call-overload]
        steps = int(last["steps"])  # type: ignore[call-overload]
        own = wall - nfev * rhs_us * 1e-6 - jac_s
        replayed = _replayed(loop, x0, span, name, repeats=5)
        iterations = max(1.0, (nfev - steps) / 3)  # three evaluations each; one more per step (f at the new point)
        out[name] = {
            "wall_s": wall,
            "wall_s_per_round": [x["wall_s"] for x in rs],
            # the process's CPU time: wall time less the time other processes held the cores
            "cpu_s": cpu,
            "cpu_s_per_round": [x["cpu_s"] for x in rs],
            "nfev": nfev,
            "njev": last["njev"],
            "nlu": last["nlu"],
            "steps": steps,
            "evaluations": evaluations,
            "rhs_s": nfev * rhs_us * 1e-6,
            "jacobian_s": jac_s,
            "jacobian_evaluations": evaluations - nfev,
            "solver_own_s": own,
            "solver_own_replayed_s": replayed,
            "newton_iterations_about": iterations,
            "solver_own_replayed_us_per_step": replayed / steps * 1e6,
            "solver_own_replayed_us_per_newton_iteration": replayed / iterations * 1e6,
            "integration_overhead_ratio": wall / (evaluations * rhs_us * 1e-6),
            "integration_overhead_ratio_cpu": cpu / (evaluations * rhs_us * 1e-6),
        }
    n = loop.n
    ya, yb = np.asarray(runs["scipy"][-1]["y"]), np.asarray(runs["compiled"][-1]["y"])
    out["integrate_same_as_solve_ivp_to_the_bit"] = bool(np.array_equal(yb, runs["integrate"][-1]["y"]))
    d = np.abs(ya - yb)
    out["max_state_difference"] = {"positions": float(d[:n].max()), "rates": float(d[n : 2 * n].max())}
    # the run's own sensitivity to rounding: scipy's Radau from x0 moved by one ulp (its nonzero entries)
    ulp = _run(loop, x0, span, "scipy", np.where(x0 != 0, np.nextafter(x0, np.inf), 0.0))
    d = np.abs(ya - np.asarray(ulp["y"]))
    out["scipy_one_ulp_x0"] = {
        "max_state_difference": {"positions": float(d[:n].max()), "rates": float(d[n : 2 * n].max())},
        **{k: ulp[k] for k in ("nfev", "njev", "nlu", "steps")},
    }
    # and scipy's Radau on the same system with its states reordered (the same arithmetic in another
    # order: other rounding, as another BLAS or compiler would give)
    permuted = _permuted_scipy(loop, x0, span)
    d = np.abs(ya - permuted["y"])  # type: ignore[operator]
    out["scipy_states_reordered"] = {
        "max_state_difference": {"positions": float(d[:n].max()), "rates": float(d[n : 2 * n].max())},
        **{k: permuted[k] for k in ("nfev", "njev", "nlu")},
    }
    # the rest errors delta [m] at the run's end (the compensation procedure's quantities)
    rest = {k: _rest_error(loop, span, y) for k, y in (("scipy", ya), ("compiled", yb), ("reordered", permuted["y"]))}
    out["rest_error_m"] = {k: v.tolist() for k, v in rest.items()}
    out["rest_error_difference_m"] = {
        "compiled": float(np.abs(rest["compiled"] - rest["scipy"]).max()),
        "scipy_states_reordered": float(np.abs(rest["reordered"] - rest["scipy"]).max()),
    }
    sc, co = out["scipy"], out["compiled"]
    out["wall_ratio_compiled_to_scipy"] = co["wall_s"] / sc["wall_s"]  # type: ignore[index]
    out["solver_own_ratio_compiled_to_scipy"] = co["solver_own_s"] / sc["solver_own_s"]  # type: ignore[index]
    out["solver_own_replayed_ratio_compiled_to_scipy"] = co["solver_own_replayed_s"] / sc["solver_own_replayed_s"]  # type: ignore[index]
    it = out["integrate"]
    out["solver_own_replayed_ratio_integrate_to_scipy"] = it["solver_own_replayed_s"] / sc["solver_own_replayed_s"]  # type: ignore[index]
    return out


def _lu_kernels() -> tuple[Callable[..., float], Callable[..., float], Callable[..., float]]:
    """Compiled loops timing the solver's LU work: factor + solve (the real and the complex
    system) with CompiledRadau's kernels, their solves alone (an LU reused), and numba's
    np.linalg.solve (LAPACK gesv: factor + solve at every call)."""
    import numba

    from micromacro.simulation.radau import lu_complex, lu_real, lu_solve_complex, lu_solve_real

    @numba.njit
    def factor_and_solve(a, ac, b, bc, reps):  # type: ignore[no-untyped-def]
        n = a.shape[0]
        piv, pivc, acc = np.zeros(n), np.zeros(n), 0.0
        for _ in range(reps):
            lu, luc = a.copy(), ac.copy()
            lu_real(lu, piv)
            lu_complex(luc, pivc)
            x, xc = b.copy(), bc.copy()
            lu_solve_real(lu, piv, x)
            lu_solve_complex(luc, pivc, xc)
            acc += x[0] + xc[0].real
        return acc

    @numba.njit
    def solve_only(a, ac, b, bc, reps):  # type: ignore[no-untyped-def]
        n = a.shape[0]
        piv, pivc, acc = np.zeros(n), np.zeros(n), 0.0
        lu, luc = a.copy(), ac.copy()
        lu_real(lu, piv)
        lu_complex(luc, pivc)
        for _ in range(reps):
            x, xc = b.copy(), bc.copy()
            lu_solve_real(lu, piv, x)
            lu_solve_complex(luc, pivc, xc)
            acc += x[0] + xc[0].real
        return acc

    @numba.njit
    def lapack_solve(a, ac, b, bc, reps):  # type: ignore[no-untyped-def]
        acc = 0.0
        for _ in range(reps):
            acc += np.linalg.solve(a, b)[0] + np.linalg.solve(ac, bc)[0].real
        return acc

    return factor_and_solve, solve_only, lapack_solve


def lu_costs(sizes: tuple[int, ...] = (12, 16, 24), reps: int = 2000) -> list[dict[str, object]]:
    """CPU time [us] of one real + one complex n x n system (random, well conditioned): the
    compiled kernels' factor + solve, their solves alone, and LAPACK's gesv through numba."""
    kernels = _lu_kernels()
    names = ("kernels_factor_and_solve_us", "kernels_solve_only_us", "lapack_gesv_us")
    rows = []
    for n in sizes:
        rng = np.random.default_rng(n)
        a = rng.standard_normal((n, n)) + n * np.eye(n)
        ac = a + 1j * rng.standard_normal((n, n))
        b = rng.standard_normal(n)
        bc = b + 1j * rng.standard_normal(n)
        row: dict[str, object] = {"n": n}
        for name, k in zip(names, kernels, strict=True):
            k(a, ac, b, bc, 2)  # compiled
            best = np.inf
            for _ in range(5):
                start = time.process_time()
                k(a, ac, b, bc, reps)
                best = min(best, time.process_time() - start)
            row[name] = best / reps * 1e6
        rows.append(row)
    return rows


def _converged_case() -> tuple[ClosedLoop, np.ndarray]:
    plant, _, controller = Scenario.load("fig6a").build()  # G = 0: the procedure's first run
    conv = plant.converged()
    return ClosedLoop(conv, controller, controller.path), initial_state(conv, controller)


def compare(
    fx: Fig6a, span: float | None = None, *, rounds: int = 3, converged_span: float | None = CONVERGED_SPAN
) -> dict[str, object]:
    """Both solvers on fig6a's compensated run over ``span`` [s] (default: its motion + 10 s, as
    ``simulate``) and, unless ``converged_span`` is None, on the converged plant's G = 0 run."""
    span = float(fx.controller.path.motion_time + 10.0 if span is None else span)
    out: dict[str, object] = {"load_average_1min_before": os.getloadavg()[0]}
    x0 = initial_state(fx.plant, fx.controller)
    out["paper"] = _compare_loop(fx.loop, x0, span, rounds, fx.states)
    if converged_span is not None:
        loop, x0c = _converged_case()
        out["converged"] = _compare_loop(loop, x0c, converged_span, rounds, None)
    out["lu_costs"] = lu_costs()
    out["load_average_1min_after"] = os.getloadavg()[0]
    return out


def table(r: dict) -> str:
    lines = []
    for case, title in (("paper", "fig6a compensated (G2)"), ("converged", "converged plant, fig6a G = 0")):
        c = r.get(case)
        if c is None:
            continue
        lines += [
            f"{title}: {c['span_s']:g} s, {c['coordinates']} coordinates, rhs_us {c['rhs_us']:.1f} us",
            f"  {'solver':9s} {'wall [s]':>9s} {'nfev':>6s} {'njev':>5s} {'nlu':>5s} {'steps':>6s} {'RHS [s]':>8s} "
            f"{'Jac [s]':>8s} {'own [s]':>8s} {'replayed':>9s} {'/step':>8s} {'/iter':>7s} {'wall/(evals x rhs)':>19s}"
            f" {'(cpu)':>6s}",
        ]
        for name in SOLVERS:
            s = c[name]
            lines.append(
                f"  {name:9s} {s['wall_s']:9.2f} {s['nfev']:6d} {s['njev']:5d} {s['nlu']:5d} {s['steps']:6d} "
                f"{s['rhs_s']:8.2f} {s['jacobian_s']:8.2f} {s['solver_own_s']:8.3f} {s['solver_own_replayed_s']:9.3f} "
                f"{s['solver_own_replayed_us_per_step']:6.1f}us "
                f"{s['solver_own_replayed_us_per_newton_iteration']:5.1f}us {s['integration_overhead_ratio']:19.2f} "
                f"{s['integration_overhead_ratio_cpu']:6.2f}"
            )
        d, u, p = c["max_state_difference"], c["scipy_one_ulp_x0"], c["scipy_states_reordered"]
        lines += [
            f"  compiled / scipy: wall {c['wall_ratio_compiled_to_scipy']:.2f}, solver's own "
            f"{c['solver_own_ratio_compiled_to_scipy']:.2f} (replayed "
            f"{c['solver_own_replayed_ratio_compiled_to_scipy']:.2f}); largest state difference "
            f"{d['positions']:.1e} (positions), {d['rates']:.1e} (rates)",
            f"  integrate / scipy: solver's own replayed {c['solver_own_replayed_ratio_integrate_to_scipy']:.2f}; "
            f"integrate's states = solve_ivp's to the bit: {c['integrate_same_as_solve_ivp_to_the_bit']}",
            f"  scipy from x0 moved by one ulp: nfev {u['nfev']}, steps {u['steps']}, largest state difference "
            f"{u['max_state_difference']['positions']:.1e} (positions), {u['max_state_difference']['rates']:.1e} "
            "(rates)",
            f"  scipy on the states reordered: nfev {p['nfev']}, largest state difference "
            f"{p['max_state_difference']['positions']:.1e} (positions), {p['max_state_difference']['rates']:.1e} "
            "(rates)",
            f"  rest error delta at the end: compiled - scipy {c['rest_error_difference_m']['compiled']:.1e} m, "
            f"scipy reordered - scipy {c['rest_error_difference_m']['scipy_states_reordered']:.1e} m",
            "",
        ]
    lines.append(
        "one real + one complex n x n system, CPU time [us]: kernels' factor + solve / solves alone / LAPACK gesv"
    )
    for row in r.get("lu_costs", []):
        lines.append(
            f"  n = {row['n']:3d}: {row['kernels_factor_and_solve_us']:6.2f} / {row['kernels_solve_only_us']:6.2f} / "
            f"{row['lapack_gesv_us']:6.2f}"
        )
    lines.append(
        f"load average (1 min) {r['load_average_1min_before']:.2f} before, {r['load_average_1min_after']:.2f} after"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="runs of each solver, alternating (default 3)")
    ap.add_argument("--span", type=float, default=None, help="fig6a's span [s] (default: its motion + 10 s)")
    ap.add_argument("--no-converged", action="store_true", help="the paper model only")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    fx = fig6a()
    r = compare(fx, args.span, rounds=args.rounds, converged_span=None if args.no_converged else CONVERGED_SPAN)
    r["machine"] = machine()
    r["command"] = "python benchmarks/radau_cost.py" + (" " + " ".join(argv or sys.argv[1:])).rstrip()
    r["wall_s"] = time.perf_counter() - start
    print(json.dumps(r, indent=1) if args.json else table(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
