"""Issue 30 (nothing lost, nothing silent): the last bad inputs, atomic results, work budgets and
exit codes.

Every bad input here must give one line (no traceback) before any work, exit status 2 from the
command line; a result's save killed at any moment leaves the previous or the new complete result.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from micromacro import cli
from micromacro.exceptions import ScenarioError
from micromacro.files import directory_lock
from micromacro.results.result import SimulationResult
from micromacro.results.schema import ARRAYS, EMBEDDED_METADATA, RUN_ID
from micromacro.studies.scenarios import Scenario

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
PAPER_URDF = MODELS / "micro_macro_4link.urdf"


def one_line_error(command: str, err: str) -> str:
    """The one error line of ``micromacro COMMAND`` (no traceback, nothing else)."""
    text = err.strip()
    assert "Traceback" not in text, err
    assert text.count("\n") == 0, err
    assert text.startswith(f"micromacro {command}: error: "), err
    return text


def cli_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run the command line in this process expecting bad input: status 2 and one line on stderr
    (after the progress bar's lines, if the work had started)."""
    status = cli.main(argv)
    captured = capsys.readouterr()
    assert status == 2, captured.err
    start = captured.err.find(f"micromacro {argv[0]}: error: ")
    assert start >= 0, captured.err
    before = [part for part in re.split(r"[\r\n]+", captured.err[:start]) if part.strip()]
    assert all(part.startswith(f"{argv[0]}:") for part in before), captured.err  # only the closed bar's lines
    return one_line_error(argv[0], captured.err[start:])


def scenario_file(tmp_path: Path, case: str = "fig3a", replace: dict[str, str] | None = None, extra: str = "") -> Path:
    """A copy of a shipped case in ``tmp_path`` (its robot by absolute path), with text replaced
    and ``extra`` appended."""
    text = (MODELS / f"{case}.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{PAPER_URDF.as_posix()}"')
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / f"{case}-edited.toml"
    path.write_text(text + extra)
    return path


# ============================================================================ 1. not UTF-8
@pytest.mark.parametrize(
    ("content", "byte"),
    [
        (b'name = "caf\xe9"\nrobot = "x.urdf"\n', "0xe9 on line 1"),  # one latin-1 character
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "0x89 on line 1"),  # binary garbage
        (b'# ok\n# still ok\ndescription = "\xff"\n', "0xff on line 3"),
    ],
    ids=["latin-1", "binary", "third-line"],
)
def test_a_scenario_that_is_not_utf8_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, byte: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as err:
        Scenario.load(str(path))
    assert str(err.value) == (
        f"scenario file {path} is not UTF-8 text (byte {byte}); a TOML file is UTF-8: save it with that encoding"
    )
    assert err.value.scenario == str(path)
    for command in ("run", "reproduce", "inspect"):
        line = cli_error([command, str(path)], capsys)
        assert line.endswith(str(err.value)), line


def test_a_utf8_scenario_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    path = scenario_file(tmp_path)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert Scenario.load(str(path)).name == "fig3a"


# ============================================================================ 2. inspect, many modes
@pytest.mark.parametrize("modes", [4, 30])
def test_inspect_prints_the_table_of_a_link_with_more_modes_than_the_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], modes: int
) -> None:
    """The convergence table compares the model's lowest frequencies with the reference's
    (clamped-mass, 3 modes): a link with 4 or 30 modes on 32 segments prints its table."""
    from micromacro.model.inspection import REFERENCE_MODES

    text = PAPER_URDF.read_text().replace(
        'modes="1" shape="clamped-free" segments="8"', f'modes="{modes}" shape="clamped-free" segments="32"'
    )
    assert text.count(f'modes="{modes}"') == 2  # both flexible links of the paper arm
    urdf = tmp_path / f"arm-{modes}.urdf"
    urdf.write_text(text)
    assert cli.main(["inspect", str(urdf)]) == 0
    out = capsys.readouterr().out
    assert out.count(f"clamped-free, {modes} mode(s), 32 segments") == 2
    rows = [line for line in out.splitlines() if line.strip().startswith("vs reference")]
    assert len(rows) == 2 and all(row.split("%")[0].count(",") == REFERENCE_MODES - 1 for row in rows)
    assert cli.main(["inspect", str(urdf), "--json"]) == 0
    links = json.loads(capsys.readouterr().out)["convergence"]["links"]
    for lk in links:
        assert len(lk["frequencies_hz"]) == modes  # planar links: one bending family each
        assert len(lk["frequency_difference_to_reference"]) == REFERENCE_MODES
        ref = np.array(lk["reference"]["frequencies_hz"][:REFERENCE_MODES])
        np.testing.assert_allclose(
            lk["frequency_difference_to_reference"], np.array(lk["frequencies_hz"][:REFERENCE_MODES]) / ref - 1.0
        )


