"""The built site as a reader meets it: it builds with warnings as errors and the notebooks
executed (docs/conf.py, ``nb_execution_mode = "cache"`` with a fresh cache), every internal link
resolves, each tutorial and the getting-started page hold their cells' outputs and a figure, no
page loads a script or stylesheet from outside the site (MathJax is served from ``_static``), no
page has an empty sidebar; and in headless Chromium the paper's cases page and a tutorial draw
their figures and render their math (screenshots taken).

The site is built once per run (the ``site`` fixture, the slow tier): the build executes the three
tutorials and docs/getting-started.md in fresh kernels; the checks of the checkers themselves run
in the fast tier.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from html import unescape
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
NOTEBOOKS = [
    p for p in sorted(DOCS.rglob("*.md")) if "_build" not in p.parts and p.read_text().startswith("---\njupytext:")
]


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.ids: set[str] = set()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("id", "name"):
            if a.get(key):
                self.ids.add(str(a[key]))
        for key in ("href", "src"):
            if a.get(key) and not (tag == "link" and a.get("rel") in ("preconnect", "dns-prefetch")):
                self.links.append(str(a[key]))


def _broken_links(html_dir: Path) -> list[str]:
    pages: dict[Path, _Links] = {}
    for page in html_dir.rglob("*.html"):
        if "_static" in page.relative_to(html_dir).parts:
            continue  # the theme's templates (Jinja macros), not pages
        parser = _Links()
        parser.feed(page.read_text(errors="replace"))
        pages[page.resolve()] = parser
    broken = []
    for page, parser in pages.items():
        for link in parser.links:
            url = urlsplit(link)
            if url.scheme or link.startswith("//"):
                continue  # external (http, mailto, data): not checked offline
            target = page if not url.path else (page.parent / unquote(url.path)).resolve()
            if url.path and not target.exists():
                broken.append(f"{page.relative_to(html_dir.resolve())}: {link} (no such file)")
            elif url.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else set()
                if unquote(url.fragment) not in ids:
                    broken.append(f"{page.relative_to(html_dir.resolve())}: {link} (no such anchor)")
    return broken


def test_link_checker_finds_a_missing_page_and_a_missing_anchor(tmp_path):
    (tmp_path / "a.html").write_text('<p id="here"></p><a href="b.html#there">b</a><a href="#here">a</a>')
    (tmp_path / "b.html").write_text('<a href="c.html">c</a><a href="a.html#here">ok</a><a href="https://x.org">x</a>')
    assert sorted(_broken_links(tmp_path)) == ["a.html: b.html#there (no such anchor)", "b.html: c.html (no such file)"]


# ------------------------------------------------------------------------------ assets from outside
_LOADED_RELS = {"stylesheet", "preload", "modulepreload", "icon", "shortcut", "manifest"}
_CSS_URL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])((?:[a-z][a-z0-9+.-]*:)?//[^'")\s]+)""", re.I)


