"""Hardening of the data the library reads and writes (issue 16): a result's two files are one
unit, a file that is not a result is refused in one line, and a scenario's name is a plain file
name. (The URDF graph checks are in ``test_model_errors.py``.)"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from micromacro.exceptions import ResultFileError
from micromacro.results.result import SimulationResult
from micromacro.results.schema import ARRAYS, EMBEDDED_METADATA, RUN_ID

WHAT_A_RESULT_IS = "a result file is the .npz written by SimulationResult.save, with its .json beside it"


def small_result(counter: int, rows: int = 4) -> SimulationResult:
    """A result whose every array and whose metadata ``counter`` hold ``counter``."""
    return SimulationResult(
        **{k: np.full((rows, 3), float(counter)) for k in ARRAYS}, metadata={"counter": counter, "note": "x"}
    )


def on_disk(npz: Path) -> tuple[int, str | None, int | None, str | None]:
    """(counter of the .json, its run id, counter of the .npz's arrays, the .npz's embedded run
    id), read straight from the files, not through the library's reader."""
    meta = json.loads(npz.with_suffix(".json").read_text())
    with np.load(npz, allow_pickle=False) as z:
        counter = int(z["t"][0, 0])
        embedded = json.loads(str(z[EMBEDDED_METADATA][()])) if EMBEDDED_METADATA in z.files else {}
    assert embedded.get("counter", counter) == counter  # the .npz's own copy agrees with its arrays
    return meta["counter"], meta.get(RUN_ID), counter, embedded.get(RUN_ID)


# ---------------------------------------------------------------- a result is one unit
def test_a_saved_pair_shares_one_run_id_and_reads_back(tmp_path):
    npz = small_result(3).save(tmp_path / "r")
    assert npz == tmp_path / "r.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.npz"]  # no temporary left
    json_counter, json_run, npz_counter, npz_run = on_disk(npz)
    assert (json_counter, npz_counter) == (3, 3) and json_run is not None and json_run == npz_run
    back = SimulationResult.load(npz)
    assert back.metadata == {"counter": 3, "note": "x", RUN_ID: json_run}
    np.testing.assert_array_equal(back.q, np.full((4, 3), 3.0))
    assert on_disk(back.save(tmp_path / "again.npz"))[1] != json_run  # every save is a new run


def _mixed_pair(tmp_path: Path, json_from: Path, npz_from: Path) -> Path:
    mixed = tmp_path / "mixed.npz"
    shutil.copyfile(npz_from, mixed)
    shutil.copyfile(json_from.with_suffix(".json"), mixed.with_suffix(".json"))
    return mixed


def test_a_json_and_npz_from_different_saves_are_refused(tmp_path):
    """What an interrupted save leaves (the new .json beside the previous .npz), and the other way
    round: refused in one line naming both files and both run ids."""
    old = small_result(1).save(tmp_path / "old.npz")
    new = small_result(2).save(tmp_path / "new.npz")
    for json_from, npz_from in ((new, old), (old, new)):
        mixed = _mixed_pair(tmp_path, json_from, npz_from)
        with pytest.raises(ResultFileError) as e:
            SimulationResult.load(mixed)
        json_run, npz_run = on_disk(json_from)[1], on_disk(npz_from)[3]
        assert str(e.value) == (
            f"{mixed.with_suffix('.json')} and {mixed} are not from the same save (run id {json_run} in the .json, "
            f"{npz_run} in the .npz): a save was interrupted or one file replaced; save the result again"
        )
        assert e.value.path == str(mixed)


def _write_old_format(npz: Path, counter: int) -> None:
    """A pair as written before run ids: the arrays alone in the .npz, the .json without run id."""
    np.savez(npz, **{k: np.full((4, 3), float(counter)) for k in ARRAYS})
    npz.with_suffix(".json").write_text(json.dumps({"counter": counter}))