# ============================================================================ 5. the limit's key
def test_a_velocity_limit_stop_names_the_velocities_key(tmp_path: Path) -> None:
    """A joint velocity limit the motion exceeds, with ``[limits] velocities = "stop"``: the
    message names ``[limits] velocities``, not "velocitys"."""
    from micromacro.results.status import Status
    from micromacro.studies.scenarios import run

    urdf = tmp_path / "slow-joint1.urdf"
    old = 'lower="-3.14159" upper="3.14159" effort="2000" velocity="5"'
    assert old in PAPER_URDF.read_text()
    urdf.write_text(PAPER_URDF.read_text().replace(old, old.replace('velocity="5"', 'velocity="0.01"')))
    path = scenario_file(
        tmp_path,
        replace={
            f'robot = "{PAPER_URDF.as_posix()}"': f'robot = "{urdf.as_posix()}"',
            "settle = 15.0": "settle = 2.0",
            "velocity = 1e-6": "velocity = 1e-2",
        },
        extra='\n[limits]\nvelocities = "stop"\n',
    )
    o = run(Scenario.load(str(path)))
    assert o.status is Status.LIMIT
    assert "\n" not in o.message and o.message.endswith('([limits] velocities = "stop")'), o.message
    assert "velocitys" not in o.message and "joint 'joint1' velocity" in o.message


# ============================================================================ 6. a result is one unit
def small_result(counter: int, rows: int = 4) -> SimulationResult:
    """A result whose every array and whose metadata ``counter`` hold ``counter``."""
    return SimulationResult(
        **{k: np.full((rows, 3), float(counter)) for k in ARRAYS}, metadata={"counter": counter, "note": "x"}
    )


def pair_on_disk(npz: Path) -> tuple[int, str | None, int, str | None]:
    """(counter of the .json, its run id, counter of the .npz's arrays, the .npz's own run id),
    read straight from the files, not through the library's reader."""
    meta = json.loads(npz.with_suffix(".json").read_text())
    with np.load(npz, allow_pickle=False) as z:
        counter = int(z["t"][0, 0])
        embedded = json.loads(str(z[EMBEDDED_METADATA][()]))
    assert embedded["counter"] == counter  # the .npz's own metadata agrees with its arrays
    return meta["counter"], meta.get(RUN_ID), counter, embedded.get(RUN_ID)


def pending_json(npz: Path, run: str | None) -> Path:
    """Where a save keeps its .json until it renames it (after the .npz, the commit)."""
    return npz.parent / f".{npz.stem}.json.{run}.tmp"


def check_after_kill(npz: Path, allowed: set[int], what: str) -> int:
    """The pair a killed save left is the previous or the new complete result; ``load`` reads it
    (rolling a save killed between its renames forward), and the next save of the name leaves no
    temporary. Returns the counter of the result found."""
    json_counter, json_run, npz_counter, npz_run = pair_on_disk(npz)
    if json_run != npz_run:  # killed between the renames: the new .npz, its .json still pending
        assert npz_counter == json_counter + 1 and pending_json(npz, npz_run).is_file(), what
    back = SimulationResult.load(npz)
    counter = int(back.t[0, 0])
    assert counter in allowed and counter == npz_counter, f"{what}: found {counter}, allowed {allowed}"
    assert back.metadata == {"counter": counter, "note": "x", RUN_ID: npz_run}, what
    np.testing.assert_array_equal(back.q, np.full_like(back.q, float(counter)))
    assert pair_on_disk(npz)[:2] == (counter, npz_run), what  # the .json on disk is this result's now
    small_result(99).save(npz)  # the next save of this name: no stray temporary is left
    assert sorted(p.name for p in npz.parent.iterdir()) == ["r.json", "r.npz"], what
    assert pair_on_disk(npz)[0] == 99
    return counter


_SAVE_LOOP = """
import sys
import numpy as np
from micromacro.results.result import SimulationResult
from micromacro.results.schema import ARRAYS

out, rows, i = sys.argv[1], int(sys.argv[2]), 0
while True:  # every save differs: the counter is in the metadata and in every array
    arrays = {k: np.full((rows, 3), float(i)) for k in ARRAYS}
    SimulationResult(**arrays, metadata={"counter": i, "note": "x"}).save(out)
    print(f"saved {i}", flush=True)
    i += 1
"""

KILL_TRIALS = 24  # SIGKILLs at seeded random moments of a save loop


