"""The documentation: every code block of the README and the docs is executed or marked, the
site builds with warnings as errors and no broken internal link, and the objects a notebook
prints have short representations.

The code-block convention (README.md, CONTRIBUTING.md, CHANGELOG.md, docs/**/*.md):

* every ```python block is executed: the blocks of one file in order, in one namespace
  (``__name__`` is ``"__docs__"``, so a script's ``if __name__ == "__main__":`` part is not run),
  in a temporary working directory in which ``models/`` is the repository's models directory;
* a block preceded immediately by a line ``<!-- not-run: reason -->`` is skipped;
* a ```bash / ```console / ```sh / ```shell block must be preceded by ``<!-- not-run: reason -->``
  or ``<!-- tested-by: tests/test_X.py -->``; the named test file must exist and either contain
  each of the block's commands (each line, its ``# comment`` and a ``$`` prompt removed, spaces
  collapsed) or read the page's marked blocks itself (it names the page and the marker).

The ```{code-cell} blocks of a MyST notebook outside docs/tutorials/ (docs/getting-started.md) are
run here in the same way; the tutorials (docs/tutorials/) are executed by tests/test_tutorials.py.
The site build, which executes every notebook into its page, is tested in tests/test_docs_site.py
(the slow tier).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
PYTHON = ("python", "py", "python3")
SHELL = ("bash", "console", "sh", "shell")
FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})\s*([^\s`]*)")
NOT_RUN = re.compile(r"^\s*<!--\s*not-run:\s*\S.*-->\s*$")
TESTED_BY = re.compile(r"^\s*<!--\s*tested-by:\s*(\S+)\s*-->\s*$")


def markdown_files() -> list[Path]:
    files = [REPO / "README.md", REPO / "CONTRIBUTING.md", REPO / "CHANGELOG.md"]
    files += sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)
    return [p for p in files if p.is_file()]


def code_blocks(path: Path) -> list[tuple[int, str, str, str]]:
    """(line of the opening fence (1-based), language, the line before the fence, code) of every
    fenced block of ``path`` (nested fences of another length are part of the outer block)."""
    lines = path.read_text().splitlines()
    blocks = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang = m.group(2), m.group(3).lower()
        before = lines[i - 1] if i > 0 else ""
        j = i + 1
        while j < len(lines) and not re.match(rf"^\s*{re.escape(fence[0])}{{{len(fence)},}}\s*$", lines[j]):
            j += 1
        blocks.append((i + 1, lang, before, "\n".join(lines[i + 1 : j])))
        i = j + 1
    return blocks


def rel(path: Path) -> str:
    return str(path.relative_to(REPO))


def _command_lines(code: str) -> list[str]:
    out = []
    for line in code.splitlines():
        line = re.sub(r"^\s*\$\s*", "", line)
        line = re.sub(r"\s+#.*$", "", line).strip()
        if line and not line.startswith("#"):
            out.append(" ".join(line.split()))
    return out


def test_the_block_parser_sees_fences_markers_and_languages(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "text\n<!-- not-run: needs a cluster -->\n```bash\ndask scheduler  # prints the address\n```\n"
        "````markdown\n```python\nnot code\n```\n````\n```python\nx = 1\n```\n"
    )
    blocks = code_blocks(page)
    assert [(b[0], b[1]) for b in blocks] == [(3, "bash"), (6, "markdown"), (11, "python")]
    assert NOT_RUN.match(blocks[0][2]) and not NOT_RUN.match(blocks[2][2])
    assert _command_lines(blocks[0][3]) == ["dask scheduler"]
    assert blocks[1][3].count("```") == 2  # the nested block stays inside the outer one


def _reads_page(source: str, page: Path) -> bool:
    """Whether a test's ``source`` reads the marked blocks of ``page`` itself: it names the page
    (``docs/x.md`` or ``"docs" / "x.md"``) and the marker that selects them."""
    parts = page.relative_to(REPO).parts
    named = "/".join(parts) in source or " / ".join(f'"{p}"' for p in parts) in source
    return named and "tested-by: tests/" in source


def test_every_shell_block_is_marked_and_its_test_runs_its_commands():
    problems = []
    for path in markdown_files():
        for line, lang, before, code in code_blocks(path):
            if lang not in SHELL or NOT_RUN.match(before):
                continue
            where = f"{rel(path)}:{line}"
            m = TESTED_BY.match(before)
            if not m:
                problems.append(f"{where}: a {lang} block needs <!-- not-run: reason --> or <!-- tested-by: FILE -->")
                continue
            test = REPO / m.group(1)
            if not test.is_file():
                problems.append(f"{where}: tested-by {m.group(1)}: no such file")
                continue
            source = test.read_text()
            if _reads_page(source, path):
                continue  # the test runs the page's marked blocks themselves (as written)
            text = " ".join(source.split())
            problems += [f"{where}: {m.group(1)} does not run {c!r}" for c in _command_lines(code) if c not in text]
    assert not problems, "\n".join(problems)


def _is_run(path: Path, lang: str, before: str) -> bool:
    """Whether this test runs a block: Python, or a notebook cell outside docs/tutorials/ (those
    are tests/test_tutorials.py's), not marked not-run."""
    cell = lang == "{code-cell}" and "tutorials" not in path.relative_to(REPO).parts
    return (lang in PYTHON or cell) and not NOT_RUN.match(before)


def _cell_code(code: str) -> str:
    """A notebook cell's code without its MyST options (leading ``:key: value`` lines)."""
    lines = code.splitlines()
    while lines and re.match(r"^:[\w-]+:", lines[0]):
        lines.pop(0)
    return "\n".join(lines)


def _python_files() -> list[Path]:
    return [p for p in markdown_files() if any(_is_run(p, lang, before) for _, lang, before, _ in code_blocks(p))]


RUNNER = """
import json, sys, traceback
blocks = json.load(open(sys.argv[1]))
ns = {"__name__": "__docs__"}
for where, code in blocks:
    try:
        exec(compile(code, where, "exec"), ns)
    except BaseException:
        print("FAILED " + where, file=sys.stderr)
        traceback.print_exc()
        sys.exit(1)
"""


@pytest.mark.parametrize("path", _python_files(), ids=rel)
def test_python_blocks_run(path, tmp_path):
    blocks = [
        (f"{rel(path)}:{line}", _cell_code(code))
        for line, lang, before, code in code_blocks(path)
        if _is_run(path, lang, before)
    ]
    work = tmp_path / "work"
    work.mkdir()
    (work / "models").symlink_to(REPO / "models")
    spec = tmp_path / "blocks.json"
    spec.write_text(json.dumps(blocks))
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, "-c", RUNNER, str(spec)], cwd=work, env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-4000:]


