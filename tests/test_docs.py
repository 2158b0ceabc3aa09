"""The documentation site builds, with warnings as errors, and its examples run.

* ``sphinx -W -b html``: every page, the API reference generated from the docstrings (numpydoc)
  and the gallery (sphinx-gallery executes each ``docs/gallery/plot_*.py`` and keeps its
  figures) build without a single warning — a docstring that does not render, a broken link
  between pages or an example that raises fails here.
* ``sphinx -W -b doctest``: every ``>>>`` example of the pages and of the docstrings the API
  reference includes gives the output written beside it.
* The API reference has a page for every public module, and the gallery a page with figures for
  each example.
* What a page shows is what its code gives when pasted into a fresh ``python``: no hidden
  doctest setup (``doctest_global_setup``, ``testsetup``), numpy imported before it is used, and
  each page starts from numpy's default print options (the doctest build resets them after
  every page, so a page cannot lean on the options another page set); each docstring's example
  runs on its own in a fresh interpreter.
* The site works offline: no page loads a script or stylesheet from the network, and the pages
  with equations load the MathJax bundled into ``_static/mathjax/``.

The docs are copied to a temporary directory first, so the builds (and sphinx-gallery, which
writes its pages next to its sources) leave the checkout untouched. The site is read once: the
doctest build reuses the html build's doctrees (``-d``), and does not run the gallery again
(``-D plot_gallery=0``; the gallery holds no doctests).
"""

from __future__ import annotations

import ast
import os
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import pytest

import robustiol

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: Modules without a page of their own: the command line's entry point, the compiled engine
#: (documented through the modules that wrap it) and private helpers.
UNDOCUMENTED = {"robustiol.__main__", "robustiol._core", "robustiol._symbolic"}
#: The gallery's examples (docs/gallery/plot_*.py) and the least number of figures each keeps.
GALLERY = {"plot_cstr": 4, "plot_two_mass": 3}
#: Pages of the user's journey: each must hold executed examples.
JOURNEY = ("model", "io-linearization", "uncertainty", "synthesis", "certificate", "closed-loop", "studies", "deploy")
#: The pages and examples a reader pastes from: every Markdown page and every gallery example.
PAGES = sorted([*DOCS.glob("*.md"), *DOCS.glob("journey/*.md"), *DOCS.glob("gallery/*.py")])
#: The MathJax that sphinx-mathjax-offline bundles (``mathjax_path``), relative to the output.
MATHJAX = "_static/mathjax/tex-chtml.js"


def _sphinx(builder: str, src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MPLBACKEND="Agg")
    doctrees = src.parent / "doctrees"  # shared: a second builder reuses the parsed pages
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", builder, "-d", str(doctrees), *extra,
         str(src), str(out)],
        cwd=src, env=env, capture_output=True, text=True, timeout=1200,
    )


@pytest.fixture(scope="module")
def docs_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dst = tmp_path_factory.mktemp("docs") / "docs"
    shutil.copytree(DOCS, dst, ignore=shutil.ignore_patterns("_build", "auto_examples", "sg_execution_times.rst"))
    return dst


@pytest.fixture(scope="module")
def html_build(docs_copy: Path) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = docs_copy.parent / "html"
    return out, _sphinx("html", docs_copy, out)


@pytest.fixture(scope="module")
def html(html_build: tuple[Path, subprocess.CompletedProcess[str]]) -> Path:
    out, proc = html_build
    assert proc.returncode == 0, f"sphinx -W -b html failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def _default_print_options() -> str:
    """numpy's print options in a fresh interpreter, as code that sets them."""
    code = "import numpy; print(numpy.get_printoptions())"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return f"import numpy; numpy.set_printoptions(**{proc.stdout.strip()})"


def public_modules() -> set[str]:
    found = {m.name for m in pkgutil.walk_packages(robustiol.__path__, "robustiol.")}
    return found - UNDOCUMENTED