class _Assets(HTMLParser):
    """The URLs a page loads: every ``<script src>``, ``<link href>`` of a loading relation
    (stylesheet, preload, icon, ...), ``<img src>``, ``<iframe src>``, and ``url(...)`` in inline styles."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self._style = False

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        if tag in ("script", "img", "iframe", "audio", "video", "source") and a.get("src"):
            self.urls.append(a["src"])
        elif tag == "link" and a.get("href") and set(a.get("rel", "").lower().split()) & _LOADED_RELS:
            self.urls.append(a["href"])
        self.urls += _CSS_URL.findall(a.get("style", ""))
        self._style = tag == "style"

    def handle_data(self, data):
        if self._style:
            self.urls += _CSS_URL.findall(data)


def _outside(url: str) -> bool:
    parts = urlsplit(url)
    return url.startswith("//") or parts.scheme.lower() not in ("", "data", "blob")


def _external_assets(html_dir: Path) -> list[str]:
    """``page: url`` for every script, stylesheet, font or image a page or a stylesheet of the
    site loads from outside the site."""
    found = []
    for page in sorted(html_dir.rglob("*.html")):
        parser = _Assets()
        parser.feed(page.read_text(errors="replace"))
        found += [f"{page.relative_to(html_dir)}: {u}" for u in parser.urls if _outside(u)]
    for css in sorted(html_dir.rglob("*.css")):
        found += [f"{css.relative_to(html_dir)}: {u}" for u in _CSS_URL.findall(css.read_text(errors="replace"))]
    return found


def test_the_asset_checker_finds_a_cdn_script_a_stylesheet_and_a_font(tmp_path):
    (tmp_path / "_static").mkdir()
    (tmp_path / "a.html").write_text(
        '<script src="_static/x.js"></script><script src="https://cdn.example/mathjax.js"></script>'
        '<link rel="stylesheet" href="//fonts.example/f.css"><link rel="next" href="https://example.org/b.html">'
        '<a href="https://example.org">a link is not loaded</a><img src="data:image/png;base64,AA==">'
    )
    (tmp_path / "_static" / "s.css").write_text("@font-face{src:url('https://fonts.example/f.woff2')} a{b:url(x.png)}")
    assert _external_assets(tmp_path) == [
        "a.html: https://cdn.example/mathjax.js",
        "a.html: //fonts.example/f.css",
        "_static/s.css: https://fonts.example/f.woff2",
    ]


# ------------------------------------------------------------------------------ sidebars
_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class _Sidebars(HTMLParser):
    """The theme's two sidebars (``bd-sidebar-primary``, ``bd-sidebar-secondary``) of a page:
    whether each is shown on a wide screen (no ``hide-on-wide``) and how many links it holds."""

    def __init__(self) -> None:
        super().__init__()
        self.bars: list[dict[str, object]] = []
        self._stack: list[dict[str, object] | None] = []

    def handle_starttag(self, tag, attrs):
        if tag in _VOID:
            return  # no content, no end tag
        classes = (dict(attrs).get("class") or "").split()
        bar = None
        if {"bd-sidebar-primary", "bd-sidebar-secondary"} & set(classes):
            kind = "primary" if "bd-sidebar-primary" in classes else "secondary"
            bar = {"kind": kind, "shown": "hide-on-wide" not in classes, "links": 0}
            self.bars.append(bar)
        self._stack.append(bar)
        if tag == "a" and dict(attrs).get("href"):
            for open_bar in self._stack:
                if open_bar is not None:
                    open_bar["links"] = int(open_bar["links"]) + 1  # type: ignore[call-overload]

    def handle_endtag(self, tag):
        if tag not in _VOID and self._stack:
            self._stack.pop()


def _empty_sidebars(html_dir: Path) -> list[str]:
    """``page: kind`` for every sidebar shown on a wide screen with no link in it."""
    empty = []
    for page in sorted(html_dir.rglob("*.html")):
        if "_static" in page.relative_to(html_dir).parts:
            continue
        parser = _Sidebars()
        parser.feed(page.read_text(errors="replace"))
        empty += [f"{page.relative_to(html_dir)}: {b['kind']}" for b in parser.bars if b["shown"] and not b["links"]]
    return empty


def test_the_sidebar_checker_finds_an_empty_section_navigation(tmp_path):
    (tmp_path / "a.html").write_text(
        '<div class="bd-sidebar-primary bd-sidebar"><div><p>Section Navigation</p><nav></nav></div></div>'
        '<div class="bd-sidebar-secondary"><a href="#x">x</a></div>'
    )
    (tmp_path / "b.html").write_text(
        '<div class="bd-sidebar-primary bd-sidebar hide-on-wide"></div>'
        '<div class="bd-sidebar-primary bd-sidebar"><nav><ul><li><a href="a.html">a</a></li></ul></nav></div>'
    )
    assert _empty_sidebars(tmp_path) == ["a.html: primary"]


# ------------------------------------------------------------------------------ notebook outputs
_CELL = re.compile(r'<div class="cell docutils container[^"]*"')


def _cells(page_html: str) -> list[str]:
    """The HTML of each code cell of a myst-nb page, in order."""
    starts = [m.start() for m in _CELL.finditer(page_html)]
    return [page_html[a:b] for a, b in zip(starts, [*starts[1:], len(page_html)], strict=True)]


def _code_cells(path: Path) -> list[str]:
    return re.findall(r"^```\{code-cell\}[^\n]*\n(.*?)^```\s*$", path.read_text(), flags=re.M | re.S)


def _missing_outputs(path: Path, page_html: str) -> list[str]:
    """What the page of notebook ``path`` lacks: a cell per code cell, an output for every cell that
    prints, a figure (``<img>`` in an output); and any error output."""
    code, cells = _code_cells(path), _cells(page_html)
    if len(cells) != len(code):
        return [f"{len(cells)} cells on the page, {len(code)} in {path.name}"]
    problems = [
        f"cell {k + 1} prints but has no output"
        for k, (src, html) in enumerate(zip(code, cells, strict=True))
        if "print(" in src and "cell_output" not in html
    ]
    if not any("<img" in html.split("cell_output", 1)[-1] for html in cells if "cell_output" in html):
        problems.append("no figure in any output")
    problems += [
        f"cell {k + 1} shows an error"
        for k, html in enumerate(cells)
        if "output error" in html or "traceback" in html.lower()
    ]
    return problems


def test_the_output_checker_finds_a_cell_without_output(tmp_path):
    nb = tmp_path / "nb.md"
    nb.write_text(
        "---\njupytext:\n---\n```{code-cell} ipython3\nprint(1)\n```\n\n```{code-cell} ipython3\nx = 1\n```\n"
    )
    cell = '<div class="cell docutils container">'
    good = cell + '<div class="cell_output"><pre>1</pre><img src="a.png"></div></div>' + cell + "</div>"
    bad = cell + "</div>" + cell + "</div>"
    assert _missing_outputs(nb, good) == []
    assert _missing_outputs(nb, bad) == ["cell 1 prints but has no output", "no figure in any output"]
    assert _missing_outputs(nb, cell) == ["1 cells on the page, 2 in nb.md"]


# ------------------------------------------------------------------------------ the build
@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built by the documented command with warnings as errors, the notebooks executed
    into a fresh cache (so that every notebook runs against the library as it is now)."""
    tmp = tmp_path_factory.mktemp("site")
    html = tmp / "html"
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d", str(tmp / "doctrees")]
    cmd += ["-D", f"nb_execution_cache_path={tmp / 'jupyter_cache'}", str(DOCS), str(html)]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-6000:]
    return html


