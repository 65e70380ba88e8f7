"""One of each (issue 28): the version written once (pyproject.toml, read back from the installed
metadata) and CITATION.cff agreeing with it; no module of the package importing its ``__init__``
(the package's names import the modules, never the other way); docs/layout.md naming every module
of the tree and nothing that is not in it."""

from __future__ import annotations

import ast
import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import micromacro

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "src" / "micromacro"
VIEWER = ROOT / "viz"


def test_the_version_is_the_package_metadatas_and_citation_cff_agrees():
    written = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert micromacro.__version__ == version("micromacro") == written
    cff = re.search(r"^version:\s*\"?([^\"\s]+)\"?\s*$", (ROOT / "CITATION.cff").read_text(), re.M)
    assert cff is not None, "CITATION.cff has no version line"
    assert cff.group(1) == written, f"CITATION.cff says {cff.group(1)}, pyproject.toml {written}"


def _imports_package_root(file: Path, depth: int) -> list[str]:
    """The lines of ``file`` (``depth`` packages below micromacro) importing micromacro's
    ``__init__`` itself: ``from micromacro import x``, ``import micromacro``, or a relative import
    that climbs to the root (``from .. import x`` two levels down) naming no module."""
    found = []
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module == "micromacro":
                found.append(ast.unparse(node))
            elif node.level == depth + 1 and node.module is None:
                found.append(ast.unparse(node))
        elif isinstance(node, ast.Import) and any(a.name == "micromacro" for a in node.names):
            found.append(ast.unparse(node))
    return found


def test_no_module_imports_the_packages_init():
    offenders = {}
    for f in sorted(CORE.rglob("*.py")):
        rel = f.relative_to(CORE)
        if rel == Path("__init__.py"):
            continue
        depth = len(rel.parts) - 1  # packages between micromacro and the file
        if found := _imports_package_root(f, depth):
            offenders[str(rel)] = found
    for f in sorted(VIEWER.rglob("*.py")):  # installed as micromacro.viz: one level below the root
        depth = len(f.relative_to(VIEWER).parts)
        if found := [s for s in _imports_package_root(f, depth) if not s.startswith("import micromacro")]:
            offenders[f"viz/{f.relative_to(VIEWER)}"] = found
    assert not offenders, f"modules importing micromacro's __init__: {offenders}"


def _layout_block() -> str:
    text = (ROOT / "docs" / "layout.md").read_text()
    block = re.search(r"```text\n(.*?)```", text, re.S)
    assert block is not None, "docs/layout.md has no ```text tree"
    return block.group(1)


def test_layout_names_every_module_and_only_those():
    block = _layout_block()
    named = set(re.findall(r"\b([a-z_][a-z0-9_]*)\.py\b", block))
    cli = re.search(r"cli/\s+one module per command \(([^)]*)\)", block)
    listed_commands = set(re.findall(r"[a-z_]+", cli.group(1))) if cli else set()
    missing = []
    for f in sorted(CORE.rglob("*.py")):
        rel = f.relative_to(CORE)
        if f.name == "__init__.py" and len(rel.parts) > 1:
            continue  # a subpackage is named by its directory
        if rel.parts[0] == "cli" and f.stem in listed_commands:
            continue
        if f.stem not in named:
            missing.append(str(rel))
    assert not missing, f"docs/layout.md does not name: {missing}"
    stems = {f.stem for base in (CORE, VIEWER, ROOT / "tests", ROOT / "benchmarks") for f in base.rglob("*.py")}
    stale = sorted(n for n in named if n not in stems)
    assert not stale, f"docs/layout.md names modules that do not exist: {stale}"
    dirs = {d.name for d in CORE.rglob("*") if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))}
    for d in dirs:
        assert re.search(rf"\b{d}/", block), f"docs/layout.md does not name the package {d}/"


def test_every_package_of_the_tree_is_installed():
    """pyproject.toml lists the packages setuptools installs: each package directory of src/ is
    there (a new subpackage left out works editable and breaks a plain install)."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tree = {".".join(("micromacro", *f.parent.relative_to(CORE).parts)) for f in CORE.rglob("__init__.py")}
    assert tree <= listed, f"not installed: {sorted(tree - listed)}"


def test_no_module_over_600_lines():
    """A module a maintainer can read in one sitting (issue 28): split one that grows past 600."""
    sizes = {str(f.relative_to(ROOT)): len(f.read_text().splitlines()) for f in sorted(CORE.rglob("*.py"))}
    long = {name: n for name, n in sizes.items() if n > 600}
    assert not long, f"modules over 600 lines: {long}"
