"""The converged plant's cost (issue 12): one right-hand side with the plant on
:meth:`~micromacro.model.robot.FlexibleRobot.converged` (two clamped-mass modes per link, the
default segments) under fig6a's compensated controller (the paper's 1-mode model, G2), against its
Pinocchio floor; and the fig6a procedure (compensation, three runs to rest) on the converged plant
against the paper's model, at a speed where both hold."""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import copy
import time

import numpy as np
from fixtures import Fig6a, interleaved_medians
from rhs_cost import floor_call

from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario, run


def _states(loop: ClosedLoop, fx: Fig6a) -> list[tuple[float, np.ndarray]]:
    """fig6a's states with the converged plant's elastic coordinates at its static sag (joints and
    joint rates as in fig6a's compensated motion, elastic rates zero)."""
    plant, nr = loop.plant, loop.plant.n_rigid
    out = []
    for t, x in fx.states[:: max(1, len(fx.states) // 30)]:
        q = plant.static_equilibrium(np.concatenate([x[:nr], np.zeros(plant.n_elastic)]))
        out.append((t, np.concatenate([q, x[fx.plant.nq : fx.plant.nq + nr], np.zeros(plant.n_elastic)])))
    return out


def converged_rhs(fx: Fig6a, rounds: int) -> dict[str, object]:
    """rhs_us and floor_us of the loop on the converged plant (interleaved with the paper plant's
    loop on fig6a's own states), their ratios."""
    plant = fx.plant.converged()
    loop = ClosedLoop(plant, fx.controller, fx.controller.path)
    states = _states(loop, fx)

    def rhs(lp: ClosedLoop, st: list[tuple[float, np.ndarray]]):
        def call(i: int) -> None:
            t, x = st[i]
            lp.evaluate(t, x, diagnose=False)  # the same work as lp(t, x), without the reach verdict

        return call

    paper_states = fx.states[: len(states)]
    med = interleaved_medians(
        {
            "rhs": rhs(loop, states),
            "floor": floor_call(loop, states),
            "paper_rhs": rhs(fx.loop, paper_states),
        },
        len(states),
        rounds,
    )
    return {
        "rhs_us": med["rhs"],
        "floor_us": med["floor"],
        "overhead_ratio": med["rhs"] / med["floor"],
        "paper_rhs_us": med["paper_rhs"],
        "rhs_ratio_to_paper": med["rhs"] / med["paper_rhs"],
        "coordinates": plant.nq,
        "segment_joints": plant.model.nq,
        "segments": {info.name: info.segments for info in plant.links},
        "structure": "2 clamped-mass modes per link, default segments; measurement tip",
    }


def procedure(w_over_pi: float) -> dict[str, object]:
    """Wall time [s] and RHS evaluations of fig6a's whole procedure (two-stage compensation, three
    runs to rest) on the paper's model and on the converged plant, at w = w_over_pi pi."""
    out: dict[str, object] = {"w_over_pi": w_over_pi}
    for label, converged in (("paper", False), ("converged", True)):
        sc = Scenario.load("fig6a")
        sc = sc.on_converged_plant() if converged else sc
        data = copy.deepcopy(sc.data)
        data.setdefault("path", {})["w_over_pi"] = w_over_pi
        sc = Scenario(name=sc.name, data=data, source=sc.source)
        t0 = time.perf_counter()
        o = run(sc, check_static=False)
        wall = time.perf_counter() - t0
        evals = None if o.result is None else o.result.metadata["integrator"]["rhs_evaluations"]
        out[label] = {"status": str(o.status), "wall_s": wall, "final_run_rhs_evaluations": evals}
    out["wall_ratio"] = out["converged"]["wall_s"] / out["paper"]["wall_s"]  # type: ignore[index]
    return out
