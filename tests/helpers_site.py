"""Helpers of ``tests/test_site.py``: the site's pages and their sources, the formulas a
source has, a local HTTP server and Chromium's launch flags."""

from __future__ import annotations

import contextlib
import functools
import http.server
import importlib.util
import threading
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"  # Debian's package; Playwright never downloads a browser here
FLAGS = ["--disable-gpu", "--disable-quic", "--no-first-run", "--no-sandbox",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def launch_args():
    """Chromium's flags: no sandbox (CI runs as root), and no background network calls."""
    return list(FLAGS)


def load_module(path):
    """A file that is not in a package (``docs/build.py``) as a module."""
    spec = importlib.util.spec_from_file_location(Path(path).stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def site_pages(site):
    """Every HTML page of a built site, as paths relative to it, sorted; not the root
    ``index.html``, which only redirects to ``docs/index.html``."""
    return sorted(p.relative_to(site).as_posix() for p in Path(site).rglob("*.html")
                  if not p.relative_to(site).parts[0].startswith(("_", "."))
                  and p.relative_to(site).as_posix() != "index.html")


def page_source(root, page):
    """The source file a page was built from (``derivations/x.md``, ``notebooks/NN_x.py``),
    or None for the pages Sphinx makes itself (search, index)."""
    stem = Path(root) / Path(page).with_suffix("")
    for suffix in (".md", ".py"):
        if stem.with_suffix(suffix).is_file():
            return stem.with_suffix(suffix)
    return None


@functools.lru_cache(maxsize=1)
def _markdown():
    from markdown_it import MarkdownIt
    from mdit_py_plugins.amsmath import amsmath_plugin
    from mdit_py_plugins.dollarmath import dollarmath_plugin

    return (MarkdownIt("commonmark").enable("table")
            .use(dollarmath_plugin, double_inline=True).use(amsmath_plugin))


def _tokens(tokens):
    for token in tokens:
        yield token
        yield from _tokens(token.children or [])


def count_formulas(markdown):
    """How many formulas (``$…$``, ``$$…$$``, amsmath environments) a Markdown text has."""
    return sum(1 for t in _tokens(_markdown().parse(markdown))
               if t.type in ("math_inline", "math_inline_double", "math_block",
                             "math_block_label", "amsmath"))


def expected_formulas(source):
    """Formulas in a page's source: a Markdown file, or a notebook's Markdown cells."""
    source = Path(source)
    if source.suffix == ".py":
        import jupytext

        nb = jupytext.read(source, fmt="py:percent")
        return sum(count_formulas(c.source) for c in nb.cells if c.cell_type == "markdown")
    return count_formulas(source.read_text(encoding="utf-8"))


@contextlib.contextmanager
def serve(directory):
    """Serve ``directory`` on 127.0.0.1 at a free port; yield the base URL."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    class Server(http.server.ThreadingHTTPServer):
        def handle_error(self, request, client_address):
            pass  # a request the browser dropped (an aborted load) is not a site error

    handler = functools.partial(Quiet, directory=str(directory))
    server = Server(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_port}"
    finally:
        server.shutdown()
        server.server_close()