@pytest.mark.slow
def test_site_builds_with_warnings_as_errors_and_no_broken_internal_links(site):
    """The build command of the README and CONTRIBUTING.md, the notebooks executed."""
    for page in ("index", "getting-started", "method", "paper", "cli", "api/index", "api/internals", "tutorials/index"):
        assert (site / f"{page}.html").is_file(), page
    cli = " ".join(unescape(re.sub(r"<[^>]+>", "", (site / "cli.html").read_text())).split())
    for command in ("reproduce", "sweep", "export", "figures", "flexify", "inspect", "expand", "view"):
        assert f"micromacro {command} [-h]" in cli, command  # the usage lines, generated from the parsers
    assert "OUT.csv" in cli  # a metavar of the export parser
    results = (site / "api" / "results.html").read_text()
    assert "to_dataframe" in results and "SimulationResult.plot" in results  # from the docstrings
    broken = _broken_links(site)
    assert not broken, "\n".join(broken[:40])


@pytest.mark.slow
def test_the_api_reference_leads_with_what_users_call(site):
    """The API index names load_robot, the controller, simulate, the result and the studies in
    that order, before the internals; the internals page holds the errors and the helpers."""
    page = (site / "api" / "index.html").read_text()
    article = page[page.index('<article class="bd-article">') : page.index("</article>")]
    text = " ".join(unescape(re.sub(r"<[^>]+>", " ", article)).split())
    order = ["model.robot.load_robot", "control.controller.ConstraintController", "simulation.integrate.simulate"]
    order += ["results.result.SimulationResult", "studies.compensation.compensate", "studies.sweep.sweep", "Internals"]
    at = [text.find(name) for name in order]
    assert all(k >= 0 for k in at) and at == sorted(at), dict(zip(order, at, strict=True))
    internals = (site / "api" / "internals.html").read_text()
    assert all(name in internals for name in ("MicromacroError", "write_atomic", "one_blas_thread"))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: str(p.relative_to(DOCS)))
def test_each_notebook_page_holds_its_outputs_and_a_figure(site, path):
    page = site / path.relative_to(DOCS).with_suffix(".html")
    assert not _missing_outputs(path, page.read_text()), _missing_outputs(path, page.read_text())


def test_the_tutorials_and_getting_started_are_notebooks():
    names = {str(p.relative_to(DOCS)) for p in NOTEBOOKS}
    assert {"getting-started.md", "tutorials/paper-arm.md", "tutorials/your-robot.md", "tutorials/sweep.md"} <= names


@pytest.mark.slow
def test_no_page_loads_a_script_or_stylesheet_from_outside_the_site(site):
    assert (site / "_static" / "mathjax" / "tex-chtml.js").is_file()  # MathJax from the site itself
    outside = _external_assets(site)
    assert not outside, "\n".join(outside[:40])


@pytest.mark.slow
def test_no_page_has_an_empty_sidebar(site):
    empty = _empty_sidebars(site)
    assert not empty, "\n".join(empty)
    assert "hide-on-wide" in (site / "paper.html").read_text()  # a top-level page: no section navigation


