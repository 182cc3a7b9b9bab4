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

import importlib.util
import os
import re
import sys
from pathlib import Path

import myst_nb.core.render

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS))

import cli_reference  # noqa: E402  (docs/cli_reference.py, beside this file)

project = "teac-np"
author = "the teac-np authors"
copyright = "teac-np authors"
root_doc = "docs/index"

extensions = ["myst_nb", "sphinx.ext.mathjax", "sphinx-mathjax-offline"]
include_patterns = ["docs/*.md", "docs/_generated/code/**.md", "notebooks/[0-9][0-9]_*.py",
                    "notebooks/README.md", "derivations/*.md", "results/README.md",
                    "results/hopper/README.md"]
exclude_patterns = [".venv", "build", "runs", "sweeps", "**/.ipynb_checkpoints"]
source_suffix = {".md": "myst-nb", ".py": "myst-nb"}

myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3  # "#where-it-lives" links between pages resolve
myst_dmath_double_inline = True
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
nb_execution_mode = os.environ.get("TEAC_NP_SITE_EXECUTE", "force")  # "off": a quick look
nb_execution_timeout = 1800
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_execution_in_temp = False  # each notebook runs from notebooks/, as the tests run it
nb_merge_streams = True


def _load_sync_notebooks():
    """``scripts/sync_notebooks.py`` (not in a package) as a module."""
    spec = importlib.util.spec_from_file_location("sync_notebooks",
                                                  ROOT / "scripts" / "sync_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# A cell's outputs reach the page through myst-nb's ``coalesce_streams``, which ends every
# stream output it merges with a newline, so each refresh of a tqdm bar (its own output,
# rewritten with a carriage return) becomes a line of its own. The committed .ipynb files
# keep only the bar's last state (``tidy_streams`` of scripts/sync_notebooks.py); the site
# applies the same function to the outputs before myst-nb merges them.
_tidy_streams = _load_sync_notebooks().tidy_streams
_coalesce_streams = myst_nb.core.render.coalesce_streams
myst_nb.core.render.coalesce_streams = lambda outputs: _coalesce_streams(_tidy_streams(outputs))

html_theme = "furo"
html_title = "teac-np: TEAC step by step"
html_static_path = ["_static"]
html_css_files = ["teac_np.css"]
html_copy_source = False
html_show_sourcelink = False
suppress_warnings = ["myst.header"]

# The repository links a notebook as its .ipynb (rendered with outputs on the web page);
# on the site the page is built from the .py source.
NOTEBOOK_LINK = re.compile(r"\]\(((?:\.\./)*(?:notebooks/)?)(\d\d_[\w-]+)\.ipynb\)")


def _notebook_links(app, docname, source):
    if docname.startswith(("derivations/", "results/", "docs/", "notebooks/README")):
        source[0] = NOTEBOOK_LINK.sub(r"](\1\2.py)", source[0])


# A link from a page to a source file (``../teac_np/core/losses.py``) opens that file's page
# on the site, which shows it with line numbers; on the repository's web page it opens the file.
CODE_DIRS = ("teac_np", "tests", "scripts")
CODE_LINK = re.compile(r"\]\(([^)\s]+\.py)\)")


def _code_links(app, docname, source):
    here = (ROOT / docname).parent

    def page(match):
        target = (here / match[1]).resolve()
        if not target.is_file() or target.relative_to(ROOT).parts[0] not in CODE_DIRS:
            return match[0]
        code_page = DOCS / "_generated" / "code" / target.relative_to(ROOT).with_suffix(".md")
        return f"]({Path(os.path.relpath(code_page, here)).as_posix()})"

    if not docname.startswith(("notebooks/0", "notebooks/1", "docs/_generated/")):
        source[0] = CODE_LINK.sub(page, source[0])


def _write_code_pages(directory):
    """One page per source file of the package, the tests and the scripts, and an index."""
    files = sorted(p.relative_to(ROOT) for d in CODE_DIRS for p in (ROOT / d).rglob("*.py"))
    for rel in files:
        text = (f"# `{rel.as_posix()}`\n\n```{{literalinclude}} /{rel.as_posix()}\n"
                ":language: python\n:linenos:\n```\n")
        path = directory / rel.with_suffix(".md")
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
    index = ["# Source code", "", "Every file of the package, the tests and the scripts.", "",
             "```{toctree}", ":maxdepth: 1", "", *[rel.with_suffix("").as_posix() for rel in files],
             "```", ""]
    (directory / "index.md").write_text("\n".join(index), encoding="utf-8")


def _generate(app):
    cli_reference.write(DOCS / "_generated")
    _write_code_pages(DOCS / "_generated" / "code")


def setup(app):
    app.connect("builder-inited", _generate)
    app.connect("source-read", _notebook_links)
    app.connect("source-read", _code_links)
    return {"parallel_read_safe": True}