@pytest.mark.slow
def test_a_save_killed_at_random_moments_leaves_the_previous_or_the_new_result(tmp_path: Path) -> None:
    """A process saves a changing result (7 MB) in a loop and is killed with SIGKILL at a seeded
    random moment, 24 times: the name then holds the last save the process reported finished or
    the one it was writing, never a mix, and the next save removes the temporaries of the killed
    one."""
    if not hasattr(signal, "SIGKILL"):
        pytest.skip("needs SIGKILL")
    rng = random.Random(30)
    found = []
    for trial in range(KILL_TRIALS):
        npz = tmp_path / f"trial{trial}" / "r.npz"
        child = subprocess.Popen(
            [sys.executable, "-c", _SAVE_LOOP, str(npz), "20000"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
        )
        try:
            line = child.stdout.readline()  # type: ignore[union-attr]
            assert line == "saved 0\n", child.stderr.read()  # type: ignore[union-attr]
            time.sleep(rng.uniform(0.0, 0.4))  # [s] when to kill it: seeded, so every run does the same
        finally:
            child.kill()  # SIGKILL: no cleanup, no finally blocks in the child
            out, _ = child.communicate()
        last = int((line + out).strip().splitlines()[-1].split()[1])  # the last save it finished
        found.append(check_after_kill(npz, {last, last + 1}, f"trial {trial} (last finished {last})"))
    assert len(found) == KILL_TRIALS


_KILLED_AT = """
import os, sys
import numpy as np
from micromacro.results.result import SimulationResult
from micromacro.results.schema import ARRAYS

out, call, nth, when = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]

def save(i):
    SimulationResult(**{k: np.full((4, 3), float(i)) for k in ARRAYS}, metadata={"counter": i, "note": "x"}).save(out)

save(0)
os.close(os.open(os.path.join(os.path.dirname(out), ".r.npz.0123abcd.tmp"), os.O_CREAT | os.O_WRONLY))  # an old stray
real, count = getattr(os, call), 0

def dying(*args, **kwargs):  # the process dies (no cleanup) just before or after the nth call
    global count
    count += 1
    if count == nth and when == "before":
        os._exit(9)
    value = real(*args, **kwargs)
    if count == nth and when == "after":
        os._exit(9)
    return value

setattr(os, call, dying)
save(1)
print("not killed", flush=True)
"""

# every step of a save: the two temporaries' fsyncs, the .npz's rename (the commit), the directory's
# fsync, the .json's rename, the directory's fsync; -> the result the name holds after a kill there
KILL_POINTS = [
    ("fsync", 1, "before", 0),
    ("fsync", 1, "after", 0),
    ("fsync", 2, "before", 0),
    ("fsync", 2, "after", 0),
    ("replace", 1, "before", 0),
    ("replace", 1, "after", 1),
    ("fsync", 3, "before", 1),
    ("fsync", 3, "after", 1),
    ("replace", 2, "before", 1),
    ("replace", 2, "after", 1),
    ("fsync", 4, "before", 1),
    ("fsync", 4, "after", 1),
]


@pytest.mark.parametrize(
    ("call", "nth", "when", "expected"), KILL_POINTS, ids=[f"{c}{n}-{w}" for c, n, w, _ in KILL_POINTS]
)
def test_a_save_killed_at_each_step_leaves_the_previous_or_the_new_result(
    tmp_path: Path, call: str, nth: int, when: str, expected: int
) -> None:
    """The process dies at each step of the second save: before the .npz's rename the name holds
    the first result, from it on the second (its .json rolled forward by the reader when the kill
    came before the .json's rename); a stray of an earlier kill is removed by the save's first
    step, and the next save removes the killed one's temporaries."""
    npz = tmp_path / "r.npz"
    done = subprocess.run(
        [sys.executable, "-c", _KILLED_AT, str(npz), call, str(nth), when], capture_output=True, text=True, check=False
    )
    assert done.returncode == 9 and done.stdout == "", done.stderr
    assert not (tmp_path / ".r.npz.0123abcd.tmp").exists()  # the killed save removed the old stray first
    assert check_after_kill(npz, {expected}, f"{call} {nth} {when}") == expected


def test_a_save_waits_for_a_concurrent_one_and_keeps_its_temporaries(tmp_path: Path) -> None:
    """The temporaries are removed by the next save of the name, not by a concurrent one: while
    another writer holds the directory's lock a save waits, and its (live) temporary stays."""
    npz = small_result(1).save(tmp_path / "r.npz")
    live = tmp_path / ".r.npz.feedface.tmp"  # a concurrent save's temporary, being written
    code = (
        "import numpy as np; from micromacro.results.result import SimulationResult;"
        "from micromacro.results.schema import ARRAYS;"
        f"SimulationResult(**{{k: np.full((4, 3), 2.0) for k in ARRAYS}}, metadata={{'counter': 2}}).save({str(npz)!r})"
    )
    with directory_lock(tmp_path) as locked:
        assert locked
        live.write_bytes(b"half")
        child = subprocess.Popen([sys.executable, "-c", code])
        time.sleep(1.0)  # [s] the child has imported and waits for the lock
        assert child.poll() is None and live.exists()
        assert pair_on_disk(npz)[0] == 1
    assert child.wait(timeout=60) == 0
    assert not live.exists()  # once the concurrent writer is gone, its leftover is a stray
    assert pair_on_disk(npz)[0] == 2


# ============================================================================ 3. a corrupt sweep table
def _corrupt_tables(tmp_path: Path) -> dict[str, Path]:
    """Copies of the shipped sweep docs/sweep-fig6a with its sweep.parquet damaged."""
    import shutil

    import pandas as pd

    good = REPO / "docs" / "sweep-fig6a"
    out = {}
    for kind in ("truncated", "garbage", "empty", "other-table"):
        d = tmp_path / kind
        shutil.copytree(good, d)
        table = d / "sweep.parquet"
        data = table.read_bytes()
        if kind == "truncated":
            table.write_bytes(data[: len(data) // 2])
        elif kind == "garbage":
            table.write_bytes(bytes(range(256)) * 8)
        elif kind == "empty":
            table.write_bytes(b"")
        else:
            pd.DataFrame({"x": [1.0, 2.0]}).to_parquet(table)
        out[kind] = d
    return out


def test_compare_on_a_corrupt_sweep_table_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = REPO / "docs" / "sweep-fig6a"
    assert cli.main(["compare", "--sweep", str(good), "--json"]) == 0  # the shipped table reads
    assert json.loads(capsys.readouterr().out)["sweeps"][0]["points"] == 77
    for kind, d in _corrupt_tables(tmp_path).items():
        for json_flag in ([], ["--json"]):
            line = cli_error(["compare", "--sweep", str(good), str(d), *json_flag], capsys)
            expected = "cannot be read, it is corrupt or not a sweep table" if kind != "other-table" else "no column"
            assert f"--sweep {d}: {d / 'sweep.parquet'}" in line and expected in line, (kind, line)
            assert f"--out {d} --resume" in line


# ============================================================================ 9. sweep ranges checked as values
@pytest.mark.parametrize(
    ("vary", "says"),
    [
        ("payload_mass=-5:5:3", r"\[plant\] payload_mass must be > 0 \[kg\]"),
        ("damping=-1:1:3", r"\[plant\] damping must be >= 0"),
        ("link1_EI=-1:5:2", r"\[plant\] EI\['link1'\] must be > 0 \[N m\^2\]"),
        ("link1_length=0:2:3", r"\[plant\] lengths\['link1'\] must be > 0 \[m\]"),
        ("kp=-100:100:3", r"\[controller\] kp must be > 0"),
    ],
)
def test_a_sweep_range_is_checked_as_the_scenario_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], vary: str, says: str
) -> None:
    """A range whose end the scenario file would refuse is refused before the cluster starts,
    with the file's own message."""
    from micromacro.exceptions import SweepError
    from micromacro.studies.sweep import parse_ranges, validate

    sc = Scenario.load(str(scenario_file(tmp_path)))
    with pytest.raises(SweepError) as err:
        validate(sc, parse_ranges([vary]), None)
    assert re.search(says, str(err.value)) and "\n" not in str(err.value), str(err.value)
    assert err.value.argument == vary.split("=")[0]
    for json_flag in ([], ["--json"]):
        line = cli_error(
            ["sweep", str(scenario_file(tmp_path)), "--vary", vary, "--out", str(tmp_path / "sw"), *json_flag], capsys
        )
        assert re.search(says, line), line
    assert not (tmp_path / "sw").exists()


# ============================================================================ 10. a foreign directory
def test_a_sweep_into_a_directory_with_foreign_files_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from micromacro.exceptions import SweepError
    from micromacro.studies.sweep.store import check_out

    sw = tmp_path / "sw"
    sw.mkdir()
    (sw / "mine.txt").write_text("my notes\n")
    path = str(scenario_file(tmp_path))
    for json_flag in ([], ["--json"]):
        line = cli_error(["sweep", path, "--vary", "kp=50:100:2", "--out", str(sw), *json_flag], capsys)
        assert f"{sw} holds files that are not a sweep's (mine.txt); choose another --out" in line, line
    assert sorted(p.name for p in sw.iterdir()) == ["mine.txt"]  # nothing written beside it
    for resume in (False, True):
        with pytest.raises(SweepError, match=r"not a sweep's \(mine\.txt\)"):
            check_out(sw, {}, resume, [])
    (sw / "mine.txt").unlink()
    (sw / "checkpoints").mkdir()  # what a sweep stopped before its sweep.json leaves
    (sw / ".sweep.json.tmp").write_text("{")
    assert check_out(sw, {}, False, []) == ({}, True)  # empty, or only a sweep's own leftovers: accepted


# ============================================================================ 11. names checked before any work
@pytest.fixture
def no_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every command's work replaced by a failure: a test passes only if it is never reached."""
    import micromacro.studies.comparison as comparison
    import micromacro.studies.scenarios as scenarios

    def work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work started before the input was checked")

    monkeypatch.setattr(scenarios, "run", work)  # run, reproduce
    monkeypatch.setattr(comparison, "compare", work)  # compare
    monkeypatch.setattr("micromacro.studies.sweep.client_of", work)  # sweep: the cluster


BAD_NAMES = [  # (section, key, value, the key named, what the message says)
    (
        "plant",
        "masses",
        "{nope = 1.0}",
        "plant.masses",
        "[plant] masses names 'nope', not a link of the robot; valid: base,",
    ),
    ("plant", "lengths", "{nope = 1.0}", "plant.lengths", "[plant] lengths names 'nope', not a link of the robot"),
    (
        "plant",
        "EI",
        "{link3 = 1.0}",
        "plant.EI",
        "[plant] EI names 'link3', not a flexible link of the robot; valid: link1, link2",
    ),
    ("plant", "armature", "{nope = 0.1}", "plant.armature", "[plant] armature names 'nope', not an actuated joint"),
    ("nominal", "armature", "{nope = 0.1}", "nominal.armature", "[nominal] armature: unknown actuated joint 'nope'"),
    (
        "nominal",
        "locked_joints",
        "{nope = 0.0}",
        "nominal.locked_joints",
        "[nominal] locked_joints: unknown joint to lock",
    ),
    ("nominal", "end_effector", '"nope"', "nominal.end_effector", "[nominal] end_effector: unknown frame 'nope'"),
    (
        "nominal",
        "end_effector",
        '{link = "nope"}',
        "nominal.end_effector",
        "[nominal] end_effector: unknown link 'nope'",
    ),
    ("limits", "torque", "{nope = 10.0}", "limits.torque", "[limits] torque names 'nope', not an actuated joint"),
    ("controller", "initial_deg", "{nope = 3.0}", "controller.initial_deg", "[controller] initial_deg names 'nope'"),
    ("output", "frames", '["nope"]', "output.frames", "[output] frames: unknown frame 'nope'"),
    ("plant", "segments", "{nope = 10}", "plant", "[plant]: unknown flexible link 'nope'"),
]


def _with(tmp_path: Path, section: str, key: str, value: str) -> Path:
    """fig3a with ``[section] key = value`` (the section added or extended)."""
    path = scenario_file(tmp_path)
    text = path.read_text()
    if f"[{section}]" in text:
        text = text.replace(f"[{section}]", f"[{section}]\n{key} = {value}", 1)
    else:
        text += f"\n[{section}]\n{key} = {value}\n"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("section", "key", "value", "named", "says"), BAD_NAMES, ids=[f"{b[0]}.{b[1]}" for b in BAD_NAMES]
)
def test_a_name_the_robot_lacks_is_one_line_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_run: None,
    section: str,
    key: str,
    value: str,
    named: str,
    says: str,
) -> None:
    path = _with(tmp_path, section, key, value)
    sc = Scenario.load(str(path))  # the file itself is well formed
    with pytest.raises(ScenarioError) as err:
        sc.preflight()
    assert str(err.value).startswith(f"{path}: {says}") and "\n" not in str(err.value), str(err.value)
    assert err.value.key == named
    for argv in (["run", str(path)], ["reproduce", str(path)], ["compare", str(path)]):
        for json_flag in ([], ["--json"]):
            line = cli_error(
                [*argv, "--out", str(tmp_path / "out"), *json_flag] if argv[0] != "compare" else [*argv, *json_flag],
                capsys,
            )
            assert line.endswith(str(err.value)), line
    line = cli_error(["sweep", str(path), "--vary", "kp=50:100:2", "--out", str(tmp_path / "sw")], capsys)
    assert line.endswith(str(err.value))


