"""Copy a sweep's results, not its checkpoints, into the repository.

    python scripts/collect_sweep.py SWEEP_DIR DEST_DIR

Copies ``sweep.json`` and, of every finished or failed run, ``config.json`` and
``progress.csv`` (the files that are committed; checkpoints and replay buffers never are).
Runs still pending, running or stopped are left for a later copy. A run whose
``config.json`` does not list the environments it was made in (code before they were
recorded) gets an ``environment.json`` of this machine's libraries and CPU: run this on
the machine, and in the session, that made the run.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

from teac_np.cli_args import OneLineParser
from teac_np.training.provenance import environment, recorded_environments

_PART = re.compile(r"^[A-Za-z0-9._+=-]+$")


class CollectError(ValueError):
    """A sweep directory that cannot be copied; the message names the file and the key."""


def read_record(sweep_dir):
    """The runs of ``SWEEP_DIR/sweep.json``, each name a relative path inside the sweep."""
    path = Path(sweep_dir) / "sweep.json"
    try:
        record = json.loads(path.read_text())
        runs = record["runs"]
    except FileNotFoundError:
        raise CollectError(f"{path}: no such file (is {sweep_dir} a sweep's directory?)") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CollectError(f"{path}: not a sweep record ({exc})") from None
    except (KeyError, TypeError):
        raise CollectError(f"{path}: not a sweep record (no runs table)") from None
    if not isinstance(runs, dict):
        raise CollectError(f"{path}: runs is not a table")
    for name, entry in runs.items():
        parts = name.split("/")
        if not all(_PART.match(p) and p not in (".", "..") for p in parts):
            raise CollectError(f"{path}: run name {name!r} is not a path inside the sweep")
        if not isinstance(entry, dict):
            raise CollectError(f"{path}: run {name}'s entry is not a table")
    return runs


def collect(sweep_dir, dest):
    sweep_dir, dest = Path(sweep_dir), Path(dest)
    runs = read_record(sweep_dir)
    here, there = sweep_dir.resolve(), dest.resolve()
    if here == there or here in there.parents or there in here.parents:
        raise CollectError(f"DEST_DIR {dest} and SWEEP_DIR {sweep_dir} must not hold each other")
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CollectError(f"DEST_DIR {dest}: cannot make it ({exc.strerror})") from None
    shutil.copy2(sweep_dir / "sweep.json", dest / "sweep.json")
    copied = []
    for name, entry in runs.items():
        if entry.get("state") not in ("finished", "failed"):
            continue
        (dest / name).mkdir(parents=True, exist_ok=True)
        for file in ("config.json", "progress.csv"):
            if (sweep_dir / name / file).exists():
                shutil.copy2(sweep_dir / name / file, dest / name / file)
        record_file = dest / name / "environment.json"
        if not recorded_environments(dest / name) and not record_file.exists():
            record_file.write_text(json.dumps({"environment": environment(), "recorded_by":
                                               "scripts/collect_sweep.py, on the machine that "
                                               "made the run"}, indent=2) + "\n")
        copied.append(f"{name} ({entry['state']})")
    return copied


def main(argv=None):
    parser = OneLineParser(prog="python scripts/collect_sweep.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", metavar="SWEEP_DIR", help="the sweep (its sweep.json)")
    parser.add_argument("dest", metavar="DEST_DIR", help="where the results are copied")
    args = parser.parse_args(argv)
    try:
        copied = collect(args.sweep_dir, args.dest)
    except OSError as exc:
        print(f"{parser.prog}: error: {exc.filename or args.dest}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    except CollectError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    for line in copied:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