def test_the_api_reference_has_a_page_for_every_public_module():
    documented = set()
    for page in (DOCS / "api").glob("*.rst"):
        documented |= set(re.findall(r"^\.\. automodule:: (robustiol[\w.]*)\s*$", page.read_text(), re.M))
    documented.discard("robustiol")  # the index shows the package's own docstring
    assert documented == public_modules(), (
        f"docs/api documents {sorted(documented - public_modules())} that are not public modules and misses "
        f"{sorted(public_modules() - documented)} (add a page and list it in docs/api/index.rst)"
    )
    index = (DOCS / "api" / "index.rst").read_text()
    listed = set(re.findall(r"^   ([\w.]+)$", index, re.M))
    assert {f"robustiol.{m}" for m in listed} == public_modules()


def test_the_site_builds_with_warnings_as_errors(html: Path):
    pages = sorted(p.relative_to(html).as_posix() for p in html.rglob("*.html"))
    content = [p for p in pages if p not in {"genindex.html", "search.html", "py-modindex.html"}]
    print(f"{len(content)} pages")  # the page count, for the notes (pytest -s)
    for module in public_modules():
        assert f"api/{module.removeprefix('robustiol.')}.html" in pages
    for page in ("index.html", "getting-started.html", "own-model.html", "scaling.html", "benchmarks.html",
                 "lmi.html", "paper-notes.html", *(f"journey/{j}.html" for j in JOURNEY)):
        assert page in pages, page
    # The API pages hold the docstrings: the synthesis page documents synthesize's parameters.
    synthesis = (html / "api" / "synthesis.html").read_text(encoding="utf-8")
    assert 'id="robustiol.synthesis.synthesize"' in synthesis and "input_weights" in synthesis
    # An equation is typeset math, not text.
    assert 'class="math' in (html / "journey" / "io-linearization.html").read_text(encoding="utf-8")


@pytest.mark.parametrize("example, figures", sorted(GALLERY.items()))
def test_the_gallery_runs_each_example_and_keeps_its_figures(html: Path, example: str, figures: int):
    page = html / "auto_examples" / f"{example}.html"
    assert page.exists(), sorted(p.name for p in (html / "auto_examples").glob("*.html"))
    text = page.read_text(encoding="utf-8")
    images = set(re.findall(rf'src="\.\./_images/(sphx_glr_{example}_\d+\.png)"', text))
    assert len(images) >= figures, (example, images)
    for name in images:
        assert (html / "_images" / name).stat().st_size > 5000, name  # a drawn figure, not an empty canvas
    assert "verification passed: True" in text  # the example's printed output is on the page


def test_every_doctest_of_the_pages_and_docstrings_passes(html_build: tuple[Path, subprocess.CompletedProcess[str]],
                                                         docs_copy: Path):
    # After the html build (its doctrees are reused, whether or not it passed). The gallery is
    # not a doctest source: -D plot_gallery=0 skips running it a second time. The cleanup,
    # run after each page, puts numpy's print options back to a fresh interpreter's, so each
    # page is tested as a reader pasting it into a new ``python`` would see it.
    out = docs_copy.parent / "doctest"
    proc = _sphinx("doctest", docs_copy, out, "-D", "plot_gallery=0",
                   "-D", f"doctest_global_cleanup={_default_print_options()}")
    report = (out / "output.txt").read_text(encoding="utf-8") if (out / "output.txt").exists() else ""
    assert proc.returncode == 0, f"sphinx -b doctest failed:\n{report}\n{proc.stdout}\n{proc.stderr}"
    summary = report[report.index("Doctest summary"):]
    assert re.search(r"^\s+0 failures in tests$", summary, re.M), summary
    total = int(re.search(r"^\s+(\d+) tests$", summary, re.M).group(1))
    documents = dict(re.findall(r"^Document: (\S+)\n-+\n.*?^(\d+) tests in", report, re.M | re.S))
    for page in ("getting-started", "own-model", "scaling", *(f"journey/{j}" for j in JOURNEY)):
        assert int(documents.get(page, 0)) > 0, f"{page} has no executed example ({sorted(documents)})"
    assert any(d.startswith("api/") for d in documents), "no docstring example ran"
    # No setup ran that a reader does not see (doctest_global_setup, a testsetup block).
    assert "(setup code)" not in report, re.findall(r"^.*\(setup code\).*$", report, re.M)
    assert report.count("(cleanup code)") == len(documents)  # the print options reset after every page
    print(f"{total} doctests in {len(documents)} documents")


