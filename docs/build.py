"""Build the course site: ``python docs/build.py [--small] [--out DIR]``.

Executes every notebook on a real kernel (``--small`` sets ``TEAC_NP_SMALL=1``: a few
minutes in all instead of tens), renders every derivation and results page with MathJax
served from the site itself, and writes the HTML to ``build/site`` (git-ignored). Open
``build/site/index.html`` in a browser, or serve it: ``python -m http.server -d build/site``.
The figures the notebooks save go to ``DIR_figures`` beside it, where
``tests/test_site.py`` counts them against the figures on each notebook page.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
REDIRECT = ('<!doctype html><meta charset="utf-8"><title>teac-np</title>'
            '<meta http-equiv="refresh" content="0; url=docs/index.html">'
            '<a href="docs/index.html">teac-np: TEAC step by step</a>\n')


def figure_dir(out: Path) -> Path:
    """Where the notebooks' ``savefig`` writes during a build into ``out``."""
    return out.parent / f"{out.name}_figures"


def build(out: Path, small: bool, quiet: bool = True) -> int:
    """Build the site into ``out`` (emptied first); return Sphinx's exit status."""
    from sphinx.cmd.build import build_main

    out = out.resolve()
    for path in (out, figure_dir(out)):
        shutil.rmtree(path, ignore_errors=True)
    figure_dir(out).mkdir(parents=True)
    os.environ["TEAC_NP_FIGDIR"] = str(figure_dir(out))
    os.environ["TEAC_NP_SMALL"] = "1" if small else "0"
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    args = ["-b", "html", "-c", str(DOCS), "-d", str(out / ".doctrees"), "--keep-going",
            "-w", str(out.parent / f"{out.name}_warnings.txt"), str(ROOT), str(out)]
    status = build_main(["-q", *args] if quiet else args)
    if status == 0:
        (out / "index.html").write_text(REDIRECT, encoding="utf-8")
    return status


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true",
                        help="run the notebooks in small mode (TEAC_NP_SMALL=1)")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "site",
                        help="output directory (default: build/site)")
    parser.add_argument("--verbose", action="store_true", help="show Sphinx's progress")
    args = parser.parse_args(argv)
    small = args.small or os.environ.get("TEAC_NP_SMALL") == "1"
    start = time.perf_counter()
    status = build(args.out, small, quiet=not args.verbose)
    seconds = time.perf_counter() - start
    pages = len(list(args.out.resolve().rglob("*.html"))) if status == 0 else 0
    mode = "small" if small else "full"
    if status:
        print(f"site build failed (exit {status}); see the messages above", file=sys.stderr)
    else:
        print(f"built {pages} HTML pages into {args.out} in {seconds:.0f} s ({mode} mode)")
    return status


if __name__ == "__main__":
    sys.exit(main())
