"""Issue 30 (nothing lost, nothing silent): the last bad inputs, atomic results, work budgets and
exit codes.

Every bad input here must give one line (no traceback) before any work, exit status 2 from the
command line; a result's save killed at any moment leaves the previous or the new complete result.
"""

from __future__ import annotations

import json
import os
import random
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
    """Run the command line in this process expecting bad input: status 2 and one line on stderr."""
    status = cli.main(argv)
    captured = capsys.readouterr()
    assert status == 2, captured.err
    return one_line_error(argv[0], captured.err)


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
    import re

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