# ------------------------------------------------------------------------------ the site
# built and checked in tests/test_docs_site.py
@pytest.mark.parametrize("command", ["python -m sphinx -W --keep-going -b html docs docs/_build/html"])
def test_the_build_command_is_the_one_documented(command):
    for name in ("README.md", "CONTRIBUTING.md"):
        assert command in (REPO / name).read_text(), name


# ------------------------------------------------------------------------------ reprs
def _small_result(n: int = 40):
    from micromacro.results.result import SimulationResult

    t = np.linspace(0.0, 1.0, n)
    z2, z3 = np.zeros((n, 2)), np.zeros((n, 3))
    meta = {
        "coordinates": ["joint1", "joint2", "link1:mode1"],
        "controller": {"axes": [0, 1], "constraint_joints": ["joint2"]},
        "torque": {"actuators": ["joint1", "joint2"], "limit": [None, None]},
        "scenario": {"name": "demo"},
        "plant": {"urdf_xml": "<robot>" + "x" * 50_000 + "</robot>"},  # a URDF must not be printed
    }
    delta = np.column_stack([np.linspace(3e-3, 1e-6, n), np.linspace(-4e-3, 0.0, n)])
    return SimulationResult(
        t=t,
        q=np.zeros((n, 3)),
        v=np.zeros((n, 3)),
        U=np.zeros((n, 1)),
        C=np.zeros((n, 1)),
        delta=delta,
        ddelta=z2,
        ee=z3,
        desired=z3,
        macro_tip=z3,
        macro_tip_rigid=z3,
        reference_macro_tip=z3,
        mtilde_sigma_min=np.ones(n),
        mtilde_cond=np.ones(n),
        reach_fraction=np.full(n, 0.5),
        metadata=meta,
    )


