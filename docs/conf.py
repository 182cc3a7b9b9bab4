"""Sphinx configuration of the course site: the notebooks (executed at build time), the
derivations, the results pages and the command-line reference, served with their maths.

The source directory is the repository root, so every page keeps the relative links it has
on the repository's web page; ``include_patterns`` picks the pages by glob, so a new
notebook ``notebooks/NN_*.py`` or a new ``derivations/*.md`` appears without an edit here.
Build it with ``python docs/build.py`` (``--small`` for the notebooks' small mode).

Why this stack: Sphinx with myst-nb reads the Jupytext percent sources directly and executes
them on a real kernel; furo is a plain, readable theme with no remote assets; MathJax 3
comes from the ``sphinx-mathjax-offline`` package on PyPI and is served from the site
itself, so a browser with no network typesets every formula.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS))

import cli_reference  # noqa: E402  (docs/cli_reference.py, beside this file)

project = "teac-np"
author = "the teac-np authors"
copyright = "teac-np authors"
root_doc = "docs/index"

extensions = ["myst_nb", "sphinx.ext.mathjax", "sphinx-mathjax-offline"]
include_patterns = ["docs/*.md", "notebooks/[0-9][0-9]_*.py", "notebooks/README.md",
                    "derivations/*.md", "results/README.md"]
exclude_patterns = [".venv", "build", "runs", "sweeps", "**/.ipynb_checkpoints"]
source_suffix = {".md": "myst-nb", ".py": "myst-nb"}

myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3  # "#where-it-lives" links between pages resolve
myst_dmath_double_inline = True
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
nb_execution_mode = "force"
nb_execution_timeout = 1800
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_execution_in_temp = False  # each notebook runs from notebooks/, as the tests run it
nb_merge_streams = True

html_theme = "furo"
html_title = "teac-np: TEAC step by step"
html_static_path = []
html_copy_source = False
html_show_sourcelink = False
suppress_warnings = ["myst.header"]

# The repository links a notebook as its .ipynb (rendered with outputs on the web page);
# on the site the page is built from the .py source.
NOTEBOOK_LINK = re.compile(r"\]\(((?:\.\./)*(?:notebooks/)?)(\d\d_[\w-]+)\.ipynb\)")


def _notebook_links(app, docname, source):
    if docname.startswith(("derivations/", "results/", "docs/", "notebooks/README")):
        source[0] = NOTEBOOK_LINK.sub(r"](\1\2.py)", source[0])


def setup(app):
    app.connect("builder-inited", lambda app: cli_reference.write(DOCS / "_generated"))
    app.connect("source-read", _notebook_links)
    return {"parallel_read_safe": True}
