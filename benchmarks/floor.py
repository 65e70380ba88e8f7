"""The whole integration against its floor (issue 18): a run's wall time over its right-hand sides' own.

For the paper model (fig6a's compensated loop, G2, over its default span: the motion and 10 s of
settling) and the converged plant (fig6a's first, uncompensated run on
:meth:`~micromacro.model.robot.FlexibleRobot.converged`, 10 s: its compensated runs leave the micro
arm's reach, docs/converged-plant.md), each run with the library's defaults (the compiled Radau IIA,
the structured Jacobian: "after") and with scipy's Radau and forward-difference Jacobians
("before"), interleaved, in one process:

- ``integration_overhead_ratio`` = wall time of the whole ``simulate`` call (the rest state, the
  integration, the output samples' evaluations and records, the poles) / (every right-hand-side
  evaluation it made x rhs_us), with rhs_us the median cost of one evaluation on the run's own
  states, measured in the same process right after each pair of runs (the shared machine's speed
  drifts by tens of percent within minutes), the median over the repeats: 1 would be a run that
  costs nothing but its evaluations;
- ``jacobian_cost_rhs`` = one Jacobian's median time as the integrator calls it (at the point it
  has just evaluated) in rhs_us units; also cold (one evaluation more) and by forward differences;
- ``realtime_factor`` = simulated seconds per wall second of the whole run;
- ``jacobian_error`` = the largest difference of each Jacobian (structured, forward differences)
  from central differences of whole evaluations over the run's states, relative to the largest
  entry (central differences have their own error, about 1e-9 here: a floor, not a truth).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import time
from collections.abc import Callable

import numpy as np
from fixtures import Fig6a

from micromacro.simulation import engine as engine_module
from micromacro.simulation.integrate import simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario

BEFORE = {"method": "scipy-Radau", "jacobian": "differences"}
AFTER = {"method": "Radau", "jacobian": "structured"}
CONVERGED_SPAN = 10.0  # [s]


class _Counting:
    """Counts every engine evaluation (one per right-hand side, wherever it comes from) while active."""

    def __init__(self) -> None:
        self.calls = 0
        self._original = engine_module.PinocchioEngine.evaluate

    def __enter__(self) -> _Counting:
        original = self._original

        def counted(engine, *args):  # type: ignore[no-untyped-def]
            self.calls += 1
            return original(engine, *args)

        engine_module.PinocchioEngine.evaluate = counted  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        engine_module.PinocchioEngine.evaluate = self._original  # type: ignore[method-assign]


def _median_us(call: Callable[[int], object], n_items: int, rounds: int) -> float:
    samples = []
    for _ in range(rounds):
        for i in range(n_items):
            t0 = time.perf_counter_ns()
            call(i)
            samples.append(time.perf_counter_ns() - t0)
    return float(np.median(samples)) / 1e3


def _costs(loop: ClosedLoop, states: list[tuple[float, np.ndarray]], rounds: int) -> dict[str, float]:
    """rhs_us and the Jacobians' costs [us] on the given states, interleaved state by state."""
    rhs, warm, cold, fd = [], [], [], []
    clock = time.perf_counter_ns
    for _ in range(rounds):
        for t, x in states:
            t0 = clock()
            loop.evaluate(t, x, diagnose=False)
            t1 = clock()
            loop.structured_jacobian(t, x)  # at the point just evaluated: as the integrator asks
            t2 = clock()
            loop.evaluate(t + 1e-3, x, diagnose=False)
            t3 = clock()
            loop.structured_jacobian(t, x)  # cold: one evaluation more
            t4 = clock()
            loop.jacobian(t, x)
            t5 = clock()
            rhs += [t1 - t0, t3 - t2]
            warm.append(t2 - t1)
            cold.append(t4 - t3)
            fd.append(t5 - t4)
    med = {k: float(np.median(v)) / 1e3 for k, v in (("rhs", rhs), ("warm", warm), ("cold", cold), ("fd", fd))}
    return {
        "rhs_us": med["rhs"],
        "jacobian_us": med["warm"],
        "jacobian_cost_rhs": med["warm"] / med["rhs"],
        "jacobian_cold_cost_rhs": med["cold"] / med["rhs"],
        "differences_jacobian_cost_rhs": med["fd"] / med["rhs"],
    }


def _run(plant, controller, t_final: float | None, options: dict[str, str]) -> dict[str, object]:  # type: ignore[no-untyped-def]
    with _Counting() as count:
        t0 = time.perf_counter()
        res = simulate(plant, controller, t_final=t_final, **options)
        wall = time.perf_counter() - t0
    integ = res.metadata["integrator"]
    return {
        "wall_s": wall,
        "integration_wall_s": res.metadata["wall_s"],
        "sim_s": float(res.t[-1] - res.t[0]),
        "evaluations": count.calls,
        "integration_evaluations": integ["rhs_evaluations"],
        "steps_nlu_njev": [integ["nfev"], integ["nlu"], integ["njev"]],
        "result": res,
    }