def test_an_endpoint_rate_that_does_not_fit_is_refused_at_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The endpoint sensor's rate must divide the control rate: found at load (no robot needed),
    not when the case is built."""
    for rate, fits in (("300.0", False), ("250.0", True)):
        path = scenario_file(tmp_path, extra=f"\n[sensors]\nendpoint_rate_hz = {rate}\n")
        path.write_text(path.read_text().replace("[controller]", "[controller]\nrate_hz = 1000.0", 1))
        if fits:
            assert Scenario.load(str(path)).name == "fig3a"
            continue
        with pytest.raises(
            ScenarioError, match=r"endpoint_rate_hz = 300 Hz must be the control rate rate_hz = 1000 Hz"
        ):
            Scenario.load(str(path))
        for json_flag in ([], ["--json"]):
            cli_error(["run", str(path), *json_flag], capsys)


# ============================================================================ 7. work budgets
BUDGET_CASES = [  # (the edit of fig3a, the key named, what the message says)
    (
        ("controller", "rate_hz", "1e9"),
        "controller.rate_hz",
        "[controller] rate_hz = 1e+09 Hz over 4 s is 4e+09 control samples, more than the budget of 5e+06",
    ),
    (
        ("controller", "reference_grid", "1000000000"),
        "controller.reference_grid",
        "[controller] reference_grid = 1000000000 intervals is 1000000001 solves",
    ),
    (("path", "w_over_pi", "1e-5"), "path.w_over_pi", "give 1e+07 output samples, more than the budget of 1e+06"),
]


@pytest.mark.parametrize(("edit", "named", "says"), BUDGET_CASES, ids=[c[0][1] for c in BUDGET_CASES])
def test_work_beyond_a_budget_is_refused_at_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: None, edit: tuple[str, str, str], named: str, says: str
) -> None:
    path = scenario_file(tmp_path, replace={"settle = 15.0": "settle = 2.0"})
    section, key, value = edit
    text = path.read_text()
    if key == "w_over_pi":
        text = text.replace("w_over_pi = 0.5", f"w_over_pi = {value}")
    else:
        text = text.replace(f"[{section}]", f"[{section}]\n{key} = {value}", 1)
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        Scenario.load(str(path))
    assert says in str(err.value) and "\n" not in str(err.value) and err.value.key == named, str(err.value)
    assert "[budget] max_" in str(err.value)  # how to raise it
    for json_flag in ([], ["--json"]):
        cli_error(["run", str(path), "--out", str(tmp_path / "out"), *json_flag], capsys)
    budget = {"rate_hz": "max_holds = 10000000000", "reference_grid": "max_reference_grid = 2000000000",
              "w_over_pi": "max_output_samples = 20000000"}[key]  # fmt: skip
    path.write_text(f"{path.read_text()}\n[budget]\n{budget}\n")
    assert Scenario.load(str(path)).name == "fig3a"  # raised in the file: accepted


@pytest.mark.parametrize("section", ["plant", "nominal"])
def test_segments_beyond_the_budget_are_refused_before_the_model_is_built(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: None, section: str
) -> None:
    """[plant] or [nominal] segments = 100000 (200002 segment joints; the model would not fit in
    memory): one line naming the links' segments and the budget, before anything is built."""
    path = _with(tmp_path, section, "segments", "100000")
    with pytest.raises(ScenarioError) as err:
        Scenario.load(str(path)).preflight()
    assert str(err.value) == (
        f"{path}: [{section}]: link1 100000 segments, link2 100000 segments is 200002 segment joints, more than the "
        "budget of 300 (max_segment_joints: the model's build time and memory grow faster than linearly with them): "
        "use fewer segments or modes, or raise [budget] max_segment_joints"
    )
    for json_flag in ([], ["--json"]):
        cli_error(["run", str(path), *json_flag], capsys)
    lowered = _with(tmp_path, "budget", "max_segment_joints", "10")  # the paper arm has 18
    with pytest.raises(ScenarioError, match=r"is 18 segment joints, more than the budget of 10"):
        Scenario.load(str(lowered)).preflight()


