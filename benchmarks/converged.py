"""The converged plant's cost (issue 12): one right-hand side with the plant on
:meth:`~micromacro.model.robot.FlexibleRobot.converged` (two clamped-mass modes per link, the
default segments) under fig6a's compensated controller (the paper's 1-mode model, G2), against its
Pinocchio floor; and fig6a's first (uncompensated) run on the converged plant against the paper's
model."""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import time

import numpy as np
from fixtures import Fig6a, interleaved_medians
from rhs_cost import floor_call

from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario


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


def procedure(t_final: float) -> dict[str, object]:
    """Wall time [s] and right-hand-side evaluations of fig6a's first run (G = 0: the procedure's
    uncompensated stage, from the rest state at t = 0 to ``t_final`` [s], Radau at the library's
    tolerances) on the paper's model and on the converged plant. (The compensated runs do not hold
    on the converged plant: they leave the micro arm's reach, docs/converged-plant.md.)"""
    from micromacro.simulation.integrate import simulate

    out: dict[str, object] = {"t_final_s": t_final, "G": "0 (the procedure's first, uncompensated run)"}
    plant, _, controller = Scenario.load("fig6a").build()
    for label, robot in (("paper", plant), ("converged", plant.converged())):
        t0 = time.perf_counter()
        res = simulate(robot, controller, t_final=t_final, output_dt=0.05)
        wall = time.perf_counter() - t0
        out[label] = {
            "wall_s": wall,
            "integration_wall_s": res.metadata["wall_s"],
            "rhs_evaluations": res.metadata["integrator"]["rhs_evaluations"],
            "peak_error_m": float(np.abs(res.delta).max()),
        }
    out["wall_ratio"] = out["converged"]["wall_s"] / out["paper"]["wall_s"]  # type: ignore[index]
    out["integration_wall_ratio"] = out["converged"]["integration_wall_s"] / out["paper"]["integration_wall_s"]  # type: ignore[index]
    return out