def test_an_old_pair_without_run_ids_still_loads_and_an_old_half_is_refused(tmp_path):
    old = tmp_path / "old.npz"
    _write_old_format(old, 5)
    back = SimulationResult.load(old)
    assert back.metadata == {"counter": 5} and back.t[0, 0] == 5.0
    new = small_result(6).save(tmp_path / "new.npz")
    for json_from, npz_from in ((new, old), (old, new)):  # one file has a run id, the other none
        with pytest.raises(ResultFileError, match=r"are not from the same save \(run id (none|\w{32}) in the .json"):
            SimulationResult.load(_mixed_pair(tmp_path, json_from, npz_from))


def test_a_result_without_its_json_loads_with_empty_metadata(tmp_path):
    """As before run ids: the .json is the metadata (the viewer then reports 'no robot model')."""
    npz = small_result(4).save(tmp_path / "r.npz")
    npz.with_suffix(".json").unlink()
    assert SimulationResult.load(npz).metadata == {}


_SAVE_LOOP = """
import sys
import numpy as np
from micromacro.results.result import SimulationResult
from micromacro.results.schema import ARRAYS

out, rows, i = sys.argv[1], 20000, 0
while True:  # every save differs: the counter is in the metadata and in every array
    arrays = {k: np.full((rows, 3), float(i)) for k in ARRAYS}
    SimulationResult(**arrays, metadata={"counter": i}).save(out)
    if i == 0:
        print("saved", flush=True)
    i += 1
"""


