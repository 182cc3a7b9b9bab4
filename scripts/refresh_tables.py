"""Put each committed table ``results/NAME.md`` between its markers in the READMEs (and in
``derivations/divergence.md``).

    python scripts/refresh_tables.py

A README holds a table as ``<!-- NAME table -->`` … ``<!-- /NAME table -->``;
``scripts/figures_and_tables.sh`` writes ``results/NAME.md`` and then runs this, so the prose
never shows a table the CSVs no longer give (``tests/test_results_tables.py`` checks it).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from teac_np.cli_args import OneLineParser

ROOT = Path(__file__).resolve().parents[1]
READMES = (ROOT / "README.md", ROOT / "results" / "README.md",
           ROOT / "derivations" / "divergence.md")
MARKED = re.compile(r"(<!-- (?P<name>[\w-]+) table -->\n)(?P<body>.*?)\n?"
                    r"(<!-- /(?P=name) table -->)", re.S)  # an empty pair is filled too


def marked_tables(text):
    """The ``(name, body)`` of every marked table in ``text``, in order."""
    return [(m["name"], m["body"]) for m in MARKED.finditer(text)]


def refresh(text, tables_dir):
    """``text`` with every marked table replaced by ``tables_dir/NAME.md``; the names
    without a file are returned too (their tables are left as they were)."""
    missing = []

    def replace(m):
        path = tables_dir / f"{m['name']}.md"
        if not path.exists():
            missing.append(m["name"])
            return m[0]
        return m[1] + path.read_text().strip() + "\n" + m[4]

    return MARKED.sub(replace, text), missing


def main(argv=None):
    OneLineParser(prog="python scripts/refresh_tables.py",
                  description="put results/NAME.md tables into the READMEs").parse_args(argv)
    status = 0
    for readme in READMES:
        text, missing = refresh(readme.read_text(), ROOT / "results")
        readme.write_text(text)
        for name in missing:
            print(f"{readme.relative_to(ROOT)}: no results/{name}.md for its {name} table",
                  file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