def test_the_segment_budget_is_the_models_and_travels_with_its_copies() -> None:
    from micromacro.exceptions import ParameterError
    from micromacro.model.expand import MAX_SEGMENT_JOINTS
    from micromacro.model.robot import load_robot

    with pytest.raises(ParameterError, match=r"is 200002 segment joints, more than the budget of 300") as err:
        load_robot(str(PAPER_URDF), segments=100000)
    assert err.value.name == "max_segment_joints" and MAX_SEGMENT_JOINTS == 300
    robot = load_robot(str(PAPER_URDF), max_segment_joints=20)  # 2 x 9 = 18 joints: within it
    assert robot.options["max_segment_joints"] == 20
    with pytest.raises(ParameterError, match=r"link1 10 segments, link2 10 segments is 22 segment joints, more than"):
        robot.with_structure(segments=10)  # the copy keeps the budget
    assert sum(len(info.joints) for info in load_robot(str(PAPER_URDF)).with_structure(segments=10).links) == 22
    assert sum(len(info.joints) for info in robot.with_structure(segments=10, max_segment_joints=22).links) == 22


def test_a_sweep_range_beyond_a_budget_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = str(scenario_file(tmp_path, replace={"settle = 15.0": "settle = 2.0"}))
    line = cli_error(["sweep", path, "--vary", "rate_hz=1000:1e9:2", "--out", str(tmp_path / "sw")], capsys)
    assert "rate_hz=1000:1e+09:2:" in line and "[controller] rate_hz = 1e+09 Hz over 4 s" in line, line


