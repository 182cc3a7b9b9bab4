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
import shutil
import sys
from pathlib import Path

from teac_np.cli_args import OneLineParser
from teac_np.training.provenance import environment, recorded_environments


def collect(sweep_dir, dest):
    sweep_dir, dest = Path(sweep_dir), Path(dest)
    record = json.loads((sweep_dir / "sweep.json").read_text())
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(sweep_dir / "sweep.json", dest / "sweep.json")
    copied = []
    for name, entry in record["runs"].items():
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
    for line in collect(args.sweep_dir, args.dest):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
