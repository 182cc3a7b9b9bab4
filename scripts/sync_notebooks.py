"""Make ``notebooks/NN_*.ipynb`` from their Jupytext percent-format ``.py`` sources, executed.

The ``.py`` file is the reviewable source. Its ``.ipynb`` is the same cells (ids numbered in
order) executed top to bottom on a real ``python3`` kernel, so a student who opens it on
the repository's web page sees its printed numbers and its figures. The notebook's metadata
``teac_np`` records the SHA-256 of the source it was made from and the mode it ran in; a
notebook whose recorded hash is not its source's is stale.

    python scripts/sync_notebooks.py            # execute and rewrite every stale .ipynb
    python scripts/sync_notebooks.py --check    # rewrite nothing; exit 1 naming stale ones
    python scripts/sync_notebooks.py 06_training_on_hopper --force   # remake only this one
    python scripts/sync_notebooks.py --small    # execute with TEAC_NP_SMALL=1 (quicker)
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

import jupytext
import nbformat

from teac_np.cli_args import OneLineParser

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
KERNEL = "python3"


def sources(directory=NOTEBOOK_DIR):
    """The numbered percent-format sources, in order."""
    return sorted(Path(directory).glob("[0-9][0-9]_*.py"))


def source_hash(py_path):
    """SHA-256 of the source's bytes: what a committed notebook records it was made from."""
    return hashlib.sha256(Path(py_path).read_bytes()).hexdigest()


def render(py_path):
    """The notebook for one source: cells as in the .py, no outputs, stable ids."""
    nb = jupytext.read(py_path, fmt="py:percent")
    for i, cell in enumerate(nb.cells):
        cell.id = f"cell-{i:02d}"
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    nb.metadata.setdefault("jupytext", {})["formats"] = "ipynb,py:percent"
    nb.metadata["jupytext"].pop("text_representation", None)
    return nb


def execute(nb, small, directory=NOTEBOOK_DIR):
    """Run ``nb`` top to bottom from ``directory`` (figures to a temporary directory)."""
    from nbclient import NotebookClient

    saved = {k: os.environ.get(k) for k in ("TEAC_NP_SMALL", "TEAC_NP_FIGDIR", "MPLBACKEND")}
    with tempfile.TemporaryDirectory(prefix="teac_np_sync_") as figdir:
        os.environ.update(TEAC_NP_SMALL="1" if small else "0", TEAC_NP_FIGDIR=figdir)
        os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend draws the figures
        try:
            NotebookClient(nb, kernel_name=KERNEL, timeout=3600,
                           resources={"metadata": {"path": str(directory)}}).execute()
        finally:
            for key, value in saved.items():
                os.environ.pop(key, None) if value is None else os.environ.update({key: value})
    for cell in nb.cells:
        cell.metadata.pop("execution", None)  # timestamps: they would differ every run
        if cell.cell_type == "code":
            cell.outputs = tidy_streams(cell.outputs)
    return nb


def tidy_streams(outputs):
    """Merge consecutive stdout (or stderr) outputs into one and keep, of each line that a
    progress bar rewrote with carriage returns, only its last state: the bar of a training
    run shows as its final line, not as hundreds of outputs."""
    merged = []
    for out in outputs:
        if (out.get("output_type") == "stream" and merged
                and merged[-1].get("output_type") == "stream"
                and merged[-1].get("name") == out.get("name")):
            merged[-1]["text"] += out["text"]
        else:
            merged.append(out)
    for out in merged:
        if out.get("output_type") == "stream":
            out["text"] = "\n".join(line.rsplit("\r", 1)[-1] for line in out["text"].split("\n"))
    return merged


def make(py_path, small):
    """The executed notebook text for ``py_path``, stamped with its source's hash."""
    nb = execute(render(py_path), small, Path(py_path).parent)
    nb.metadata["teac_np"] = {"source_sha256": source_hash(py_path),
                              "mode": "small" if small else "full"}
    return nbformat.writes(nb) + "\n"


def is_stale(py_path):
    """Why ``py_path``'s .ipynb is stale (missing, or made from another source), or ''."""
    ipynb = Path(py_path).with_suffix(".ipynb")
    if not ipynb.exists():
        return "missing"
    made_from = nbformat.read(ipynb, as_version=4).metadata.get("teac_np", {})
    if made_from.get("source_sha256") != source_hash(py_path):
        return "made from another version of its source"
    return ""


def sync(check=False, directory=NOTEBOOK_DIR, small=False, force=False, names=None):
    """Execute and write (or, with ``check``, only list) the stale notebooks, or with
    ``force`` every one; ``names`` (stems) keeps to those. Return the ones it chose."""
    stale = []
    for py_path in sources(directory):
        if names is not None and py_path.stem not in names:
            continue
        if force or is_stale(py_path):
            stale.append(py_path.with_suffix(".ipynb"))
            if not check:
                print(f"executing {py_path.name} ({'small' if small else 'full'} mode)",
                      flush=True)
                py_path.with_suffix(".ipynb").write_text(make(py_path, small), encoding="utf-8")
    return stale


def main(argv=None):
    parser = OneLineParser(prog="python scripts/sync_notebooks.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit with status 1 if any .ipynb is stale")
    parser.add_argument("--small", action="store_true",
                        help="execute with TEAC_NP_SMALL=1 (the committed ones run full size)")
    parser.add_argument("--force", action="store_true",
                        help="remake the notebooks even if they are current")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="only these notebooks, by stem (default: all)")
    args = parser.parse_args(argv)
    known = {p.stem for p in sources()}
    unknown = sorted(set(args.names) - known)
    if unknown:
        parser.error(f"no notebook named {', '.join(unknown)} in {NOTEBOOK_DIR}")
    stale = sync(check=args.check, small=args.small, force=args.force,
                 names=set(args.names) or None)
    verb = "stale" if args.check else "rewrote"
    for path in stale:
        print(f"{verb}: {path.relative_to(NOTEBOOK_DIR.parent)}")
    if not stale:
        print(f"all {len(sources())} notebooks in sync")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
