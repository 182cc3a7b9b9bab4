"""Regenerate ``notebooks/NN_*.ipynb`` from their Jupytext percent-format ``.py`` sources.

The ``.py`` file is the reviewable source; the ``.ipynb`` is generated from it, without
outputs and with cell ids numbered in order, so regenerating an unchanged source rewrites
the same bytes.

    python scripts/sync_notebooks.py           # rewrite every .ipynb that differs
    python scripts/sync_notebooks.py --check   # rewrite nothing; exit 1 naming stale ones
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jupytext

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"


def sources(directory=NOTEBOOK_DIR):
    """The numbered percent-format sources, in order."""
    return sorted(Path(directory).glob("[0-9][0-9]_*.py"))


def render(py_path):
    """The .ipynb text for one source: cells as in the .py, no outputs, stable ids."""
    nb = jupytext.read(py_path, fmt="py:percent")
    for i, cell in enumerate(nb.cells):
        cell.id = f"cell-{i:02d}"
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    nb.metadata.setdefault("jupytext", {})["formats"] = "ipynb,py:percent"
    nb.metadata["jupytext"].pop("text_representation", None)
    return jupytext.writes(nb, fmt="ipynb")


def sync(check=False, directory=NOTEBOOK_DIR):
    """Write (or, with ``check``, only list) the notebooks whose .ipynb is out of date."""
    stale = []
    for py_path in sources(directory):
        ipynb = py_path.with_suffix(".ipynb")
        text = render(py_path)
        if not ipynb.exists() or ipynb.read_text(encoding="utf-8") != text:
            stale.append(ipynb)
            if not check:
                ipynb.write_text(text, encoding="utf-8")
    return stale


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit with status 1 if any .ipynb is stale")
    args = parser.parse_args(argv)
    stale = sync(check=args.check)
    verb = "stale" if args.check else "rewrote"
    for path in stale:
        print(f"{verb}: {path.relative_to(NOTEBOOK_DIR.parent)}")
    if not stale:
        print(f"all {len(sources())} notebooks in sync")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
