"""Parameter sweeps on Dask (micromacro.studies.sweep, ``micromacro sweep``).

The closed-loop tests use a cheap copy of fig3a (2 s of settling, rest at 1e-2 rad/s): one point
takes about 2 s; points with a short motion time leave the micro arm's reach within 0.2 s.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import micromacro as mm
from micromacro import cli
from micromacro.studies.scenarios import Outcome, Scenario
from micromacro.studies.scenarios import run as run_scenario

sw = importlib.import_module("micromacro.studies.sweep")  # the package; ``micromacro.sweep`` is the function
sw_worker = importlib.import_module("micromacro.studies.sweep.worker")  # where run_point looks up _run_scenario
REPO = Path(__file__).resolve().parents[1]
METRIC_COLUMNS = list(sw.METRICS)
QUIET = {"silence_logs": 40, "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}}  # no dashboard, no port 8787


@pytest.fixture(scope="module")
def cheap(tmp_path_factory) -> Path:
    """fig3a with a short settling time and a loose rest test (about 2 s a point)."""
    text = (REPO / "models" / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{REPO / "models" / "micro_macro_4link.urdf"}"')
    text = text.replace("settle = 15.0", "settle = 2.0").replace("velocity = 1e-6", "velocity = 1e-2")
    assert "settle = 2.0" in text and "velocity = 1e-2" in text and "w_over_pi = 0.5" in text
    path = tmp_path_factory.mktemp("scenario") / "cheap.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def client2():
    """A LocalCluster of two process workers, one thread each (as ``micromacro sweep`` makes)."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, **QUIET) as cluster,
        Client(cluster, set_as_default=False) as client,
    ):
        yield client


@pytest.fixture
def inproc():
    """An in-process cluster (one thread): the tests' replacements of the point runner apply."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, **QUIET) as cluster,
        Client(cluster, set_as_default=False) as client,
    ):
        yield client


def fake_run(sc: Scenario) -> Outcome:
    """A stand-in for scenarios.run: metrics from the scenario's values, instantly."""
    m = float(sc.data["plant"].get("payload_mass", 10.0))  # type: ignore[union-attr]
    k = float(sc.data["controller"].get("kp", 100.0))  # type: ignore[union-attr]
    if m > 18.5:
        return Outcome(sc.name, "diverged", "the integration diverged (fake)")
    summary = {"peak_error_m": 1e-3 * m, "final_error_m": 1e-6 * m**2 / k, "wall_s": 0.0}
    return Outcome(sc.name, "ok", "", None, summary, {}, 0.0)


def cli_error(argv: list[str], capsys) -> str:
    """Run the CLI expecting bad input: exit status 2 and one line on stderr; returns it."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("micromacro sweep: error: "), err
    return err


def same_table(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Equal tables, bitwise (NaN == NaN), apart from the wall times."""
    cols = [c for c in a.columns if c != "wall_s"]
    assert list(a.columns) == list(b.columns)
    for c in cols:
        if a[c].dtype == "float64":
            assert np.array_equal(a[c].to_numpy(), b[c].to_numpy(), equal_nan=True), c
        else:
            assert a[c].tolist() == b[c].tolist(), c


# ------------------------------------------------------------------------------- the closed loop
@pytest.mark.slow
def test_sweep_equals_serial_runs_bitwise_on_2_and_1_workers(cheap, client2, tmp_path):
    vary = {"payload_mass": (12.0, 14.0, 2), "link1_length": (0.98, 1.02, 2)}
    client2.run(sw.reset_worker_stats)
    two = mm.sweep(str(cheap), vary, client=client2, out=tmp_path / "two")
    assert two.summary["points"] == 4 and two.summary["done"] == 4 and two.summary["failed"] == 0
    # the serial reference: scenarios.run, one point after the other, each from scratch
    base = Scenario.load(str(cheap))
    for row in two.table.itertuples():
        o = run_scenario(base.with_values({"payload_mass": row.payload_mass, "link1_length": row.link1_length}))
        assert o.status == row.status == "ok"
        for m in METRIC_COLUMNS:
            got = getattr(row, m)
            want = o.summary.get(m, math.nan)
            assert (math.isnan(got) and math.isnan(want)) or got == want, (m, got, want)
    # the robot models were built once per worker, not once per point: the nominal robot and
    # the controller once per worker that ran points; the plant (another robot at each point) 4 times
    stats = list(client2.run(sw.worker_stats).values())
    assert sum(s["points"] for s in stats) == 4
    for s in stats:
        assert s["nominal"] == (1 if s["points"] else 0), stats
        assert s["controller"] == (1 if s["points"] else 0), stats
        assert s["env"]["OPENBLAS_NUM_THREADS"] == "1"
    assert sum(s["plant"] for s in stats) == 4
    b = two.summary["model_builds"]
    assert b["points"] == 4 and b["plant"] == 4 and b["nominal"] == b["controller"] == b["workers"] <= 2
    # the same table on one worker (a LocalCluster made by sweep itself)
    one = mm.sweep(str(cheap), vary, workers=1, out=tmp_path / "one")
    same_table(one.table, two.table)
    assert one.summary["model_builds"] == {"workers": 1, "nominal": 1, "plant": 4, "controller": 1, "points": 4}
    same_table(pd.read_parquet(tmp_path / "two" / "sweep.parquet"), two.table)