def test_the_heartbeat_shows_a_running_case() -> None:
    """A case that runs for long shows its name and time on the progress bar every interval."""
    from micromacro.cli.reproduce import Heartbeat

    class Bar:
        disable = False

        def __init__(self) -> None:
            self.shown: list[str] = []

        def set_postfix_str(self, text: str) -> None:
            self.shown.append(text)

    bar = Bar()
    with Heartbeat(bar, "fig6a", interval=0.01):
        while len(bar.shown) < 3:
            time.sleep(0.01)
    assert bar.shown[0].startswith("fig6a: running ") and bar.shown[-1].endswith(" s")
    quiet = Bar()
    quiet.disable = True  # --json
    with Heartbeat(quiet, "fig6a", interval=0.01):
        time.sleep(0.05)
    assert quiet.shown == []


# ============================================================================ 4. a full disk
def test_too_little_free_space_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 10**6 - 200 * 1024, 200 * 1024))
    path = str(scenario_file(tmp_path))
    for argv in (["run", path], ["reproduce", path, "fig3b"]):
        for json_flag in ([], ["--json"]):
            line = cli_error([*argv, "--out", str(tmp_path / "out"), *json_flag], capsys)
            assert f"--out {tmp_path / 'out'}: 200 KiB free on its file system, the results of" in line, line
            assert "case(s) need about" in line and "free some space or choose another --out" in line
    assert not (tmp_path / "out").exists()


