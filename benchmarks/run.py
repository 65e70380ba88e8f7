"""Closed-loop performance benchmarks (run on demand; not part of the test suite).

    python benchmarks/run.py [--quick] [--json]

Prints a table; with --json, one JSON object instead (keys: rhs_us, floor_us, overhead_ratio,
rhs_per_sim_s, realtime_factor, integration_overhead_ratio, jacobian_cost_rhs, integration_floor,
sampled_1khz, scaling, peer, converged_plant, converged_procedure, machine, ...).
``integration_overhead_ratio``, ``jacobian_cost_rhs`` and ``realtime_factor`` hold the paper model and
the converged plant (benchmarks/floor.py), the library's defaults ("after") beside scipy's Radau with
difference Jacobians ("before", in ``integration_floor``) from the same run. The case is fig6a's compensated loop
(G2). ``--quick`` times fewer rounds, integrates a shorter span and scales over fewer models.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import converged
import floor
import integrators
import rhs_cost
import sampled
from fixtures import fig6a, machine

SEGMENTS = [4, 8, 16, 32, 64]
MODES = [1, 2, 3, 5]
CONVERGED_SPAN = 10.0  # [s] of fig6a's first (G = 0) run on both plants: the motion and 5 s of settling


def run(quick: bool) -> dict[str, object]:
    start = time.perf_counter()
    fx = fig6a()
    out: dict[str, object] = {"case": "fig6a (G2-compensated)", "quick": quick, "G2": fx.G2.tolist()}
    out.update(rhs_cost.rhs_and_floor(fx, rounds=10 if quick else 100))
    try:
        import mujoco_peer

        out["peer"] = mujoco_peer.peer(fx, rounds=5 if quick else 50)
    except ImportError as e:  # MuJoCo is the optional 'bench' extra
        out["peer"] = {"error": f"MuJoCo not installed ({e}): pip install -e .[bench]"}
    study = integrators.rhs_per_sim_s(fx, span=1.0 if quick else 2.5)
    out["rhs_per_sim_s"] = {m: r["rhs_per_sim_s"] for m, r in study["methods"].items()}  # type: ignore[union-attr]
    out["integrators"] = study
    out["realtime"] = integrators.realtime_factor(fx)
    fl = floor.integration_floor(fx, quick)
    out["integration_floor"] = fl
    for key in ("integration_overhead_ratio", "jacobian_cost_rhs", "realtime_factor"):
        out[key] = fl[key]
    out["sampled_1khz"] = sampled.sampled_cost(fx.G2, span=1.0 if quick else 5.0)
    if quick:
        out["scaling"] = rhs_cost.scaling(fx, SEGMENTS, [1], rounds=2) + rhs_cost.scaling(fx, [8], MODES[1:], rounds=2)
    else:
        out["scaling"] = rhs_cost.scaling(fx, SEGMENTS, MODES, rounds=15)
    out["converged_plant"] = converged.converged_rhs(fx, rounds=10 if quick else 100)
    out["converged_procedure"] = converged.procedure(CONVERGED_SPAN)
    out["machine"] = machine()
    out["command"] = "python benchmarks/run.py" + (" --quick" if quick else "")
    out["wall_s"] = time.perf_counter() - start
    return out


def _f(x: object, fmt: str = ".1f") -> str:
    return "-" if x is None else format(x, fmt)  # type: ignore[arg-type]


def table(r: dict) -> str:
    lines = [f"closed-loop benchmarks: {r['case']}   ({r['command']}, {r['wall_s']:.0f} s)", ""]
    lines += [
        "one right-hand side (plant + controller), median over the motion",
        f"  rhs_us          {r['rhs_us']:8.1f} us   ({r['coordinates']} coordinates, "
        f"{r['segment_joints']} segment joints)",
        f"  floor_us        {r['floor_us']:8.1f} us   (its Pinocchio calls alone, back to back)",
        f"  overhead_ratio  {r['overhead_ratio']:8.2f}",
    ]
    peer = r["peer"]
    if "error" in peer:
        lines.append(f"  MuJoCo peer: {peer['error']}")
    else:
        lines += [
            f"  MuJoCo loop     {peer['rhs_us']:8.1f} us   (mj_forward; ratio MuJoCo / ours {peer['ratio']:.2f})",
            f"  MuJoCo stages   {peer['stages']['rhs_us']:8.1f} us   "
            f"(stage by stage; ratio {peer['stages']['ratio']:.2f})",
            f"  |P^T M_mj P - M| / |M| = {peer['mass_matrix_rel_diff']:.1e}, "
            f"h: {peer['nonlinear_effects_rel_diff']:.1e}, right-hand side: {peer['rhs_rel_diff']:.1e}",
        ]
    st = r["integrators"]
    lines += [
        "",
        f"integrators: first {st['span_s']} s of the motion, end-effector within {st['accuracy_m']:.0e} m of "
        f"{st['reference']['method']} rtol {st['reference']['rtol']:.0e}",
        f"  {'method':8s} {'rtol':>8s} {'error [m]':>10s} {'RHS / sim s':>12s} {'sim s / wall s':>15s}",
    ]
    for m, row in st["methods"].items():
        lines.append(
            f"  {m:8s} {_f(row.get('rtol'), '.1e'):>8s} {_f(row.get('ee_error_m'), '.1e'):>10s} "
            f"{_f(row.get('rhs_per_sim_s'), '.0f'):>12s} {_f(row.get('sim_s_per_wall_s'), '.2f'):>15s}"
        )
    d = st["library_default_setting"]
    lines.append(
        f"  best: {st['best']}; library default: {st['library_default']} "
        f"({_f(st['default_vs_best'], '.2f')} x the best's evaluations); at its default rtol {d['rtol']:.0e}, "
        f"atol {d['atol']}: error {d['ee_error_m']:.1e} m, {d['rhs_per_sim_s']:.0f} RHS / sim s"
    )
    rt = r["realtime"]
    lines += [
        "",
        f"realtime factor (fig6a G2, {rt['method']} rtol {rt['rtol']}, {rt['sim_s']:.0f} s): "
        f"{rt['realtime_factor']:.1f} simulated s per wall s ({rt['integration_realtime_factor']:.1f} for the "
        f"integration alone, {rt['rhs_evaluations']} evaluations)",
        "",
    ]
    fl = r["integration_floor"]
    lines.append(
        "the whole run against its floor: wall / (its evaluations x rhs_us); after = the defaults "
        f"({fl['after']['method']}, {fl['after']['jacobian']} Jacobian), before = {fl['before']['method']}, "
        f"{fl['before']['jacobian']}"
    )
    lines.append(
        f"  {'case':16s} {'coords':>6s} {'rhs_us':>7s} {'ratio before':>13s} {'ratio after':>12s} "
        f"{'realtime before':>16s} {'realtime after':>15s} {'Jacobian [RHS] diff/struct':>27s}"
    )
    for name, c in fl["cases"].items():
        lines.append(
            f"  {name:16s} {c['coordinates']:6d} {c['rhs_us']:7.1f} {c['before']['integration_overhead_ratio']:13.2f} "
            f"{c['after']['integration_overhead_ratio']:12.2f} {c['before']['realtime_factor']:16.1f} "
            f"{c['after']['realtime_factor']:15.1f} "
            f"{c['differences_jacobian_cost_rhs']:13.1f} / {c['jacobian_cost_rhs']:.1f}"
        )
    lines.append(
        "  Jacobians against central differences (largest entry difference / largest entry): "
        + ", ".join(
            f"{name} structured {c['jacobian_error']['structured']:.1e}, differences "
            f"{c['jacobian_error']['differences']:.1e}"
            for name, c in fl["cases"].items()
        )
    )
    lines.append("")
    sm = r["sampled_1khz"]
    arm, paper = sm["armature"], sm["paper_gains"]
    div = paper["sampled"]["diverged_at_s"]
    lines += [
        f"sampled-data control at {sm['rate_hz']:.0f} Hz, fig6a G2, first {sm['span_s']:g} s of the motion:",
        f"  armature {sm['armature_kg_m2']:g} kg m^2: continuous {arm['continuous']['wall_s']:.2f} s, sampled "
        f"{arm['sampled']['wall_s']:.2f} s ({arm['cost_ratio']:.1f} x, {arm['us_per_sample']:.0f} us per sample); "
        f"peak error {_f(arm['continuous']['peak_error_m'], '.2e')} / {_f(arm['sampled']['peak_error_m'], '.2e')} m",
        f"  paper gains: continuous {paper['continuous']['wall_s']:.2f} s, sampled "
        + (
            f"diverged at t = {div:.4f} s after {paper['sampled']['wall_s']:.2f} s"
            if div is not None
            else f"{paper['sampled']['wall_s']:.2f} s ({paper['cost_ratio']:.1f} x)"
        ),
        "",
        "scaling: rhs_us (overhead ratio) by segments per link x modes per link",
    ]
    modes = sorted({row["modes"] for row in r["scaling"]})
    segs = sorted({row["segments"] for row in r["scaling"]})
    lines.append("  segments " + "".join(f"{f'{k} mode' + ('s' if k > 1 else ''):>18s}" for k in modes))
    cells = {(row["segments"], row["modes"]): row for row in r["scaling"]}
    for s in segs:
        row_txt = f"  {s:8d} "
        for k in modes:
            c = cells.get((s, k))
            txt = "-" if not c or c.get("rhs_us") is None else f"{c['rhs_us']:.1f} ({c['overhead_ratio']:.2f})"
            row_txt += f"{txt:>18s}"
        lines.append(row_txt)
    c, cp = r["converged_plant"], r["converged_procedure"]
    lines += [
        "",
        f"converged plant ({c['structure']}; {c['coordinates']} coordinates, {c['segment_joints']} segment joints)",
        f"  rhs_us          {c['rhs_us']:8.1f} us   ({c['rhs_ratio_to_paper']:.2f} x the paper plant's "
        f"{c['paper_rhs_us']:.1f} us)",
        f"  floor_us        {c['floor_us']:8.1f} us",
        f"  overhead_ratio  {c['overhead_ratio']:8.2f}",
        f"  fig6a G = 0 run, first {cp['t_final_s']:g} s: paper {cp['paper']['wall_s']:.1f} s "
        f"({cp['paper']['rhs_evaluations']} RHS), converged {cp['converged']['wall_s']:.1f} s "
        f"({cp['converged']['rhs_evaluations']} RHS): {cp['wall_ratio']:.2f} x (integration alone "
        f"{cp['integration_wall_ratio']:.2f} x)",
    ]
    m = r["machine"]
    lines += [
        "",
        f"machine: {m['cpu']}, {m['cores']} cores, load {m['load_average_1min']:.1f}; Python {m['python']}, "
        f"numpy {m['numpy']}, scipy {m['scipy']}, Pinocchio {m['pinocchio']}, "
        f"OPENBLAS_NUM_THREADS={m['OPENBLAS_NUM_THREADS']}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds, a shorter span, fewer models (< 1 min)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    result = run(args.quick)
    print(json.dumps(result, indent=1) if args.json else table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
