"""The benchmarked closed loop: fig6a with its two-stage gravity compensation (G2), and timing helpers.

G2 comes from the closed loop's static equilibria at the final point (eqs. 18-19 with delta_st and
delta_ss of the direct nonlinear solve, :func:`micromacro.simulation.closed_loop_equilibrium`), which
the compensation procedure's runs to rest must agree with: the same loop as fig6a's compensated
run, without its three minute-long simulations.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import platform
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy

from micromacro.control.controller import ConstraintController
from micromacro.model.robot import FlexibleRobot
from micromacro.simulation.equilibrium import closed_loop_equilibrium
from micromacro.simulation.integrate import simulate
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario

CASE = "fig6a"


@dataclass
class Fig6a:
    plant: FlexibleRobot
    nominal: FlexibleRobot
    controller: ConstraintController  # with G = G2
    G2: np.ndarray
    loop: ClosedLoop
    states: list[tuple[float, np.ndarray]]  # (t, x) along the compensated motion


def compensation_terms(plant: FlexibleRobot, controller: ConstraintController) -> np.ndarray:
    """G2 = G1 + M' kp delta_ss with G1 = M' kp delta_st (18), (19), from static equilibria."""
    base = controller.with_G(np.zeros(controller.p))
    kp = controller.gains.kp
    q_st, delta_st = closed_loop_equilibrium(plant, base)
    g1 = base.effective_inertia(q_st) @ (kp * delta_st)
    q_ss, delta_ss = closed_loop_equilibrium(plant, base.with_G(g1), q_guess=q_st)
    return g1 + base.effective_inertia(q_ss) @ (kp * delta_ss)


def fig6a(n_states: int = 120, t_states: float = 8.0) -> Fig6a:
    """The compensated fig6a loop and ``n_states`` states of its motion on [0, t_states] s."""
    plant, nominal, controller = Scenario.load(CASE).build()
    g2 = compensation_terms(plant, controller)
    ctrl = controller.with_G(g2)
    res = simulate(plant, ctrl, t_final=t_states, output_dt=t_states / n_states)
    states = [(float(t), np.concatenate([q, v])) for t, q, v in zip(res.t[1:], res.q[1:], res.v[1:], strict=True)]
    return Fig6a(plant, nominal, ctrl, g2, ClosedLoop(plant, ctrl, ctrl.path), states)


def interleaved_medians(calls: dict[str, Callable[[int], object]], n_items: int, rounds: int) -> dict[str, float]:
    """Median wall time [us] of each ``call(i)``, i over the items, the calls interleaved item by item
    (so that a load change on the machine hits all of them alike)."""
    clock = time.perf_counter_ns
    samples: dict[str, list[int]] = {k: [] for k in calls}
    for _ in range(rounds):
        for i in range(n_items):
            for name, call in calls.items():
                t0 = clock()
                call(i)
                samples[name].append(clock() - t0)
    return {k: float(np.median(v)) / 1e3 for k, v in samples.items()}


def machine() -> dict[str, object]:
    import os

    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average_1min": os.getloadavg()[0],
    }