def test_a_tiny_file_system_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: None
) -> None:
    """A real 200 KiB tmpfs (where mounting one is allowed): refused before the run, nothing written."""
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(tiny)], capture_output=True, check=False
    )
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        line = cli_error(["run", str(scenario_file(tmp_path)), "--out", str(tiny)], capsys)
        assert "KiB free on its file system" in line
        assert list(tiny.iterdir()) == []
    finally:
        subprocess.run(["umount", str(tiny)], check=False)


def test_a_write_that_fails_after_the_run_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk fills during the run: the figure cannot be written. One line naming the file and
    the reason (exit 2), not an OSError traceback; the pair written is complete."""
    import errno

    import micromacro.results.plots as plots
    import micromacro.studies.scenarios as scenarios
    from micromacro.results.status import Status

    def ran(sc: Scenario) -> scenarios.Outcome:
        return scenarios.Outcome(sc.name, Status.OK, result=small_result(5))

    def full(result: object, path: Path, title: str = "") -> Path:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(scenarios, "run", ran)
    monkeypatch.setattr(plots, "plot_result", full)
    out = tmp_path / "out"
    for json_flag in ([], ["--json"]):
        line = cli_error(["run", str(scenario_file(tmp_path)), "--out", str(out), *json_flag], capsys)
        assert line.endswith(
            f"--out {out}: the results of fig3a cannot be written (No space left on device: {out / 'fig3a.png'}); its "
            "run finished, nothing of it is half written: free some space or choose another --out, and run it again"
        ), line
    assert SimulationResult.load(out / "fig3a.npz").metadata["counter"] == 5


def test_an_os_error_anywhere_is_one_line(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import micromacro.cli.robots as robots

    def unreadable(args: object) -> int:
        raise PermissionError(13, "Permission denied", "/somewhere/cache.json")

    monkeypatch.setattr(robots, "run", unreadable)
    assert cli_error(["robots"], capsys) == "micromacro robots: error: /somewhere/cache.json: Permission denied"


# ============================================================================ 8. exit codes, with and without --json
def _missing_robot(tmp_path: Path) -> Path:
    return scenario_file(tmp_path, replace={f'robot = "{PAPER_URDF.as_posix()}"': 'robot = "no-such-robot.urdf"'})


def test_bad_input_exits_2_with_and_without_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: None
) -> None:
    """Every command, on bad input, exits 2 with one line; the commands with --json the same with it."""
    bad = str(_missing_robot(tmp_path))
    missing = str(tmp_path / "missing.npz")
    with_json = {
        "run": [bad, "--out", str(tmp_path / "o")],
        "reproduce": [bad, "--out", str(tmp_path / "o")],
        "compare": [bad],
        "sweep": [bad, "--vary", "kp=50:100:2", "--out", str(tmp_path / "sw")],
        "inspect": [str(tmp_path / "missing.urdf")],
        "design": [bad, "--rate", "1000"],
    }
    for command, args in with_json.items():
        lines = [cli_error([command, *args, *json_flag], capsys) for json_flag in ([], ["--json"])]
        assert lines[0] == lines[1], command
    without_json = {
        "expand": [str(tmp_path / "missing.urdf"), "-o", str(tmp_path / "x.urdf")],
        "flexify": [str(tmp_path / "missing.urdf"), "-o", str(tmp_path / "x.urdf"), "--link", "link1", "--EI", "1"],
        "export": [missing, "--csv", str(tmp_path / "x.csv")],
        "figures": ["--results", str(tmp_path)],
    }
    for command, args in without_json.items():
        cli_error([command, *args], capsys)
    for argv in (["robots", "--bogus"], ["robots", "--json", "--bogus"], ["run"], ["run", "--json"]):
        with pytest.raises(SystemExit) as exit_:
            cli.main(argv)
        assert exit_.value.code == 2  # argparse: usage, then exit 2
        capsys.readouterr()
    line = cli_error(["run", bad], capsys)
    assert "robot = 'no-such-robot.urdf': URDF file not found" in line  # the case: 2, not 1 with --json


def test_a_failed_case_exits_1_and_an_ok_one_0_with_and_without_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import pandas as pd

    import micromacro.studies.comparison as comparison
    import micromacro.studies.scenarios as scenarios
    import micromacro.studies.sweep as sweep_package
    from micromacro.results.status import Status
    from micromacro.studies.sweep.store import SweepResult

    path = str(scenario_file(tmp_path))
    for status, expected in ((Status.ERROR, 1), (Status.DIVERGED, 1), (Status.OK, 0)):
        monkeypatch.setattr(scenarios, "run", lambda sc, status=status: scenarios.Outcome(sc.name, status, "stand-in"))
        monkeypatch.setattr(
            comparison, "compare", lambda cases, status=status: [{"case": "fig3a", "status": str(status)}]
        )
        summary = {"points": 2, "statuses": {str(status): 2}, "ran": 2, "resumed": 0, "all_failed": expected == 1,
                   "median_final_error_m": None}  # fmt: skip
        table = pd.DataFrame({"message": ["stand-in", "stand-in"]})
        monkeypatch.setattr(
            sweep_package, "sweep", lambda *a, summary=summary, table=table, **k: SweepResult(table, summary)
        )
        for argv in (
            ["run", path, "--out", str(tmp_path / "o")],
            ["reproduce", path, "--out", str(tmp_path / "o")],
            ["compare", path],
            ["sweep", path, "--vary", "kp=50:100:2", "--out", str(tmp_path / "sw")],
        ):
            codes = []
            for json_flag in ([], ["--json"]):
                codes.append(cli.main([*argv, *json_flag]))
                capsys.readouterr()
            assert codes == [expected, expected], (argv[0], status, codes)


@pytest.mark.slow
def test_a_case_that_fails_for_real_exits_1_with_and_without_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """fig3a marked infeasible runs to completion: status error, exit 1 either way."""
    path = str(
        scenario_file(
            tmp_path,
            replace={
                'expect = "ok"': 'expect = "infeasible"',
                "settle = 15.0": "settle = 2.0",
                "velocity = 1e-6": "velocity = 1e-2",
            },
        )
    )
    assert cli.main(["run", path, "--out", str(tmp_path / "o"), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)["cases"]["fig3a"]
    assert report["status"] == "error" and "marked infeasible but ran to completion" in report["message"]
    assert cli.main(["run", path, "--out", str(tmp_path / "o")]) == 1


def test_the_docs_state_the_exit_codes_and_the_budgets(tmp_path: Path) -> None:
    """docs/cli.md: the exit codes, and each budget's key with its default (the constants)."""
    import tomllib

    from micromacro.studies.scenarios import BUDGETS

    text = (REPO / "docs" / "cli.md").read_text()
    assert "## Exit codes" in text and "## Work budgets" in text
    for status in ("| 0 |", "| 1 |", "| 2 |"):
        assert status in text
    for key, default in BUDGETS.items():
        row = next(line for line in text.splitlines() if line.startswith(f"| `{key}` |"))
        assert f"{default:,}".replace(",", " ") in row, (key, row)
    example = text.split("```toml\n", 1)[1].split("```", 1)[0]  # the [budget] example loads
    path = scenario_file(tmp_path, extra="\n" + example)
    assert (
        Scenario.load(str(path)).budget("max_segment_joints") == tomllib.loads(example)["budget"]["max_segment_joints"]
    )
