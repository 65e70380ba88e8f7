"""Regenerate every figure and every computed number of the README and the docs.

    python docs/regenerate.py [--skip-sweep] [--skip-viewer] [--work DIR [--reuse]]

1. ``micromacro reproduce --json`` (every shipped paper case) into ``WORK/results``;
2. the cases table and the compensation ratios: ``docs/_generated/cases.md`` (included by
   docs/paper.md) and the README between ``<!-- cases-table:start -->`` and ``<!-- cases-table:end -->``;
3. ``micromacro figures`` (Figs. 4, 5, 6 overlaid per pair): ``docs/overlay-a.png``, ``docs/overlay-b.png``;
4. the viewer screenshot ``docs/viewer.png`` (``micromacro view --html`` and headless chromium);
5. the shipped study ``micromacro sweep fig6a ... --out docs/sweep-fig6a`` and its status counts
   ``docs/_generated/sweep-fig6a.md`` (included by docs/guides/sweep.md).

It prints how long each step took. Not regenerated here: the benchmark tables
(docs/benchmarks.md: ``python benchmarks/run.py``; timings of a shared machine, summarised over
several runs there) and the sweep benchmark.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
GENERATED = DOCS / "_generated"
PAIRS = {"a": "payload", "b": "length"}
WHAT = {  # the short description of each case in the table
    "nominal": "exact model, gravity",
    "fig3a": "payload 13 kg vs 10, no gravity, w = 0.5 pi",
    "fig3b": "link 1 1.05 m vs 1.00, no gravity, w = 0.5 pi",
    "fig3-paper-speed": "fig3a at the paper's w = pi",
    "fig4a": "payload, gravity, no compensation",
    "fig4b": "length, gravity, no compensation",
    "fig5a": "payload, G = M' kp delta_st (18)",
    "fig5b": "length, G from delta_st",
    "fig6a": "payload, G = M' kp (delta_st + delta_ss) (19)",
    "fig6b": "length, G from delta_st and delta_ss",
}
SWEEP = ["fig6a", "--vary", "payload_mass=10:20:11", "--vary", "link1_length=0.95:1.10:7"]


def micromacro(*args: str, cwd: Path = REPO) -> str:
    out = subprocess.run([sys.executable, "-m", "micromacro", *args], cwd=cwd, capture_output=True, text=True)
    if out.returncode not in (0, 1):  # 1: a case ended other than expected (reported in the table)
        sys.exit(f"micromacro {' '.join(args)} failed:\n{out.stderr}")
    return out.stdout


def fmt(v: object, spec: str = ".2e") -> str:
    return format(v, spec) if isinstance(v, float) else ""


def cases_table(report: dict[str, dict[str, object]]) -> str:
    rows = [
        "| case | what | status | peak error [m] | final error [m] | peak macro-tip deviation [m] | delta_st [m] "
        "| delta_ss [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, e in report.items():
        status = str(e["status"])
        if status != "ok":
            status = f"**{status}**" + (" (expected)" if name == "fig3-paper-speed" else "")
        final = fmt(e.get("final_error_m"))
        if isinstance(e.get("final_error_m"), float) and e["final_error_m"] < 1e-12:
            final += " (round-off)"
        rows.append(
            f"| {name} | {WHAT.get(name, '')} | {status} | {fmt(e.get('peak_error_m'))} | {final} | "
            f"{fmt(e.get('peak_macro_deviation_m'), '.3f')} | {fmt(e.get('delta_st_m'))} | {fmt(e.get('delta_ss_m'))} |"
        )
    return "\n".join(rows)


def ratios(report: dict[str, dict[str, object]]) -> str:
    def final(case: str) -> float:
        return float(report[case]["final_error_m"])  # type: ignore[arg-type]

    five = [100 * final(f"fig5{p}") / final(f"fig4{p}") for p in PAIRS]
    six = [100 * final(f"fig6{p}") / final(f"fig4{p}") for p in PAIRS]
    mismatch = max(float(e.get("rest_mismatch_m") or 0.0) for e in report.values() if e.get("rest_mismatch_m"))
    return (
        f"Fig. 5 leaves {five[0]:.2g} % (a) and {five[1]:.2g} % (b) of Fig. 4's rest error; Fig. 6 leaves "
        f"{six[0]:.2g} % and {six[1]:.2g} %. The simulated rest state agrees with the closed loop's static "
        f"equilibrium (a nonlinear solve) to {mismatch:.1e} m or better in every case (`rest_mismatch_m`)."
    )


def replace_between(path: Path, name: str, text: str) -> None:
    src = path.read_text()
    pattern = re.compile(rf"(<!-- {name}:start -->\n).*?(\n<!-- {name}:end -->)", re.S)
    if not pattern.search(src):
        sys.exit(f"{path}: no <!-- {name}:start --> ... <!-- {name}:end --> markers")
    path.write_text(pattern.sub(lambda m: m.group(1) + text + m.group(2), src))


def step(name: str, t0: float) -> float:
    now = time.perf_counter()
    print(f"{name}: {now - t0:.0f} s", flush=True)
    return now


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-sweep", action="store_true", help="keep docs/sweep-fig6a as it is")
    ap.add_argument("--skip-viewer", action="store_true", help="keep docs/viewer.png as it is")
    ap.add_argument("--work", help="working directory for the results (default: a temporary one)")
    ap.add_argument("--reuse", action="store_true", help="reuse WORK/reproduce.json and WORK/results of a previous run")
    args = ap.parse_args()
    start = t0 = time.perf_counter()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="micromacro-docs-"))
    results = work / "results"
    saved = work / "reproduce.json"
    if args.reuse and saved.is_file() and (results / "fig6b.npz").is_file():
        text = saved.read_text()
        print(f"reproduce: reusing {saved}")
    else:
        text = micromacro("reproduce", "--out", str(results), "--json")
        saved.write_text(text)
    cases = json.loads(text)["cases"]
    report = {name: cases[name] for name in [*WHAT, *sorted(set(cases) - set(WHAT))] if name in cases}
    t0 = step("reproduce (every paper case)", t0)
    GENERATED.mkdir(exist_ok=True)
    table = cases_table(report)
    (GENERATED / "cases.md").write_text(
        "<!-- generated by python docs/regenerate.py: do not edit -->\n" + table + "\n\n" + ratios(report) + "\n"
    )
    replace_between(REPO / "README.md", "cases-table", table)
    micromacro("figures", "--results", str(results), "--out", str(DOCS))
    t0 = step("tables and overlay figures", t0)
    if not args.skip_viewer:
        chromium = shutil.which("chromium") or shutil.which("chromium-browser")
        if chromium is None:
            print("viewer screenshot skipped: no chromium on PATH")
        else:
            page = work / "fig3a.html"
            micromacro("view", str(results / "fig3a.npz"), "--html", str(page), "--force")
            subprocess.run(
                [chromium, "--headless", "--no-sandbox", "--window-size=1280,800", "--virtual-time-budget=1500",
                 f"--screenshot={DOCS / 'viewer.png'}", page.as_uri()],
                check=True, capture_output=True,
            )  # fmt: skip
            t0 = step("viewer screenshot", t0)
    if not args.skip_sweep:
        out = DOCS / "sweep-fig6a"
        shutil.rmtree(out, ignore_errors=True)
        summary = json.loads(micromacro("sweep", *SWEEP, "--out", str(out), "--json"))
        shutil.rmtree(out / "checkpoints", ignore_errors=True)  # the table holds every point
        counts = ", ".join(f"{n} {s}" for s, n in sorted(summary["statuses"].items(), key=lambda kv: -kv[1]))
        (GENERATED / "sweep-fig6a.md").write_text(
            "<!-- generated by python docs/regenerate.py: do not edit -->\n"
            f"{summary['points']} points: {counts}; worst final error of the ok points "
            f"{summary['worst_final_error_m']:.1e} m, median {summary['median_final_error_m']:.1e} m.\n"
        )
        t0 = step("sweep fig6a (77 points)", t0)
    print(f"total: {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
