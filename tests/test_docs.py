"""The documentation site builds, with warnings as errors, and its examples run.

* ``sphinx -W -b html``: every page, the API reference generated from the docstrings (numpydoc)
  and the gallery (sphinx-gallery executes each ``docs/gallery/plot_*.py`` and keeps its
  figures) build without a single warning — a docstring that does not render, a broken link
  between pages or an example that raises fails here.
* ``sphinx -W -b doctest``: every ``>>>`` example of the pages and of the docstrings the API
  reference includes gives the output written beside it.
* The API reference has a page for every public module, and the gallery a page with figures for
  each example.

The docs are copied to a temporary directory first, so the builds (and sphinx-gallery, which
writes its pages next to its sources) leave the checkout untouched.
"""

from __future__ import annotations

import os
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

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


def _sphinx(builder: str, src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", builder, *extra, str(src), str(out)],
        cwd=src, env=env, capture_output=True, text=True, timeout=1200,
    )


@pytest.fixture(scope="module")
def docs_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dst = tmp_path_factory.mktemp("docs") / "docs"
    shutil.copytree(DOCS, dst, ignore=shutil.ignore_patterns("_build", "auto_examples", "sg_execution_times.rst"))
    return dst


@pytest.fixture(scope="module")
def html(docs_copy: Path) -> Path:
    out = docs_copy.parent / "html"
    proc = _sphinx("html", docs_copy, out)
    assert proc.returncode == 0, f"sphinx -W -b html failed:\n{proc.stdout}\n{proc.stderr}"
    return out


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


def test_every_doctest_of_the_pages_and_docstrings_passes(docs_copy: Path):
    out = docs_copy.parent / "doctest"
    # The gallery is not a doctest source; -D plot_gallery=0 skips running it a second time.
    proc = _sphinx("doctest", docs_copy, out, "-D", "plot_gallery=0")
    report = (out / "output.txt").read_text(encoding="utf-8") if (out / "output.txt").exists() else ""
    assert proc.returncode == 0, f"sphinx -b doctest failed:\n{report}\n{proc.stdout}\n{proc.stderr}"
    summary = report[report.index("Doctest summary"):]
    assert re.search(r"^\s+0 failures in tests$", summary, re.M), summary
    total = int(re.search(r"^\s+(\d+) tests$", summary, re.M).group(1))
    documents = dict(re.findall(r"^Document: (\S+)\n-+\n.*?^(\d+) tests in", report, re.M | re.S))
    for page in ("getting-started", "own-model", "scaling", *(f"journey/{j}" for j in JOURNEY)):
        assert int(documents.get(page, 0)) > 0, f"{page} has no executed example ({sorted(documents)})"
    assert any(d.startswith("api/") for d in documents), "no docstring example ran"
    print(f"{total} doctests in {len(documents)} documents")