def test_failed_points_are_rows_with_their_status(cheap, client2, tmp_path):
    # w = pi / motion_time: at 0.5 s the loop diverges, at 1 s the micro arm leaves its reach
    res = mm.sweep(str(cheap), {"motion_time": (0.5, 2.0, 4)}, client=client2, out=tmp_path / "s")
    t = res.table
    assert t["point"].tolist() == [0, 1, 2, 3]
    assert t["motion_time"].tolist() == [0.5, 1.0, 1.5, 2.0]
    status = dict(zip(t["motion_time"], t["status"], strict=True))
    assert status[1.0] == "out-of-reach" and status[0.5] in ("diverged", "out-of-reach")
    assert status[2.0] == "ok"
    failed = t[t["status"] != "ok"]
    assert failed["final_error_m"].isna().all() and (failed["message"].str.len() > 0).all()
    assert "reach" in t.loc[t["motion_time"] == 1.0, "message"].iloc[0]
    assert res.summary["failed"] == len(failed) >= 2
    assert np.isfinite(t.loc[t["motion_time"] == 2.0, "final_error_m"].iloc[0])
    png = tmp_path / "s" / "sweep.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _crash_once(marker: str) -> None:
    """Installed on every worker: the first point to start (on any worker) kills its worker."""
    from micromacro.studies.scenarios import run

    s = importlib.import_module("micromacro.studies.sweep.worker")

    def crashing(sc):  # type: ignore[no-untyped-def]
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return run(sc)
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        os._exit(1)

    s._run_scenario = crashing


def _uncrash() -> None:
    """Undo _crash_once on a worker (one restarted after the crash may not have the module yet)."""
    worker = sys.modules.get("micromacro.studies.sweep.worker")
    if worker is not None:
        worker._run_scenario = None