# -- What a page shows is what its code gives ---------------------------------------------------


def test_no_hidden_doctest_setup():
    """A reader pastes what the page shows; setup the page does not show would not be pasted."""
    conf = ast.parse((DOCS / "conf.py").read_text(encoding="utf-8"))
    hidden = {"doctest_global_setup", "doctest_global_cleanup"}
    named = {n.id for n in ast.walk(conf) if isinstance(n, ast.Name)}
    named |= {n.attr for n in ast.walk(conf) if isinstance(n, ast.Attribute)}
    named |= {n.value for n in ast.walk(conf) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not named & hidden, f"docs/conf.py sets {sorted(named & hidden)}: import and set up in the page's first block"
    sources = [*PAGES, *DOCS.glob("**/*.rst"), *(ROOT / "python" / "robustiol").glob("**/*.py")]
    for path in sources:
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"(\{|\.\. )testsetup", text), f"{path.relative_to(ROOT)} has a hidden testsetup block"


def _code(text: str, markdown: bool = True) -> str:
    """The code a reader pastes from a page: its fenced blocks (a gallery example: all of it)."""
    return "\n".join(re.findall(r"^```[^\n]*\n(.*?)^```", text, re.M | re.S)) if markdown else text


def np_before_import(code: str) -> str | None:
    """The first line that uses ``np.`` before ``import numpy as np``, or None."""
    used = re.search(r"(?<![\w.])np\.", code)
    if used is None:
        return None
    imported = re.search(r"^(>>> )?import numpy as np\b", code, re.M)
    return None if imported is not None and imported.start() < used.start() else code[used.start():].splitlines()[0]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_each_page_imports_numpy_before_it_uses_np(page: Path):
    line = np_before_import(_code(page.read_text(encoding="utf-8"), markdown=page.suffix == ".md"))
    assert line is None, f"{page.relative_to(ROOT)} uses np. ({line!r}) before `import numpy as np`"


def test_the_page_check_finds_a_missing_import():
    # The check above reads the code as a reader does: a page that leans on a hidden import fails.
    use = ">>> np.round(cstr.X0_FIG3, 1)\n"
    assert np_before_import(_code(f"```{{doctest}}\n>>> from robustiol.examples import cstr\n{use}```\n"))
    assert np_before_import(_code(f"```{{doctest}}\n{use}```\n\n```{{doctest}}\n>>> import numpy as np\n```\n"))
    assert not np_before_import(_code(f"```{{doctest}}\n>>> import numpy as np\n{use}```\n"))
    assert not np_before_import(_code("`np.round` in prose\n```python\nimport numpy as np\nnp.eye(2)\n```\n"))


def test_each_docstring_example_runs_on_its_own():
    """In a fresh interpreter and an empty namespace, not the module's: what help() shows runs."""
    script = f"""
import doctest, importlib, sys
flags = doctest.ELLIPSIS | doctest.IGNORE_EXCEPTION_DETAIL | doctest.DONT_ACCEPT_TRUE_FOR_1  # Sphinx's
runner = doctest.DocTestRunner(optionflags=flags)
ran = 0
for name in {sorted(public_modules() | {"robustiol"})!r}:
    for test in doctest.DocTestFinder(exclude_empty=True).find(importlib.import_module(name)):
        test.globs = {{"__name__": "__main__"}}
        runner.run(test)
        ran += len(test.examples)
print("examples:", ran, "failed:", runner.failures)
sys.exit(runner.failures != 0 or ran == 0)
"""
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"


