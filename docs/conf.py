"""Sphinx configuration of robustiol's documentation site.

Build it (warnings are errors; the test command does the same in ``tests/test_docs.py``)::

    python -m sphinx -W --keep-going -b html -d docs/_build/doctrees docs docs/_build/html
    python -m sphinx -W --keep-going -b doctest -d docs/_build/doctrees -D plot_gallery=0 docs docs/_build/doctest

The doctest build reuses the pages the html build parsed (``-d``) and does not run the gallery
again (``-D plot_gallery=0``: its examples hold no doctests).

The package must be importable (``pip install .`` or ``pip install '.[test]'``): the API
reference is generated from its docstrings and the gallery runs its examples.
"""

from __future__ import annotations

import os
import re

import robustiol

project = "robustiol"
author = "the robustiol developers"
copyright = "2026, the robustiol developers"
version = release = robustiol.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    # MathJax 3.2.2 bundled (PyPI sphinx-mathjax-offline): copied to _static/mathjax/ and loaded
    # from there (mathjax_path), so every equation renders offline — no CDN.
    "sphinx-mathjax-offline",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# README.md is the folder's index for readers on a code host; the site's index is index.md.
exclude_patterns = ["_build", "README.md", "gallery/README.rst", "**/sg_execution_times.rst"]

# MyST: $…$ and $$…$$ for the paper's equations, headings as link targets.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist"]
myst_heading_anchors = 3

# The API reference comes from the numpydoc docstrings; members are listed by autodoc.
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Doctests: every ``>>>`` block of the pages and of the docstrings the API reference includes.
# No doctest_global_setup: each page imports what it uses, and a page whose output depends on
# numpy's print options sets them in its first block, so that its code pasted into a fresh
# ``python`` gives what it shows (tests/test_docs.py checks both).

# Executed examples: each gallery/plot_*.py is run and its figures and output kept.
sphinx_gallery_conf = {
    "examples_dirs": "gallery",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    # No sg_execution_times pages: the one at the root loads jQuery and DataTables from CDNs.
    "write_computation_times": False,
}
os.environ.setdefault("MPLBACKEND", "Agg")

html_theme = "pydata_sphinx_theme"
html_title = f"robustiol {release}"
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path: list[str] = []

# The docstrings are written to read as plain text in ``help()`` too, so an absolute value is
# |x| there. reST would read |x| as a substitution reference: escape inline bars (outside
# literals and roles), but not in a grid table's rows or a line block (lines that begin with
# "| " or "+-"), a doctest block (from ">>>" to the next blank line: its expected output is
# compared as written) or a literal block (the indented lines after one ending in "::").
_TABLE_OR_LINE_BLOCK = re.compile(r"\s*(\|(\s|$)|\+[-=+])")
_LITERAL = re.compile(r"(``.+?``|:[a-z:]+:`[^`]*`|`[^`]*`)")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _escape_bars(line: str) -> str:
    if _TABLE_OR_LINE_BLOCK.match(line):
        return line
    parts = _LITERAL.split(line)
    for i in range(0, len(parts), 2):  # the even parts are outside literals and roles
        parts[i] = re.sub(r"(?<!\\)\|", r"\\|", parts[i])
    return "".join(parts)


def _escape_docstring_bars(app, what, name, obj, options, lines):  # noqa: ARG001 (Sphinx's signature)
    out, doctest, literal_indent, after_colons = [], False, None, None
    for line in lines:
        blank = not line.strip()
        if after_colons is not None and not blank:  # the first line after "::" opens a literal block
            literal_indent = after_colons if _indent(line) > after_colons else None
            after_colons = None
        if literal_indent is not None and not blank and _indent(line) <= literal_indent:
            literal_indent = None
        if line.lstrip().startswith(">>>"):
            doctest = True
        elif blank:
            doctest = False
        keep = doctest or literal_indent is not None or blank
        out.append(line if keep else _escape_bars(line))
        if line.rstrip().endswith("::") and literal_indent is None:
            after_colons = _indent(line)
    lines[:] = out


def setup(app):
    # After numpydoc (priority 500) has turned the sections into reST.
    app.connect("autodoc-process-docstring", _escape_docstring_bars, priority=600)