def test_each_result_type_prints_in_a_few_lines():
    """SimulationResult, Compensation, a scenario's Outcome, SweepResult, and the robot and the
    controller: repr under 2000 characters, naming what matters, even with big arrays and URDFs."""
    import math

    import pandas as pd

    import micromacro as mm
    from micromacro.studies.compensation import Compensation
    from micromacro.studies.scenarios import Outcome
    from micromacro.studies.sweep import SweepResult

    res = _small_result(5000)
    comp = Compensation(
        delta_st=np.array([2e-2, -1e-3]),
        delta_ss=np.array([1e-3, 2e-5]),
        G1=np.array([1.2, -4.8]),
        G2=np.array([1.1, -4.6]),
        runs={"uncompensated": res, "G1": res, "G2": res},
    )
    outcome = Outcome("demo", "ok", result=res, summary=res.summary(), runs=comp.runs, wall_s=1.5)
    table = pd.DataFrame({"point": range(500), "final_error_m": np.linspace(0, 1, 500), "status": ["ok"] * 500})
    sweep = SweepResult(table, {"points": 500, "done": 500, "statuses": {"ok": 500}, "worst_final_error_m": 1.0})
    robot = mm.load_robot(REPO / "models" / "micro_macro_4link.urdf")
    ctrl = mm.ConstraintController(robot, mm.ArcPath(w=0.2 * math.pi))
    texts = {type(o).__name__: repr(o) for o in (res, comp, outcome, sweep, robot, ctrl)}
    for name, text in texts.items():
        assert len(text) < 2000 and text.count("\n") < 8, (name, len(text), text[:300])
        assert text.startswith(f"{name}("), text[:80]
    assert "final error 1e-06 m" in texts["SimulationResult"] and "'demo'" in texts["SimulationResult"]
    assert "5000 samples" in texts["SimulationResult"] and "xxxx" not in texts["SimulationResult"]
    assert "delta_st=[0.02, -0.001] m" in texts["Compensation"]
    assert "ok" in texts["Outcome"] and "runs ['G1', 'G2', 'uncompensated']" in texts["Outcome"]
    assert "500 points" in texts["SweepResult"] and "worst final error 1 m" in texts["SweepResult"]
    assert "link1 (EI 1120 N m^2" in texts["FlexibleRobot"] and "gravity on" in texts["FlexibleRobot"]
    assert "['joint3', 'joint4'] for axes xy" in texts["ConstraintController"]
    html = res._repr_html_()
    assert len(html) < 2000 and "<table>" in html and "final_error_m" in html


def test_to_dataframe_holds_every_array_with_named_columns_and_units():
    res = _small_result()
    df = res.to_dataframe()
    assert len(df) == 40
    np.testing.assert_array_equal(df["t"], res.t)
    np.testing.assert_array_equal(df["q:link1:mode1"], res.q[:, 2])
    np.testing.assert_array_equal(df[["delta_x", "delta_y"]].to_numpy(), res.delta)
    np.testing.assert_allclose(df["error"], np.hypot(res.delta[:, 0], res.delta[:, 1]), rtol=1e-15)
    assert df.attrs["units"]["q:joint1"] == "rad" and df.attrs["units"]["q:link1:mode1"] == "m"
    assert df.attrs["units"]["U:joint1"] == "N m" and df.attrs["units"]["C:joint2"] == "N m"
    assert set(df.attrs["units"]) == set(df.columns)
    # every array entry is a column: n coordinates twice, U, C, 2 x p delta, 5 x 3 points, 5 scalars
    assert len(df.columns) == 1 + 2 * 3 + 1 + 1 + 2 * 2 + 1 + 5 * 3 + 1 + 3


def test_dir_of_the_package_lists_its_public_names_only():
    """``dir(micromacro)`` (tab completion) shows every public name and none of the module's
    machinery; every listed name resolves (the lazy ones import their module)."""
    import inspect

    import micromacro as mm
    from micromacro import exceptions

    errors = {n for n, c in inspect.getmembers(exceptions, inspect.isclass) if issubclass(c, mm.MicromacroError)}
    lazy = set(mm.__getattr__.__globals__["_LAZY"])
    assert set(dir(mm)) == errors | lazy | {"__version__"}
    assert not {"TYPE_CHECKING", "annotations", "importlib", "exceptions", "_LAZY"} & set(dir(mm))
    assert all(getattr(mm, name) is not None for name in dir(mm))
