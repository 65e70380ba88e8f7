"""Work the test session does once, not once per file or per worker (imported by conftest.py).

- Before the workers start (``pytest_configure`` on the xdist controller, or the only process),
  numba's disk cache is warmed: ``python -m micromacro.studies.warm`` compiles the closed
  loop's kernels of fig3a (its right-hand side and its integration's kernels) once. The workers
  then load them, where each would otherwise compile the same kernels itself.
- ``paper_outcome(case)``: a paper case's :func:`~micromacro.studies.scenarios.run` outcome, run by
  the first test of the session that asks for it (in whichever worker) and shared with the others
  through the session's common temporary directory (pickled, behind a file lock).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed the cache
        return
    if os.environ.get("MICROMACRO_TEST_WARM", "1") == "0":
        return
    done = subprocess.run(
        [sys.executable, "-m", "micromacro.studies.warm", "fig3a"],
        capture_output=True,
        text=True,
        timeout=1200,
        check=False,
    )
    if done.returncode != 0:  # not fatal: the tests compile what they need, and report what fails
        sys.stderr.write(f"warming numba's cache failed (the tests compile as they go):\n{done.stderr[-3000:]}\n")


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with path.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def paper_outcome(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], object]:
    """``paper_outcome(case)``: ``run(case)`` of a shipped case, once per test session."""
    from micromacro.studies.scenarios import run

    root = tmp_path_factory.getbasetemp()
    shared = (root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root) / "paper-outcomes"
    shared.mkdir(exist_ok=True)
    memo: dict[str, object] = {}

    def get(case: str) -> object:
        if case not in memo:
            file = shared / f"{case}.pickle"
            with _locked(shared / f"{case}.lock"):
                if file.exists():
                    memo[case] = pickle.loads(file.read_bytes())
                else:
                    memo[case] = outcome = run(case)
                    tmp = file.with_suffix(".partial")
                    tmp.write_bytes(pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL))
                    tmp.replace(file)
        return memo[case]

    return get
