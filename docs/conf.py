"""Sphinx configuration of the micromacro documentation.

Build (warnings are errors):  python -m sphinx -W --keep-going -b html docs docs/_build/html

Why Sphinx: the CLI reference is generated from the argparse parsers themselves
(sphinx-argparse), the tutorials and the getting-started page are MyST Markdown notebooks (myst-nb,
jupytext's format), the API reference comes from the Google-style docstrings (autodoc + napoleon),
and the PyData theme is the look of the scientific Python projects this field's users know (NumPy,
pandas, Pinocchio's neighbours).

The notebooks are executed into the pages when the site is built (``nb_execution_mode = "cache"``:
each one once, kept in docs/_build/.jupyter_cache until its code changes; delete that directory
to re-run them against a changed library), each in a temporary working directory.
``-D nb_execution_mode=off`` builds the pages without outputs, in seconds.

Math is rendered by MathJax 3 served from the site itself (sphinx-mathjax-offline ships MathJax's
files and fonts in its wheel and copies them to ``_static/mathjax``): the pages load no script or
stylesheet from outside the site and read offline (tests/test_docs_site.py).
"""

from __future__ import annotations

from pathlib import Path

import micromacro

project = "micromacro"
author = "The micromacro developers"
copyright = "2026, the micromacro developers"
release = version = micromacro.__version__

extensions = [
    "myst_nb",  # Markdown pages and MyST Markdown notebooks (it loads myst_parser)
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax from the wheel, copied into _static/mathjax (no CDN)
    "sphinxarg.ext",
]

source_suffix = {".md": "myst-nb", ".rst": "restructuredtext"}
# _generated: pages included by others; _screenshots: the site's screenshots (PNG only)
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "sweep-fig6a/**", "_generated/**", "_screenshots/**"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 4  # [text](#a-heading) links work as on GitHub

nb_execution_mode = "cache"  # the notebooks' outputs on the pages; see the module docstring
nb_execution_timeout = 600
nb_execution_in_temp = True  # the notebooks write their files (results, figures) in a temporary directory
nb_execution_cache_path = "_build/.jupyter_cache"
nb_execution_raise_on_error = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "ignore-module-all": True}  # each name once, where it is defined
autosummary_generate = False  # the API pages are written by hand (no generated files in the tree)
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True
napoleon_attr_annotations = False  # the docstring says units and shapes; the NDArray annotations add noise

html_theme = "pydata_sphinx_theme"
html_title = "micromacro"  # short: the navbar keeps the search box on its first row
html_short_title = "micromacro"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 4,
    "navbar_align": "left",
    "footer_start": ["copyright"],
    "footer_end": ["version"],  # docs/_templates/version.html: the release, out of the navbar
}
templates_path = ["_templates"]
html_static_path = ["_static"]
html_css_files = ["micromacro.css"]
# The section navigation only where a section has pages: the top-level pages (no children) get no
# primary sidebar instead of an empty "Section Navigation" (exact names: a second wildcard pattern
# matching a page would be an error under -W).
_HERE = Path(__file__).resolve().parent
html_sidebars = {p.stem: [] for p in sorted(_HERE.glob("*.md"))}
# "ref.python": a name defined in two places (U, C of the loop and of its slots) is ambiguous, not broken
suppress_warnings = ["myst.header", "ref.python"]

# -- the docstrings as the project writes them ------------------------------------------------
# They are read in the terminal first: |x| is a norm (not an RST substitution), a section header
# may carry a note ("Attributes (N output times, ...):") and a ":" may introduce an indented
# block of equations. This hook makes that valid reStructuredText before napoleon reads it.
import re  # noqa: E402

_SECTION_WITH_NOTE = re.compile(r"^(\s*)(Args|Arguments|Attributes|Returns|Raises|Yields)\s*\((.+)\):\s*$")
_MANY_NAMES = re.compile(r"^(\s+)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)+):\s+(.*)$")
_SECTIONS = re.compile(r"^\s*(Args|Arguments|Attributes|Returns|Raises|Yields|Examples?|Notes?|Warns?):\s*$")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _rst_docstring(app, what, name, obj, options, lines):
    out: list[str] = []
    section: int | None = None  # the indent of the Args/Attributes header we are under
    for i, line in enumerate(lines):
        m = _SECTION_WITH_NOTE.match(line)
        if m:
            out += [f"{m.group(1)}{m.group(3)[0].upper()}{m.group(3)[1:]}.", "", f"{m.group(1)}{m.group(2)}:"]
            section = _indent(line)
            continue
        if _SECTIONS.match(line):
            section = _indent(line)
        elif line.strip() and section is not None and _indent(line) <= section:
            section = None
        many = _MANY_NAMES.match(line) if section is not None else None
        if many:  # "q, v: coordinates and rates" -> one entry per name (napoleon reads one)
            names = [n.strip() for n in many.group(2).split(",")]
            out += [f"{many.group(1)}{n}: {many.group(3)}" for n in names]
            continue
        stripped = line.lstrip()
        if stripped and not stripped.startswith(("| ", "+", "..")):
            line = line[: _indent(line)] + re.sub(r"(?<![\\`])\|", r"\\|", stripped)
        if line.rstrip().endswith(":") and not line.rstrip().endswith("::") and not _SECTIONS.match(line):
            rest = [x for x in lines[i + 1 :] if x.strip()]
            blank_next = i + 1 < len(lines) and not lines[i + 1].strip()
            if blank_next and rest and _indent(rest[0]) > _indent(line):
                line = line.rstrip() + ":"  # the indented block is a literal block
        out.append(line)
    lines[:] = out


# -- table cells ------------------------------------------------------------------------------
# A short cell (a number such as 3.11e-09, a case name such as fig3-paper-speed) must not wrap at
# its hyphens into a tall cell: such cells get the class "mm-nowrap" (docs/_static/micromacro.css);
# prose cells wrap as before.
_NOWRAP_CHARS = 24


def _nowrap_short_cells(app, doctree, docname):
    from docutils import nodes

    for entry in doctree.findall(nodes.entry):
        if len(entry.astext()) <= _NOWRAP_CHARS:
            entry["classes"].append("mm-nowrap")


def setup(app):
    app.connect("autodoc-process-docstring", _rst_docstring, priority=100)  # before napoleon (500)
    app.connect("doctree-resolved", _nowrap_short_cells)