# ------------------------------------------------------------------------------ in a browser
_CHECK = r"""<script>
window.addEventListener("load", function () {
  function report() {
    var article = document.querySelector(".bd-article") || document.body;
    var text = article.cloneNode(true);
    text.querySelectorAll("pre, code, script, style, mjx-container").forEach(function (e) { e.remove(); });
    var box = function (e) { var r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
    var edge = article.getBoundingClientRect().right;
    var pres = Array.from(article.querySelectorAll("pre"));
    var header = document.querySelector(".bd-header");
    var search = document.querySelector(".bd-header .search-button-field, .bd-header .search-button");
    var links = document.querySelector(".bd-header .navbar-header-items__center");
    var cells = Array.from(article.querySelectorAll("td.mm-nowrap")).map(function (c) {
      var range = document.createRange();
      range.selectNodeContents(c);
      return range;  // the cell's content, not its row's height
    });
    var r = {
      images: Array.from(article.querySelectorAll("img")).map(function (i) {
        return [i.getAttribute("src"), i.complete, i.naturalWidth, i.getBoundingClientRect().width];
      }),
      math: document.querySelectorAll("mjx-container").length,
      math_errors: document.querySelectorAll("mjx-merror").length,
      raw_math: (text.textContent.match(/\\\(|\\\[|\$\$/g) || []).length,
      pre_overflowing: pres.filter(function (p) {
        return p.scrollWidth > p.clientWidth + 1 && !/(auto|scroll)/.test(getComputedStyle(p).overflowX);
      }).length,
      pre_past_article: pres.filter(function (p) { return p.getBoundingClientRect().right > edge + 1; }).length,
      tallest_short_cell: Math.max(0, ...cells.map(function (c) { return c.getBoundingClientRect().height; })),
      line_height: parseFloat(getComputedStyle(article).lineHeight),
      search: search ? box(search) : null,
      navbar_links: links ? box(links) : null,
      header: header ? box(header) : null
    };
    var out = document.createElement("pre");
    out.id = "mm-check";
    out.textContent = JSON.stringify(r);
    document.body.appendChild(out);
  }
  var mj = window.MathJax;
  if (mj && mj.startup && mj.startup.promise) { mj.startup.promise.then(report, report); } else { report(); }
});
</script>"""
WINDOW = "1280,1600"


def _chromium(*args: str) -> str:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--window-size={WINDOW}"]
    cmd += ["--virtual-time-budget=20000", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def _browse(site: Path, page: str, shots: Path) -> dict[str, object]:
    """Open ``page`` (relative to the site) in headless Chromium: a screenshot into ``shots`` and
    the layout read by a script appended to a copy of the page (after MathJax has typeset it)."""
    source = site / page
    probe = source.with_name(source.stem + ".mmcheck.html")
    probe.write_text(source.read_text().replace("</body>", _CHECK + "</body>"))
    try:
        shot = shots / (page.replace("/", "-").removesuffix(".html") + ".png")
        _chromium(f"--screenshot={shot}", source.as_uri())
        assert shot.is_file() and shot.stat().st_size > 20_000, shot
        dom = _chromium("--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    m = re.search(r'<pre id="mm-check"[^>]*>(.*?)</pre>', dom, flags=re.S)
    assert m, "the check script did not report (page: " + page + ")"
    return json.loads(unescape(m.group(1)))


def _layout_problems(r: dict[str, object]) -> list[str]:
    problems = []
    images = r["images"]
    assert isinstance(images, list)
    if not images:
        problems.append("no figure")
    problems += [f"figure {src} not drawn" for src, complete, natural, _ in images if not complete or natural <= 0]
    if not r["math"] or r["math_errors"]:
        problems.append(f"math: {r['math']} rendered, {r['math_errors']} errors")
    if r["raw_math"]:
        problems.append(f"{r['raw_math']} raw math delimiters in the text")
    if r["pre_overflowing"] or r["pre_past_article"]:
        problems.append(f"code blocks overflow: {r['pre_overflowing']} clip, {r['pre_past_article']} past the article")
    if float(r["tallest_short_cell"]) > 1.6 * float(r["line_height"]):  # type: ignore[arg-type]
        problems.append(f"a short table cell wraps ({r['tallest_short_cell']} px tall)")
    search, links, header = r["search"], r["navbar_links"], r["header"]
    if not (search and links and header) or search[1] >= links[3] or search[3] > header[3]:  # type: ignore[index]
        problems.append(f"the search box is not on the navbar's first row: {search} vs {links}")
    return problems


def test_the_layout_checks_can_fail():
    good = {
        "images": [["a.png", True, 800, 600]],
        "math": 3,
        "math_errors": 0,
        "raw_math": 0,
        "pre_overflowing": 0,
        "pre_past_article": 0,
        "tallest_short_cell": 30,
        "line_height": 26,
        "search": [900, 11, 1100, 49],
        "navbar_links": [100, 0, 500, 60],
        "header": [0, 0, 1280, 60],
    }
    assert _layout_problems(good) == []
    bad = {
        **good,
        "images": [["a.png", True, 0, 0]],
        "math": 0,
        "raw_math": 2,
        "pre_overflowing": 1,
        "tallest_short_cell": 100,
        "search": [200, 70, 400, 108],
    }
    assert len(_layout_problems(bad)) == 6


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="needs a headless Chromium")
@pytest.mark.parametrize("page", ["paper.html", "tutorials/paper-arm.html"])
def test_in_chromium_the_figures_are_drawn_and_the_math_rendered(site, page, tmp_path):
    report = _browse(site, page, tmp_path)
    assert not _layout_problems(report), (_layout_problems(report), report)
