"""The convergence tables of docs/converged-plant.md (issue 12, items 1-2):

    python benchmarks/convergence_tables.py

1. the default segment count: a cantilever (L = 1 m, rho A = 2 kg/m, EI = 100 N m^2) with a tip
   mass of ratio mu, k clamped-mass modes at the default segments: the worst frequency error of
   modes 1..k against the exact Euler-Bernoulli roots (micromacro.model.modes.frequency_parameters,
   held to 1e-8 against mpmath by tests/test_modes.py);
2. the paper arm (joints at 0.3, 0.9, 0.2, 0.3 rad, gravity on): static end-effector sag and the
   first locked frequency by shape and modes, against 3 clamped-mass modes on 64 segments.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from conftest import PAPER_URDF, cantilever_urdf  # noqa: E402

import micromacro as mm  # noqa: E402
from micromacro.model.modes import TipBody, frequency_parameters  # noqa: E402

Q = np.array([0.3, 0.9, 0.2, 0.3])  # [rad]


def segments_table() -> list[str]:
    rows = ["| tip mass ratio | modes | default segments | worst frequency error of modes 1..k |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as d:
        for mu in (0.0, 1.0, 5.0):
            path = Path(d) / "c.urdf"
            path.write_text(cantilever_urdf(tip_mass=2.0 * mu).replace(' segments="8"', ""))
            for k in (1, 2, 3, 5, 10):
                robot = mm.load_robot(path, modes=k, shape="clamped-mass")
                exact = (
                    frequency_parameters(k, 1.0, 2.0, TipBody(mass=2.0 * mu)) ** 2 * np.sqrt(100.0 / 2.0) / (2 * np.pi)
                )
                f = robot.natural_frequencies(robot.neutral())
                err = np.abs(f / exact - 1.0).max()
                rows.append(f"| {mu:g} | {k} | {robot.links[0].segments} | {100 * err:.3f} % |")
    return rows


def sag_table() -> list[str]:
    paper = mm.load_robot(PAPER_URDF)

    def measure(robot: mm.FlexibleRobot) -> tuple[float, float]:
        q = np.concatenate([Q, np.zeros(robot.n_elastic)])
        qs = robot.static_equilibrium(q)
        sag = float(np.linalg.norm(robot.end_effector_position(qs) - robot.end_effector_position(q)))
        return sag, float(robot.natural_frequencies(qs)[0])

    ref_sag, ref_f = measure(paper.with_structure(modes=3, shape="clamped-mass", segments=64))
    rows = [
        f"reference: 3 clamped-mass modes, 64 segments: sag {1e3 * ref_sag:.2f} mm, first frequency {ref_f:.4f} Hz",
        "",
        "| model | segments (link1, link2) | static sag error | first frequency error |",
        "|---|---|---|---|",
    ]
    models = [("paper: 1 clamped-free (8 segments)", paper)]
    models += [(f"{k} clamped-free", paper.with_structure(modes=k)) for k in (2, 3, 5)]
    models += [(f"{k} clamped-mass", paper.with_structure(modes=k, shape="clamped-mass")) for k in (1, 2, 3)]
    models += [("converged plant (FlexibleRobot.converged)", paper.converged())]
    for label, robot in models:
        sag, f = measure(robot)
        segs = ", ".join(str(i.segments) for i in robot.links)
        rows.append(f"| {label} | {segs} | {100 * (sag / ref_sag - 1):+.2f} % | {100 * (f / ref_f - 1):+.2f} % |")
    return rows


if __name__ == "__main__":
    print("\n".join(segments_table()))
    print()
    print("\n".join(sag_table()))
