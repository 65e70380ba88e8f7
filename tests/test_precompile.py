"""The first run's compilation split over two processes (micromacro.simulation.precompile, on by
default, MICROMACRO_BACKGROUND_COMPILE=0 switches it off): the second process really
writes the integration's kernels into the shared cache, for exactly the argument types the first
process then uses (it loads them, compiling none of them again)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, sys
from micromacro.simulation import kernels, precompile
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario
import numpy as np
plant, _, controller = Scenario.load("fig3a").build()
loop = ClosedLoop(plant, controller, controller.path)  # the warm-up (and the second process)
x = np.concatenate([loop.plant_configuration(controller.reference.configuration(0.0)), np.zeros(loop.n)])
jac = loop.structured_jacobian(0.0, x)
stats = kernels.structured_jacobian.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                  "finite": bool(np.isfinite(jac).all()), "wanted_after": precompile.wanted()}))
"""


def _probe(cache: str, background: bool) -> dict[str, object]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, MICROMACRO_BACKGROUND_COMPILE="1" if background else "0")
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.slow  # two fresh compilations of the closed loop's kernels (a minute or more each)
def test_the_second_process_compiles_the_jacobian_the_first_one_loads(tmp_path):
    parallel = _probe(str(tmp_path / "parallel"), background=True)
    assert parallel["finite"]
    assert parallel["misses"] == 0 and parallel["hits"] >= 1  # loaded from what the second process wrote
    assert parallel["wanted_after"] is False  # cached now: no second process next time
    serial = _probe(str(tmp_path / "serial"), background=False)
    assert serial["misses"] >= 1 and serial["hits"] == 0  # the same loop compiles it itself


def test_on_by_default_where_it_pays_and_off_when_switched_off(monkeypatch):
    """On unless switched off, with two cores, outside multiprocessing's children, the Jacobian
    not cached (here it is cached by the session's warm-up: pretend it is not)."""
    import multiprocessing

    from micromacro.simulation import precompile

    monkeypatch.setattr(precompile, "_has_cached_overloads", lambda dispatcher: False)
    monkeypatch.setattr(precompile.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.delenv(precompile.ENV, raising=False)
    assert precompile.wanted() is True
    for off in ("0", "false", "off"):
        monkeypatch.setenv(precompile.ENV, off)
        assert precompile.wanted() is False
    monkeypatch.setenv(precompile.ENV, "1")
    assert precompile.wanted() is True
    monkeypatch.setattr(precompile.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert precompile.wanted() is False  # one core: nothing to run it on
    monkeypatch.setattr(precompile.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())
    assert precompile.wanted() is False  # a pool's or Dask's worker: its siblings compile too


def test_off_when_the_jacobian_is_cached(monkeypatch):
    """The session's warm-up has cached the structured Jacobian: no second process."""
    from micromacro.simulation import precompile

    monkeypatch.delenv(precompile.ENV, raising=False)
    assert precompile.wanted() is False


def test_no_second_process_for_a_loop_without_a_structured_jacobian():
    """Integral action or adaptation (extra states) and engines without derivatives use finite
    differences of the right-hand side: nothing for a second process to compile, none started."""
    from types import SimpleNamespace

    from micromacro.simulation import precompile
    from micromacro.simulation.loop import ClosedLoop

    def loop_like(size: int, n: int, derivatives: object) -> SimpleNamespace:
        """A stand-in with the loop's own rule (ClosedLoop.jacobian_engine) for its sizes and engine."""
        loop = SimpleNamespace(size=size, n=n, _derivatives=derivatives)
        loop.jacobian_engine = ClosedLoop.jacobian_engine.fget(loop)
        return loop

    with_derivatives = SimpleNamespace(derivatives=lambda *a: ())
    assert precompile.start(loop_like(14, 6, with_derivatives)) is None
    assert precompile.start(loop_like(12, 6, None)) is None