def test_point_of_a_dead_worker_is_retried(cheap, client2, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    marker = tmp_path / "crashed"
    client2.run(_crash_once, str(marker))
    try:
        vary = {"payload_mass": (12.0, 14.0, 3), "motion_time": (1.0, 1.0, 1)}  # out of reach at 0.2 s
        res = mm.sweep(str(cheap), vary, client=client2, out=tmp_path / "s")
    finally:
        client2.run(_uncrash)
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists()  # a worker died while running a point
    t = res.table
    assert t["status"].tolist() == ["out-of-reach"] * 3, t["message"].tolist()
    assert len(list((tmp_path / "s" / "checkpoints").glob("point-*.json"))) == 3
    base = Scenario.load(str(cheap))
    for row in t.itertuples():
        o = run_scenario(base.with_values({"payload_mass": row.payload_mass, "motion_time": 1.0}))
        assert o.message == row.message


def _children(pid: int) -> list[int]:
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_table(cheap, client2, tmp_path, capsys):
    import psutil

    out = tmp_path / "killed"
    args = ["sweep", str(cheap), "--vary", "payload_mass=11:15:6", "--out", str(out), "--json"]
    log = tmp_path / "stderr.txt"
    with log.open("wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "micromacro", *args, "--workers", "2"], stdout=subprocess.DEVNULL, stderr=stderr
        )
    ck = out / "checkpoints"
    deadline = time.monotonic() + 150
    children: list[int] = []
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            children = _children(proc.pid) or children
            if len(list(ck.glob("point-*.json"))) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    # its workers exit with it (their parent is gone)
    procs = []
    for pid in children:
        try:
            procs.append(psutil.Process(pid))
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=30)
    for p in alive:
        p.kill()
    assert not alive, f"orphaned workers {alive}"
    done_before = {int(p.stem.split("-")[1]) for p in ck.glob("point-*.json")}
    assert 2 <= len(done_before) < 6
    assert not (out / "sweep.parquet").exists()
    # the same command without --resume is refused, with --resume it runs only the missing points
    err = cli_error(args, capsys)
    assert "use --resume" in err
    mtimes = {p.name: p.stat().st_mtime_ns for p in ck.glob("point-*.json")}
    assert cli.main([*args, "--resume", "--workers", "2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == summary["done"] == 6 and summary["failed"] == 0
    assert summary["resumed"] == len(done_before) and summary["ran"] == 6 - len(done_before)
    assert {p.name: p.stat().st_mtime_ns for p in ck.glob("point-*.json") if p.name in mtimes} == mtimes
    resumed = pd.read_parquet(out / "sweep.parquet")
    assert resumed["point"].tolist() == list(range(6))  # no duplicate, no missing row
    # an uninterrupted sweep of the same points
    whole = mm.sweep(str(cheap), {"payload_mass": (11.0, 15.0, 6)}, client=client2, out=tmp_path / "whole")
    same_table(resumed, whole.table)


@pytest.mark.slow
def test_existing_cluster_through_scheduler_address(cheap, tmp_path, capsys):
    """The README's recipe: `dask scheduler`, `dask worker tcp://...`, then `--scheduler`."""
    dask = [sys.executable, "-m", "dask"]  # this interpreter's (a venv may have no `dask` script of its own)
    sched_file = tmp_path / "scheduler.json"
    logs = (tmp_path / "scheduler.log").open("wb"), (tmp_path / "worker.log").open("wb")
    common = ["--no-dashboard"]
    sched = subprocess.Popen(
        [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file), *common],
        stdout=logs[0],
        stderr=logs[0],
    )
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        worker = subprocess.Popen(
            [*dask, "worker", address, "--nworkers", "1", "--nthreads", "1", *common], stdout=logs[1], stderr=logs[1]
        )
        vary = ["--vary", "payload_mass=12:14:2", "--vary", "motion_time=1:1:1"]  # out of reach at 0.2 s
        argv = ["sweep", str(cheap), *vary, "--scheduler", address, "--out", str(tmp_path / "o"), "--json"]
        assert cli.main(argv) == 1  # every point out of reach: the sweep failed (issue 14)
        s = json.loads(capsys.readouterr().out)
        assert s["points"] == s["done"] == 2 and s["statuses"] == {"out-of-reach": 2} and s["all_failed"]
        assert s["model_builds"]["workers"] == 1 and s["model_builds"]["nominal"] == 1
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
        for f in logs:
            f.close()
    local = mm.sweep(str(cheap), {"payload_mass": (12.0, 14.0, 2), "motion_time": (1.0, 1.0, 1)}, workers=1)
    same_table(pd.read_parquet(tmp_path / "o" / "sweep.parquet"), local.table)


# ------------------------------------------------------------------------------- bookkeeping
def test_unexpected_exception_is_an_error_row_and_the_sweep_goes_on(cheap, inproc, tmp_path, monkeypatch):
    def run_or_raise(sc):  # type: ignore[no-untyped-def]
        if sc.data["plant"]["payload_mass"] == 12.0:
            raise RuntimeError("boom")
        return fake_run(sc)

    monkeypatch.setattr(sw_worker, "_run_scenario", run_or_raise)
    res = mm.sweep(str(cheap), {"payload_mass": (10.0, 20.0, 6)}, client=inproc, out=tmp_path / "s")
    t = res.table
    assert t["status"].tolist() == ["ok", "error", "ok", "ok", "ok", "diverged"]
    assert t.loc[1, "message"] == "RuntimeError: boom"
    assert np.isnan(t.loc[1, "final_error_m"]) and t.loc[0, "final_error_m"] == pytest.approx(1e-6)
    assert res.summary["failed"] == 2 and res.summary["statuses"] == {"diverged": 1, "error": 1, "ok": 4}
    # the error is a result: it has a checkpoint and --resume does not run it again
    assert len(list((tmp_path / "s" / "checkpoints").glob("point-*.json"))) == 6
    again = mm.sweep(str(cheap), {"payload_mass": (10.0, 20.0, 6)}, client=inproc, out=tmp_path / "s", resume=True)
    assert again.ran == 0 and again.resumed == 6
    same_table(again.table, t)


def test_table_columns_and_json_summary(cheap, inproc, tmp_path, monkeypatch):
    monkeypatch.setattr(sw_worker, "_run_scenario", fake_run)
    res = mm.sweep(str(cheap), {"payload_mass": (10.0, 20.0, 3), "kp": (50.0, 100.0, 2)}, client=inproc, out=tmp_path)
    t = pd.read_parquet(tmp_path / "sweep.parquet")
    assert list(t.columns) == ["point", "payload_mass", "kp", *sw.METRICS, "status", "message", "wall_s"]
    assert t["point"].dtype == "int64" and t["kp"].dtype == "float64"
    assert t["payload_mass"].tolist() == [10.0, 10.0, 15.0, 15.0, 20.0, 20.0]  # the first varies slowest
    assert t["kp"].tolist() == [50.0, 100.0] * 3
    assert t["delta_st_m"].isna().all()  # not a compensated case
    s = res.summary
    assert s["points"] == s["done"] == 6 and s["failed"] == 2
    ok = t[t["status"] == "ok"]["final_error_m"]
    assert s["worst_final_error_m"] == ok.max() and s["median_final_error_m"] == ok.median()
    spec = json.loads((tmp_path / "sweep.json").read_text())["arguments"]
    assert spec["vary"] == [
        {"name": "payload_mass", "lo": 10.0, "hi": 20.0, "n": 3},
        {"name": "kp", "lo": 50.0, "hi": 100.0, "n": 2},
    ]
    assert spec["points"] == 6 and spec["samples"] is None
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("vary", "samples"),
    [({"payload_mass": (10.0, 20.0, 5)}, None), ({"payload_mass": (10.0, 20.0), "kp": (50.0, 100.0)}, 12)],
    ids=["one-parameter", "samples"],
)
def test_figures(cheap, inproc, tmp_path, monkeypatch, vary, samples):
    monkeypatch.setattr(sw_worker, "_run_scenario", fake_run)
    mm.sweep(str(cheap), vary, samples=samples, client=inproc, out=tmp_path)
    assert (tmp_path / "sweep.png").stat().st_size > 10_000


