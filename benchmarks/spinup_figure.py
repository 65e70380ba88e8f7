"""The spin-up maneuver's figure and table (docs/validation-open-plant.md, "Spin-up").

    python benchmarks/spinup_figure.py [--out docs/spinup.png] [--segments N ...]   (about 15 s)

Runs the library's spin-up (models/spinup_beam.urdf, ``PrescribedMotion`` through ``simulate``)
and the independent modal reference of tests/test_spinup.py (3 and 4 modes, with the centrifugal
stiffening; 3 modes without it), prints the page's table (peak hub-frame tip deflection, the
largest difference over the 25 s in % of the peak, the hub torque's agreement) and writes the
figure: the tip deflection of the library and the reference over time, and their difference.
The reference and the library run are the test file's own functions (one copy of each).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import single_thread  # noqa: F401  (one BLAS thread, before numpy is imported)

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

import numpy as np  # noqa: E402
from test_spinup import (  # noqa: E402
    DIVERGED,
    LENGTH,
    SPIN_RATE,
    inverse_dynamics_hub_torque,
    library_spinup,
    reference_hub_torque,
    spinup_reference,
)


def get_argument_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "spinup.png", help="the figure [png]")
    parser.add_argument(
        "--segments",
        type=int,
        nargs="*",
        default=[80, 160],
        help="library runs on these segment counts besides the URDF's own (default: 80 160)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = get_argument_parser().parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    three, four = spinup_reference(3), spinup_reference(4)
    soft = spinup_reference(3, stiffening=False)
    peak = float(np.abs(three.tip_deflection).max())  # [m]
    runs = {"URDF": library_spinup()}
    for n in args.segments:
        runs[str(n)] = library_spinup(segments=n)

    def at_peak(w: np.ndarray, t: np.ndarray) -> str:
        i = int(np.argmax(np.abs(w)))
        return f"{abs(w[i]):.5f} m at {t[i]:.2f} s"

    print(f"spin-up to {SPIN_RATE:g} rad/s, L = {LENGTH:g} m; differences: largest over 25 s, % of {peak:.4f} m")
    print("| model | peak abs(w(L)) | difference from the reference (3 modes, with G) |")
    print("|---|---|---|")
    for name, run in runs.items():
        link = run.robot.links[0]
        diff = np.abs(run.tip_deflection - three.tip_deflection).max() / peak
        label = f"library, 3 modes, {link.segments} segments" + (" (the URDF)" if name == "URDF" else "")
        print(f"| {label} | {at_peak(run.tip_deflection, run.result.t)} | {100 * diff:.3f} % |")
    print(f"| reference with G, 3 modes | {at_peak(three.tip_deflection, three.t)} | - |")
    diff4 = np.abs(four.tip_deflection - three.tip_deflection).max() / peak
    print(f"| reference with G, 4 modes | {at_peak(four.tip_deflection, four.t)} | {100 * diff4:.3f} % |")
    print(f"| reference without G, 3 modes | passes {DIVERGED:g} m at {soft.diverged_at:.2f} s | diverges |")

    base = runs["URDF"]
    tau = np.asarray(base.result.tau)[:, 0]
    inverse = inverse_dynamics_hub_torque(base.robot, base.result)
    second_order = reference_hub_torque(three)
    tau_peak = float(np.abs(inverse).max())
    print(f"hub torque: peak {tau_peak:.2f} N m; res.tau - inverse dynamics: {np.abs(tau - inverse).max():.2e} N m;")
    gap = 100 * np.abs(tau - second_order).max() / tau_peak
    print(f"  res.tau - the reference's second-order hub torque: {gap:.3f} % of the peak")

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.0, 5.6), sharex=True, height_ratios=(2.0, 1.0))
    top.plot(three.t, three.tip_deflection, color="0.2", lw=2.4, label="reference (3 modes, with G)")
    top.plot(
        base.result.t,
        base.tip_deflection,
        color="tab:orange",
        lw=1.2,
        ls="--",
        label=f"micromacro (3 modes, {base.robot.links[0].segments} segments)",
    )
    top.plot(soft.t, soft.tip_deflection, color="tab:red", lw=1.0, ls=":", label="reference without G (diverges)")
    top.set_ylim(-1.6 * peak, 0.4 * peak)
    top.set_ylabel("tip deflection w(L) in the hub frame [m]")
    top.axvline(15.0, color="0.7", lw=0.8)
    top.legend(loc="lower right", fontsize=8)
    top.set_title(f"Spin-up to {SPIN_RATE:g} rad/s in 15 s (L = {LENGTH:g} m, EI = 1.4e4 N m$^2$)", fontsize=10)
    for run in runs.values():
        label = f"micromacro, {run.robot.links[0].segments} segments"
        bottom.plot(run.result.t, 100 * (run.tip_deflection - three.tip_deflection) / peak, lw=1.0, label=label)
    four_minus_three = 100 * (four.tip_deflection - three.tip_deflection) / peak
    bottom.plot(four.t, four_minus_three, color="0.5", lw=0.8, label="reference, 4 modes")
    bottom.set_ylabel("minus reference (3 modes)\n[% of its peak]")
    bottom.set_xlabel("t [s]")
    bottom.legend(loc="upper right", fontsize=7, ncols=2)
    bottom.axvline(15.0, color="0.7", lw=0.8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