@pytest.mark.slow
def test_a_save_killed_at_any_time_never_leaves_a_pair_that_loads_wrong(tmp_path):
    """A process saves a changing result in a loop and is killed (SIGKILL) at a random time, 20
    times (seeded). After each kill ``load`` returns one whose .json and .npz agree (read from the
    disk after the load: a save killed between its two renames is rolled forward by the load,
    issue 30); a disagreeing pair is never accepted. (tests/test_bad_inputs_30.py kills saves at
    every step too and checks that the result is the previous or the new one.)"""
    if not hasattr(signal, "SIGKILL"):
        pytest.skip("needs SIGKILL")
    rng = random.Random(16)
    for trial in range(20):
        npz = tmp_path / f"trial{trial}" / "r.npz"
        child = subprocess.Popen(
            [sys.executable, "-c", _SAVE_LOOP, str(npz)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
        )
        try:
            line = child.stdout.readline()  # type: ignore[union-attr]
            assert line == "saved\n", child.stderr.read()  # type: ignore[union-attr]
            time.sleep(rng.uniform(0.0, 0.3))  # [s] when to kill it: seeded, so every run does the same
        finally:
            child.kill()  # SIGKILL: no cleanup, no finally blocks in the child
            child.communicate()
        back = SimulationResult.load(npz)
        json_counter, json_run, npz_counter, npz_run = on_disk(npz)
        assert json_counter == npz_counter and json_run == npz_run, f"trial {trial}: accepted a mismatched pair"
        assert back.metadata["counter"] == int(back.t[0, 0]) == npz_counter


# ---------------------------------------------------------------- a file that is not a result
def _not_results(tmp_path: Path) -> dict[str, Path]:
    text = tmp_path / "text.npz"
    text.write_text("t,q\n0,1\n")
    npy = tmp_path / "array.npz"
    with npy.open("wb") as f:
        np.save(f, np.zeros(3))
    pickled = tmp_path / "pickled.npz"
    with pickled.open("wb") as f:
        np.save(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    result = small_result(1).save(tmp_path / "real.npz")
    other_zip = tmp_path / "other.npz"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("readme.txt", "hello")
    objects = tmp_path / "objects.npz"
    np.savez(objects, **{k: np.zeros(4) for k in ARRAYS[:-1]}, reach_fraction=np.array([{}] * 4, dtype=object))
    truncated = tmp_path / "truncated.npz"
    data = result.read_bytes()
    truncated.write_bytes(data[: len(data) // 2] + data[-200:])  # the index survives, the arrays do not
    return {
        "text": text,
        "npy": npy,
        "pickled-npy": pickled,
        "the-json": result.with_suffix(".json"),
        "other-zip": other_zip,
        "object-array": objects,
        "truncated": truncated,
    }


@pytest.mark.parametrize(
    ("kind", "says"),
    [
        ("text", "is not a result file or is corrupt (it is not an .npz archive)"),
        ("npy", "is not a result file or is corrupt (it is not an .npz archive)"),
        ("pickled-npy", "is not a result file or is corrupt (it is not an .npz archive)"),
        ("the-json", "is not a result file or is corrupt (it is not an .npz archive)"),
        ("other-zip", "is not a micromacro result: missing t, q, v, U, C,"),
        ("object-array", "is corrupt: its array 'reach_fraction' cannot be read"),
        ("truncated", "is corrupt: its"),
    ],
)
def test_a_file_that_is_not_a_result_is_refused_in_one_line(tmp_path, kind, says):
    path = _not_results(tmp_path)[kind]
    with pytest.raises(ResultFileError) as e:
        SimulationResult.load(path)
    message = str(e.value)
    assert message.startswith(f"{path} {says}") and message.endswith(WHAT_A_RESULT_IS), message
    assert "\n" not in message and "allow_pickle" not in message and "pickled data" not in message
    assert e.value.path == str(path)


# ---------------------------------------------------------------- scenario names
NAME_FORM = (
    "a plain file name of 1-100 printable characters, no path separator, not '.' or '..', not starting with a "
    "dot (best from A-Z a-z 0-9 . _ + -)"
)


def scenario_file(directory: Path, name: object | None, stem: str = "case") -> Path:
    """A minimal scenario file (``name`` left out when None); loading it reads no robot."""
    from micromacro.studies.scenarios import models_dir

    line = "" if name is None else f"name = {json.dumps(name)}\n"
    path = directory / f"{stem}.toml"
    path.write_text(f'{line}robot = "{(models_dir() / "micro_macro_4link.urdf").as_posix()}"\n')
    return path


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        ("../../x", "holds a path separator"),
        ("/tmp/x", "holds a path separator"),
        ("sub/case", "holds a path separator"),
        ("sub\\case", "holds a path separator"),
        (".", "is a directory name"),
        ("..", "is a directory name"),
        (".hidden", "starts with a dot (a hidden file)"),
        ("", "is empty"),
        ("tab\there", "holds a non-printable character"),
        ("x" * 101, "is 101 characters long"),
        (3, "is not a string (int)"),
    ],
)
def test_a_scenario_name_that_is_not_a_plain_file_name_is_refused(tmp_path, name, problem):
    from micromacro.exceptions import ScenarioError
    from micromacro.studies.scenarios import Scenario

    path = scenario_file(tmp_path, name)
    with pytest.raises(ScenarioError) as e:
        Scenario.load(str(path))
    shown = f"{name[:40]!r}..." if isinstance(name, str) and len(name) > 100 else repr(name)
    assert str(e.value) == (
        f"{path}: name = {shown} {problem}; a scenario's name is the file name of its results: use {NAME_FORM}"
    )
    assert (e.value.scenario, e.value.key) == (str(path), "name")
    with pytest.raises(ScenarioError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        Scenario(name=name, data={}, source=path)  # type: ignore[arg-type]  # built in code, not loaded


def test_a_name_taken_from_the_file_name_is_checked_too(tmp_path):
    from micromacro.exceptions import ScenarioError
    from micromacro.studies.scenarios import Scenario

    path = scenario_file(tmp_path, None, stem=".hidden")
    with pytest.raises(ScenarioError, match=r"the name '\.hidden' \(the file's own: it has no 'name' key\) starts"):
        Scenario.load(str(path))


@pytest.mark.parametrize("name", ["fig3a", "ur5-flex", "case_1.2+b", "x" * 100, "a b"])
def test_a_plain_scenario_name_loads(tmp_path, name):
    from micromacro.studies.scenarios import Scenario

    assert Scenario.load(str(scenario_file(tmp_path, name))).name == name


def test_reproduce_refuses_a_name_that_would_write_outside_out(tmp_path, capsys):
    """The bug: ``name = "../x"`` wrote x.npz, x.json and x.png beside ``--out``, not in it."""
    from micromacro.cli import main

    (tmp_path / "cases").mkdir()
    path = scenario_file(tmp_path / "cases", "../escaped")
    assert main(["reproduce", str(path), "--out", str(tmp_path / "cases" / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: name = '../escaped' holds a path separator" in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["case.toml", "cases"]  # nothing written


def test_two_scenarios_with_one_name_are_refused(tmp_path):
    from micromacro.exceptions import ScenarioError
    from micromacro.studies.scenarios import Scenario, check_unique_names

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = Scenario.load(str(scenario_file(tmp_path / "a", "fig3a")))
    same = Scenario.load(str(scenario_file(tmp_path / "b", "fig3a")))
    other_case = Scenario.load(str(scenario_file(tmp_path / "b", "Fig3A", stem="upper")))
    unique = Scenario.load(str(scenario_file(tmp_path / "b", "fig3b", stem="other")))
    check_unique_names([first, unique])  # distinct names pass
    tail = (
        "; each case's results are written to <out>/<name>.npz, so every name must be unique (names that differ "
        "only in case count as one)"
    )
    cases = [
        ([first, unique, same], f"two scenarios are named 'fig3a': {first.source} and {same.source}{tail}"),
        (
            [first, other_case],
            f"two scenarios are named 'fig3a' and 'Fig3A': {first.source} and {other_case.source}{tail}",
        ),
        ([first, first], f"scenario 'fig3a' ({first.source}) is given twice{tail}"),
    ]
    for scenarios, message in cases:
        with pytest.raises(ScenarioError) as e:
            check_unique_names(scenarios)
        assert str(e.value) == message
        assert e.value.key == "name"


def test_reproduce_refuses_two_cases_with_one_name_before_any_work(tmp_path, capsys):
    """``micromacro reproduce fig3a fig3a``: exit 2, one line, nothing written."""
    from micromacro.cli import main

    out = tmp_path / "out"
    assert main(["reproduce", "fig3a", "fig3a", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scenario 'fig3a'" in err and "is given twice" in err
    assert not out.exists()


def test_a_result_prints_in_one_short_line(tmp_path):
    """repr(result) names the span, the sizes and the errors instead of every array and the URDF."""
    import numpy as np

    from micromacro.results.result import SimulationResult
    from micromacro.results.schema import ARRAYS

    n, N = 6, 2001
    arrays = {k: np.zeros((N, 3)) for k in ARRAYS}
    arrays |= {"t": np.linspace(0.0, 20.0, N), "q": np.zeros((N, n)), "v": np.zeros((N, n))}
    arrays |= {k: np.zeros(N) for k in ("mtilde_sigma_min", "mtilde_cond", "reach_fraction")}
    delta = np.zeros((N, 2))
    delta[100] = (3e-3, 4e-3)
    delta[-1] = (0.0, 1e-6)
    arrays |= {"delta": delta, "ddelta": np.zeros((N, 2)), "U": np.zeros((N, 2)), "C": np.zeros((N, 2))}
    r = SimulationResult(**arrays, metadata={"urdf_xml": "x" * 50_000, "scenario": {"name": "fig6a"}})
    text = repr(r)
    assert text == (
        "SimulationResult('fig6a', t = 0..20 s, 2001 samples, 6 coordinates, peak error 0.005 m, final error 1e-06 m)"
    )


def test_a_compensation_prints_in_one_short_line():
    import numpy as np

    from micromacro.studies.compensation import Compensation

    c = Compensation(
        delta_st=np.array([0.0216, -0.001]), delta_ss=None, G1=np.array([12.5, 3.0]), G2=None, runs={"uncompensated": 0}
    )
    assert repr(c) == (
        "Compensation(delta_st=[0.0216, -0.001] m, delta_ss=None m, G1=[12.5, 3] N m, G2=None N m, "
        "runs=['uncompensated'])"
    )