def test_samples_are_seeded_uniform_points_in_the_box():
    ranges = sw.parse_ranges(["payload_mass=10:20", "link1_length=0.9:1.1:7"])  # N is ignored
    a = sw.make_points(ranges, samples=200, seed=3)
    assert a == sw.make_points(ranges, samples=200, seed=3)
    assert a != sw.make_points(ranges, samples=200, seed=4)
    x = np.array([[p["payload_mass"], p["link1_length"]] for p in a])
    assert x.shape == (200, 2)
    assert (x[:, 0] >= 10).all() and (x[:, 0] <= 20).all() and (x[:, 1] >= 0.9).all() and (x[:, 1] <= 1.1).all()
    assert abs(x[:, 0].mean() - 15.0) < 0.6  # uniform: mean 15, std of the mean 0.2
    grid = sw.make_points(sw.parse_ranges(["payload_mass=10:20:11", "link1_length=0.95:1.10:7"]))
    assert len(grid) == 77 and grid[1] == {"payload_mass": 10.0, "link1_length": float(np.linspace(0.95, 1.1, 7)[1])}


def test_samples_through_the_cli_accept_ranges_without_n(cheap, tmp_path, monkeypatch, capsys):
    # the sweep is never run: --samples validates LO:HI alone, and its arguments are recorded
    calls = {}

    def fake_sweep(*a, **k):  # type: ignore[no-untyped-def]
        calls.update(k, vary=a[1])
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "sweep", fake_sweep)
    argv = ["sweep", str(cheap), "--vary", "payload_mass=10:20", "--samples", "5", "--seed", "7", "--out", "x"]
    assert cli.main(argv) == 130
    assert calls["samples"] == 5 and calls["seed"] == 7 and calls["vary"] == ["payload_mass=10:20"]
    assert "--resume" in capsys.readouterr().err


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("vary", "expected"),
    [
        ("payload=10:20:3", "unknown parameter 'payload' for fig3a; valid: payload_mass, damping, kp, kv"),
        ("payload_mass=20:10:3", "reversed range"),
        ("payload_mass=10:10:3", "empty range"),
        ("payload_mass=10:20:0", "N must be >= 1"),
        ("payload_mass=10:20", "a grid needs the number of values"),
        ("payload_mass=10:20:2.5", "N must be an integer"),
        ("payload_mass=ten:20:3", "LO and HI must be numbers"),
        ("payload_mass", "expected NAME=LO:HI:N"),
        ("motion_time=0:2:3", "motion_time must be > 0"),
    ],
)
def test_bad_ranges(cheap, tmp_path, capsys, vary, expected):
    err = cli_error(["sweep", str(cheap), "--vary", vary, "--out", str(tmp_path / "o")], capsys)
    assert expected in err
    assert not (tmp_path / "o").exists()


