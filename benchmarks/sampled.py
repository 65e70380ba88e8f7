"""The cost of sampled-data control (issue 13): a sampled fig6a run at 1 kHz against the continuous
run, in the same process.

With the paper's gains fig6a's loop needs about 10 kHz (its fastest pole at rest is about
-1.3e4 1/s; ``python -m micromacro.studies.rates fig6a``): at 1 kHz it diverges within a few
milliseconds, and that run's cost is the cost until divergence. The run that holds at 1 kHz adds
5 kg m^2 of rotor inertia (``armature``) on every rigid joint of plant and model (fastest pole
about -3e2 1/s), with the G2 of the paper's fig6a (the rotor inertia does not change the static
loads G compensates).
"""

from __future__ import annotations

import time

import numpy as np

from micromacro.control.controller import ConstraintController
from micromacro.exceptions import Diverged
from micromacro.simulation.integrate import simulate
from micromacro.studies.scenarios import Scenario

RATE = 1000.0  # [Hz]
ARMATURE = 5.0  # [kg m^2] per rigid joint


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
    the rotor inertia that holds at 1 kHz and with the paper's (cost until divergence)."""
    out: dict[str, object] = {"rate_hz": RATE, "span_s": span, "armature_kg_m2": ARMATURE}
    for key, values in (("armature", {"armature": ARMATURE}), ("paper_gains", {})):
        sc = Scenario.load("fig6a")
        plant, nominal, ctrl = (sc.with_values(values) if values else sc).build()
        ctrl = ctrl.with_G(g2)
        sampled = ConstraintController(nominal, ctrl.path, ctrl.config.replace(rate_hz=RATE), reference=ctrl.reference)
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
