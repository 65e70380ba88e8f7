"""The tutorials (docs/tutorials/*.md, MyST Markdown notebooks) execute without error, as a
reader would run them: read by jupytext, executed cell by cell by nbclient in a fresh Python
kernel, in a temporary working directory. Their outputs are never written back (the repository
holds the Markdown sources only); the site build executes them into the pages (tests/test_docs_site.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((REPO / "docs" / "tutorials").glob("*.md"))
NOTEBOOKS = [p for p in TUTORIALS if p.read_text().startswith("---\njupytext:")]


def test_there_are_at_least_three_tutorials_and_the_index_lists_them():
    names = {p.stem for p in NOTEBOOKS}
    assert {"paper-arm", "your-robot", "sweep"} <= names
    index = (REPO / "docs" / "tutorials" / "index.md").read_text()
    assert all(f"\n{name}\n" in index for name in names)


# each tutorial runs a kernel and whole simulations (the sweep one a Dask cluster): the slow tier,
# as the site build that executes them too (tests/test_docs_site.py)
@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_tutorial_executes(path, tmp_path, monkeypatch):
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    nb = jupytext.read(path)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{path.name} has no code cells"
    assert not any(c.get("outputs") for c in code), "outputs are not committed"
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    monkeypatch.setenv("PYDEVD_DISABLE_FILE_VALIDATION", "1")
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError naming the cell and the traceback
    errors = [o for c in code for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors
    assert all(c.get("execution_count") for c in code)  # every cell ran
    assert os.listdir(tmp_path), "the tutorials write their files in the working directory"