# -- The site works offline ---------------------------------------------------------------------

_TAG = re.compile(r"<(script|link|img|iframe|source|embed)\b([^>]*)>", re.I)
_ATTR = re.compile(r"""([\w-]+)\s*=\s*("[^"]*"|'[^']*'|[^\s>]+)""")


def _remote(url: str) -> bool:
    return bool(urlsplit(url).netloc)  # http://…, https://…, //host/…


def remote_loads(page: str) -> list[str]:
    """What a page fetches from the network: remote script, stylesheet, preload, image or frame
    sources, and any mention of a CDN (an inline script that loads from one)."""
    found = []
    for tag, attrs in _TAG.findall(page):
        a = {k.lower(): v.strip("'\"") for k, v in _ATTR.findall(attrs)}
        if tag.lower() == "link":
            rel = set(a.get("rel", "").lower().split())
            if rel & {"stylesheet", "preload", "modulepreload", "prefetch", "icon"} and _remote(a.get("href", "")):
                found.append(f"<link {attrs.strip()}>")
        elif _remote(a.get("src", "")):
            found.append(f"<{tag} {attrs.strip()}>")
    found += re.findall(r"[^\s\"'(]*//cdn[^\s\"')]*", page)
    return found


def test_the_remote_load_check_finds_a_cdn():
    # The CDN MathJax sphinx.ext.mathjax loads by default, and the root sg_execution_times page's.
    assert remote_loads('<script defer="defer" src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js">')
    assert remote_loads('<link href="https://cdnjs.cloudflare.com/x/bootstrap.min.css" rel="stylesheet" />')
    assert remote_loads('<link rel="preload" as="script" href="//example.org/a.js" />')
    assert not remote_loads('<script src="../_static/mathjax/tex-chtml.js"></script><a href="https://example.org">')


def test_no_page_loads_anything_from_the_network(html: Path):
    pages = sorted(html.rglob("*.html"))
    assert len(pages) > 40
    offending = {p.relative_to(html).as_posix(): remote_loads(p.read_text(encoding="utf-8")) for p in pages}
    offending = {k: v for k, v in offending.items() if v}
    assert not offending, offending
    # Nor a stylesheet of the theme's or the extensions' (a web font, an @import).
    for css in (html / "_static").rglob("*.css"):
        text = css.read_text(encoding="utf-8", errors="replace")
        remote = re.findall(r"""(?:url\(\s*|@import\s+)["']?((?:https?:)?//[^"')\s]+)""", text)
        assert not remote, (css.relative_to(html).as_posix(), remote)


def test_pages_with_math_load_the_bundled_mathjax(html: Path):
    bundled = html / MATHJAX
    assert bundled.stat().st_size > 100_000, bundled  # MathJax itself, not a stub
    # The CommonHTML output's fonts, which tex-chtml.js loads from beside itself.
    assert (html / "_static/mathjax/output/chtml/fonts/woff-v2/MathJax_Main-Regular.woff").stat().st_size > 10_000
    with_math = []
    for page in sorted(html.rglob("*.html")):
        text = page.read_text(encoding="utf-8")
        scripts = [src for src in re.findall(r"<script\b[^>]*\bsrc=\"([^\"]+)\"", text) if "mathjax" in src.lower()]
        if 'class="math' not in text:
            continue
        name = page.relative_to(html).as_posix()
        with_math.append(name)
        assert len(scripts) == 1, (name, scripts)
        assert (page.parent / urlsplit(scripts[0]).path).resolve() == bundled.resolve(), (name, scripts)
    for page in (f"journey/{j}.html" for j in JOURNEY):  # each stage writes the paper's equations
        assert page in with_math, (page, with_math)