def test_unknown_parameter_lists_every_valid_name(cheap, tmp_path, capsys):
    err = cli_error(["sweep", str(cheap), "--vary", "mass=1:2:2", "--out", str(tmp_path)], capsys)
    for name in Scenario.load(str(cheap)).parameter_names:
        assert name in err
    with pytest.raises(sw.SweepError, match="varied twice"):
        mm.sweep(str(cheap), ["kp=1:2:2", "kp=3:4:2"])
    with pytest.raises(sw.SweepError, match="nothing to vary"):
        mm.sweep(str(cheap), {})


def test_unreachable_scheduler(cheap, tmp_path, capsys):
    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    argv = ["sweep", str(cheap), "--vary", "kp=50:100:2", "--out", str(tmp_path / "o")]
    err = cli_error([*argv, "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2"], capsys)
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 2 s" in err
    assert not (tmp_path / "o" / "sweep.json").exists()  # nothing recorded: the same command can be rerun
    err = cli_error([*argv, "--scheduler", f"tcp://127.0.0.1:{port}", "--workers", "2"], capsys)
    assert "cannot be used with --scheduler" in err


def test_output_directory_with_another_sweep(cheap, inproc, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sw_worker, "_run_scenario", fake_run)
    out = tmp_path / "o"
    mm.sweep(str(cheap), {"payload_mass": (10.0, 20.0, 3)}, client=inproc, out=out)
    base = ["sweep", str(cheap), "--out", str(out)]
    for extra in ([], ["--resume"]):
        err = cli_error([*base, "--vary", "payload_mass=10:20:4", *extra], capsys)
        assert f"{out} holds another sweep (fig3a --vary payload_mass=10:20:3); choose another --out" in err
    err = cli_error([*base, "--vary", "payload_mass=10:20:3", "--samples", "3"], capsys)
    assert "holds another sweep" in err
    err = cli_error([*base, "--vary", "payload_mass=10:20:3"], capsys)
    assert "already holds this sweep (3/3 points done); use --resume" in err
    # --resume of a complete sweep starts no cluster: it only rewrites the table and the figure
    (out / "sweep.parquet").unlink()
    assert cli.main([*base, "--vary", "payload_mass=10:20:3", "--resume", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["ran"] == 0 and s["resumed"] == 3 and s["model_builds"] is None
    assert len(pd.read_parquet(out / "sweep.parquet")) == 3
    # the scenario file changed: another sweep
    other = tmp_path / "other.toml"
    other.write_text(cheap.read_text().replace("kp = 100.0", "kp = 90.0"))
    err = cli_error(["sweep", str(other), "--out", str(out), "--vary", "payload_mass=10:20:3", "--resume"], capsys)
    assert "another version of the scenario file" in err
    # checkpoints without sweep.json
    stray = tmp_path / "stray" / "checkpoints"
    stray.mkdir(parents=True)
    (stray / "point-000000.json").write_text("{}")
    err = cli_error(["sweep", str(cheap), "--out", str(stray.parent), "--vary", "kp=1:2:2"], capsys)
    assert "sweep.json is missing" in err


# ------------------------------------------------------------------------------ status and errors
def test_statuses_are_one_enum_written_as_their_strings(cheap, inproc, tmp_path, monkeypatch):
    from micromacro.results.status import Status

    assert [str(s) for s in Status] == [
        "ok",
        "infeasible",
        "out-of-reach",
        "singular",
        "diverged",
        "unsettled",
        "limit-exceeded",
        "error",
    ]
    assert Outcome("x", "diverged").status is Status.DIVERGED  # a string is converted
    with pytest.raises(ValueError):
        Outcome("x", "exploded")
    monkeypatch.setattr(sw_worker, "_run_scenario", fake_run)
    res = mm.sweep(str(cheap), {"payload_mass": (10.0, 20.0, 3)}, client=inproc, out=tmp_path)
    assert res.table["status"].tolist() == ["ok", "ok", "diverged"]
    records = [json.loads(p.read_text()) for p in sorted((tmp_path / "checkpoints").glob("point-*.json"))]
    assert [r["status"] for r in records] == ["ok", "ok", "diverged"]  # plain JSON strings on disk
    assert pd.read_parquet(tmp_path / "sweep.parquet")["status"].tolist() == ["ok", "ok", "diverged"]


def test_sweep_errors_carry_their_context(cheap, tmp_path):
    import pickle

    with pytest.raises(sw.SweepError) as e:
        mm.sweep(str(cheap), ["kp=2:1:2"])
    assert e.value.argument == "kp" and "reversed range" in str(e.value)
    with pytest.raises(sw.SweepError) as e:
        mm.sweep(str(cheap), ["kp=1:2:2"], client="tcp://127.0.0.1:1", workers=2)
    assert e.value.argument == "--workers"
    (tmp_path / "file").write_text("")
    with pytest.raises(sw.SweepError) as e:
        mm.sweep(str(cheap), ["kp=1:2:2"], out=tmp_path / "file")
    assert e.value.out == str(tmp_path / "file")
    again = pickle.loads(pickle.dumps(e.value))  # a Dask worker may send one back
    assert type(again) is sw.SweepError and again.out == e.value.out and str(again) == str(e.value)
    assert sw.SweepError("a message only").argument is None  # the context is optional


# ------------------------------------------------------------------------------- start-up and fold
def test_own_workers_are_warmed_and_frozen_a_given_cluster_is_not_frozen(cheap, inproc, tmp_path, monkeypatch):
    import gc

    cluster = importlib.import_module("micromacro.studies.sweep.cluster")
    with cluster.local_client(1) as cl:  # as sweep makes its own cluster
        fresh = cl.run(lambda: ("micromacro.studies.scenarios" in sys.modules, gc.get_freeze_count()))
        assert list(fresh.values()) == [(False, 0)]  # a new worker: the library is not imported yet
        cluster.warm_up_workers(cl, own=True)
        warm = cl.run(lambda: ("micromacro.studies.scenarios" in sys.modules, gc.get_freeze_count()))
        ((imported, frozen),) = warm.values()
        assert imported and frozen > 10_000  # the imported modules' objects are out of the GC's reach
    # a cluster the caller gave (here in this very process) is warmed but never frozen
    monkeypatch.setattr(sw_worker, "_run_scenario", fake_run)
    before = gc.get_freeze_count()
    mm.sweep(str(cheap), {"payload_mass": (10.0, 12.0, 2)}, client=inproc, out=tmp_path / "given")
    assert gc.get_freeze_count() == before


def test_background_loading_skips_a_failing_step():
    store = importlib.import_module("micromacro.studies.sweep.store")
    ran = []

    def fails() -> None:
        raise ImportError("no such library")

    thread = store.in_background(fails, lambda: ran.append("next"))
    thread.join(30)
    assert not thread.is_alive() and ran == ["next"]


def test_the_figure_does_not_use_pyplot(tmp_path):
    code = (
        "import sys; from micromacro.studies import sweep as sw\n"
        "t = sw.records_table([{'point': 0, 'values': {'kp': 1.0}, 'status': 'ok', 'summary': "
        "{'final_error_m': 1e-6}, 'wall_s': 1.0}], ['kp'])\n"
        f"sw.plot_sweep(t, sw.parse_ranges({{'kp': (1.0, 1.0, 1)}}), None, {str(tmp_path / 'f.png')!r})\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