def case(plant, controller, t_final: float | None, repeats: int, rounds: int) -> dict[str, object]:  # type: ignore[no-untyped-def]
    """Before and after on one loop, ``repeats`` times; after each pair of runs the costs on the
    run's own states (so that each run's ratio divides by an rhs_us measured next to it, on a
    machine whose speed drifts); the medians reported."""
    runs: dict[str, list[dict[str, object]]] = {"before": [], "after": []}
    costs: list[dict[str, float]] = []
    loop = ClosedLoop(plant, controller, controller.path)
    states: list[tuple[float, np.ndarray]] = []
    for _ in range(repeats):
        for label, options in (("before", BEFORE), ("after", AFTER)):
            runs[label].append(_run(plant, controller, t_final, options))
        if not states:
            res = runs["after"][0]["result"]
            picks = np.linspace(1, len(res.t) - 1, 24).astype(int)  # type: ignore[arg-type]
            states = [(float(res.t[i]), np.concatenate([res.q[i], res.v[i]])) for i in picks]  # type: ignore[union-attr]
        costs.append(_costs(loop, states, rounds))
    med = {k: float(np.median([c[k] for c in costs])) for k in costs[0]}
    errors: dict[str, float] = {"structured": 0.0, "differences": 0.0}
    for t, x in states:
        central = loop.central_jacobian(t, x)
        scale = float(np.abs(central).max())
        loop.evaluate(t, x, diagnose=False)
        for label, jac in (("structured", loop.structured_jacobian(t, x)), ("differences", loop.jacobian(t, x))):
            errors[label] = max(errors[label], float(np.abs(jac - central).max()) / scale)
    out: dict[str, object] = {
        "coordinates": plant.nq,
        **med,
        "rhs_us_spread": [min(c["rhs_us"] for c in costs), max(c["rhs_us"] for c in costs)],
        "jacobian_error": errors,
    }
    for label, rs in runs.items():
        ratios = [
            float(r["wall_s"]) / (int(r["evaluations"]) * c["rhs_us"] * 1e-6) for r, c in zip(rs, costs, strict=True)
        ]  # type: ignore[arg-type]
        wall = float(np.median([r["wall_s"] for r in rs]))
        first = rs[0]
        out[label] = {
            **{k: v for k, v in first.items() if k != "result"},
            "wall_s": wall,
            "integration_overhead_ratio": float(np.median(ratios)),
            "integration_overhead_ratios": ratios,
            "realtime_factor": float(first["sim_s"]) / wall,  # type: ignore[arg-type]
        }
    a, b = runs["before"][0]["result"], runs["after"][0]["result"]
    out["after_vs_before"] = {
        "ee_max_difference_m": float(np.abs(a.ee - b.ee).max()),  # type: ignore[union-attr]
        "final_delta_difference_m": float(np.abs(a.delta[-1] - b.delta[-1]).max()),  # type: ignore[union-attr]
        "wall_ratio": out["after"]["wall_s"] / out["before"]["wall_s"],  # type: ignore[index]
    }
    return out


def integration_floor(fx: Fig6a, quick: bool) -> dict[str, object]:
    """Both cases; the headline keys of benchmarks/run.py."""
    repeats, rounds = (1, 2) if quick else (5, 4)
    paper = case(fx.plant, fx.controller, None, repeats, rounds)
    plant, _, controller = Scenario.load("fig6a").build()
    converged = case(plant.converged(), controller, CONVERGED_SPAN, repeats, rounds)
    cases = {"paper_model": paper, "converged_plant": converged}
    return {
        "cases": cases,
        "integration_overhead_ratio": {k: c["after"]["integration_overhead_ratio"] for k, c in cases.items()},  # type: ignore[index]
        "integration_overhead_ratio_before": {k: c["before"]["integration_overhead_ratio"] for k, c in cases.items()},  # type: ignore[index]
        "jacobian_cost_rhs": {k: c["jacobian_cost_rhs"] for k, c in cases.items()},
        "realtime_factor": {k: c["after"]["realtime_factor"] for k, c in cases.items()},  # type: ignore[index]
        "realtime_factor_before": {k: c["before"]["realtime_factor"] for k, c in cases.items()},  # type: ignore[index]
        "before": BEFORE,
        "after": AFTER,
    }


if __name__ == "__main__":
    import json
    import sys

    from fixtures import fig6a

    out = integration_floor(fig6a(), quick="--quick" in sys.argv)
    print(json.dumps(out, indent=1, default=float))
