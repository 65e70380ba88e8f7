"""The package's shape, read from the source with ``ast``: no import cycles, the core never
imports the viewer, and no module reads another module's private attributes."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "src" / "micromacro"
VIEWER = ROOT / "viz"


def _modules() -> dict[str, Path]:
    """Module name -> file, for the core (``micromacro.*``) and the viewer (``micromacro.viz.*``)."""
    out = {}
    for base, prefix in ((CORE, "micromacro"), (VIEWER, "micromacro.viz")):
        for f in sorted(base.rglob("*.py")):
            parts = list(f.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix, *parts])] = f
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _imports(name: str) -> set[str]:
    """The project modules ``name`` imports anywhere in its file (functions included, not
    ``if TYPE_CHECKING:`` blocks, which do not run)."""
    tree = ast.parse(MODULES[name].read_text())
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for child in node.body for n in ast.walk(child)}
    package = name if _is_package(name) else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found |= {f"{mod}.{a.name}" for a in node.names}  # ``from . import kernels``
    return {m for m in found if m in MODULES and m != name}


def _graph() -> dict[str, set[str]]:
    graph = {name: _imports(name) for name in MODULES}
    for name in MODULES:  # importing a.b.c runs a/__init__ and a/b/__init__ first
        parts = name.split(".")
        for i in range(1, len(parts)):
            parent = ".".join(parts[:i])
            if parent in MODULES and parent != name:
                graph[name].add(parent)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan's algorithm); a
    package importing its own submodules in ``__init__`` is not a cycle by itself, because the
    submodule's implicit dependency on its parent package is satisfied once the parent runs."""
    edges = {a: {b for b in bs if not (a.startswith(b + ".") and _is_package(b))} for a, bs in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_the_package():
    """The walk finds the modules and their imports (a walk that found nothing would pass)."""
    graph = _graph()
    assert len(MODULES) > 30
    assert "micromacro.simulation.kernels" in graph["micromacro.simulation.loop"]
    assert "micromacro.model.robot" in graph["micromacro.viz.scene"]


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_the_core_never_imports_the_viewer():
    bad = {
        name: sorted(m for m in deps if m.startswith("micromacro.viz"))
        for name, deps in _graph().items()
        if not name.startswith("micromacro.viz")
    }
    assert {k: v for k, v in bad.items() if v} == {}
    for name, f in MODULES.items():  # nor meshcat, the viewer's own dependency
        if not name.startswith("micromacro.viz"):
            assert "meshcat" not in f.read_text(), name


_ACCESS = re.compile(r"(?<![\w.])([A-Za-z_][A-Za-z0-9_]*)\s*\.\s*(_[A-Za-z0-9][A-Za-z0-9_]*)\b")


def _private_reads(f: Path) -> list[str]:
    """``obj._name`` where ``_name`` is not defined in this file (no ``def _name``, no
    ``self._name = ...``, no module-level ``_name``) and ``obj`` is not a third-party module
    imported here: a read of another project module's private attribute. Dunder names are public
    protocol."""
    tree = ast.parse(f.read_text())
    own: set[str] = set()
    third_party: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.Import):
            third_party |= {
                (a.asname or a.name).split(".")[0] for a in node.names if not a.name.startswith("micromacro")
            }
        elif isinstance(node, ast.ImportFrom) and not node.level and not (node.module or "").startswith("micromacro"):
            third_party |= {a.asname or a.name for a in node.names}
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_") or node.attr.startswith("__"):
            continue
        if node.attr in own:
            continue
        root = node.value
        while isinstance(root, ast.Attribute):
            root = root.value
        if isinstance(root, ast.Name) and root.id in third_party:
            continue
        out.append(f"{f.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    return out


def test_the_private_read_finder_finds_one(tmp_path):
    f = ROOT / "tests" / "test_architecture.py"  # this file: ``self._x`` is allowed, ``obj._x`` is not
    src = tmp_path / "m.py"
    src.write_text(
        "import argparse\nfrom micromacro import robot\n\n\nclass A:\n    def f(self, other: argparse._Action):\n"
        "        self._x = 1\n        return self._x + other._x + other._y + robot._frame(0)\n"
    )
    assert [r.split(": ", 1)[1] for r in _private_reads_at(src)] == ["other._y", "robot._frame"]
    assert f.exists()


def _private_reads_at(f: Path) -> list[str]:
    global ROOT
    saved, ROOT = ROOT, f.parent
    try:
        return _private_reads(f)
    finally:
        ROOT = saved


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_reads_another_modules_privates(name):
    assert _private_reads(MODULES[name]) == []


def test_importing_micromacro_writes_no_environment_and_computes_on_one_blas_thread():
    """``import micromacro`` leaves os.environ alone; the library's computing functions run with
    one BLAS thread and give the caller's limit (two threads here) back."""
    import json
    import os
    import subprocess
    import sys

    code = """
import json, os
before = dict(os.environ)
import micromacro
assert dict(os.environ) == before, "import micromacro changed the environment"
import numpy
from threadpoolctl import threadpool_info
from micromacro.threads import one_blas_thread

def blas():
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

outside = blas()
inside = one_blas_thread(blas)()
print(json.dumps([outside, inside, blas()]))
"""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")} | {"OPENBLAS_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    outside, inside, after = json.loads(out.stdout)
    assert outside and all(n == 2 for n in outside)
    assert all(n == 1 for n in inside)
    assert after == outside


@pytest.mark.parametrize("path", sorted((ROOT / "benchmarks").glob("*.py")), ids=lambda p: p.name)
def test_no_benchmark_reads_the_librarys_privates(path):
    assert _private_reads(path) == []
