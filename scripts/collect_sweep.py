"""Copy a sweep's results, not its checkpoints, into the repository.

    python scripts/collect_sweep.py SWEEP_DIR DEST_DIR

Copies ``sweep.json`` and, of every finished or failed run, ``config.json`` and
``progress.csv`` (the files that are committed; checkpoints and replay buffers never are).
The copied ``sweep.json`` names its spec by its path inside the repository (or by its file
name alone, for a spec kept elsewhere), never by the machine's absolute path.
Runs still pending, running or stopped are left for a later copy. A run whose
``config.json`` does not list the environments it was made in (code before they were
recorded) gets an ``environment.json`` of this machine's libraries and CPU: run this on
the machine, and in the session, that made the run.

A sweep directory is read as untrusted input: a symbolic link anywhere below SWEEP_DIR, or a
``sweep.json``, ``config.json`` or ``progress.csv`` that is not a regular file, is refused
before anything is written (each is opened without following a link, so what is checked is
what is copied).
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import stat
import sys
from pathlib import Path

from teac_np.cli_args import OneLineParser
from teac_np.training.checkpoint_checks import parse_json
from teac_np.training.provenance import environment, recorded_environments

_PART = re.compile(r"^[A-Za-z0-9._+=-]+$")
_RESULTS = ("config.json", "progress.csv")
_REPOSITORY = Path(__file__).resolve().parents[1]
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW
_FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK  # a FIFO opens (then is refused)


class CollectError(ValueError):
    """A sweep directory that cannot be copied; the message names the file and the key."""


def read_record(sweep_dir):
    """``SWEEP_DIR/sweep.json``, whose runs are each named by a relative path inside the
    sweep."""
    path = Path(sweep_dir) / "sweep.json"
    fd = open_inside(sweep_dir, "sweep.json")
    if fd is None:
        raise CollectError(f"{path}: no such file (is {sweep_dir} a sweep's directory?)")
    try:
        with os.fdopen(fd, "rb") as fh:
            record = parse_json(fh.read())
        runs = record["runs"]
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
    if not isinstance(record.get("spec_file"), str):
        raise CollectError(f"{path}: spec_file is not a path")
    return record


def public_spec_file(spec_file):
    """``spec_file`` as the repository names it: its path inside the repository, or its
    file name for a spec kept elsewhere (so no machine's directories are committed)."""
    path = Path(spec_file)
    try:
        return path.resolve().relative_to(_REPOSITORY).as_posix()
    except (OSError, ValueError):
        return path.name


def open_inside(sweep_dir, name):
    """A read-only descriptor of the regular file ``SWEEP_DIR/name`` (``name`` a relative
    path), opened one part at a time without following a symbolic link; ``None`` when a
    part is missing. Anything else is a :class:`CollectError` naming the part."""
    parts = name.split("/")
    try:
        fd = os.open(sweep_dir, os.O_RDONLY | os.O_DIRECTORY)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CollectError(f"SWEEP_DIR {sweep_dir}: cannot open it ({exc.strerror})") from None
    try:
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            try:
                inner = os.open(part, _FILE_FLAGS if last else _DIR_FLAGS, dir_fd=fd)
            except FileNotFoundError:
                return None
            except OSError as exc:
                raise CollectError(_refusal(sweep_dir, "/".join(parts[:i + 1]), fd, part,
                                            exc)) from None
            os.close(fd)
            fd = inner
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise CollectError(f"{Path(sweep_dir) / name}: is not a regular file")
        opened, fd = fd, None
        return opened
    finally:
        if fd is not None:
            os.close(fd)


def _refusal(sweep_dir, name, parent_fd, part, exc):
    """Why ``SWEEP_DIR/name`` (``part`` of the directory ``parent_fd``) did not open."""
    path = Path(sweep_dir) / name
    try:
        mode = os.lstat(part, dir_fd=parent_fd).st_mode
    except OSError:
        mode = 0
    if stat.S_ISLNK(mode):
        target = os.path.realpath(path)
        if Path(target).is_relative_to(os.path.realpath(sweep_dir)):
            return f"{path}: is a symbolic link to {target}; collect follows none"
        return f"{path}: is a symbolic link to {target} (outside SWEEP_DIR); collect follows none"
    if exc.errno == errno.ENOTDIR:
        return f"{path}: is not a directory (a run's directory, or one holding runs)"
    return f"{path}: cannot open it ({exc.strerror})"


def _copy(sweep_dir, name, dest):
    """``SWEEP_DIR/name`` (opened by :func:`open_inside`; skipped when missing) to ``dest``,
    with its mode and times (as ``shutil.copy2`` keeps them)."""
    fd = open_inside(sweep_dir, name)
    if fd is None:
        return
    with os.fdopen(fd, "rb") as src:
        kept = os.fstat(src.fileno())
        with open(dest, "wb") as out:
            shutil.copyfileobj(src, out)
    os.chmod(dest, stat.S_IMODE(kept.st_mode))
    os.utime(dest, ns=(kept.st_atime_ns, kept.st_mtime_ns))


def collect(sweep_dir, dest):
    sweep_dir, dest = Path(sweep_dir), Path(dest)
    record = read_record(sweep_dir)
    runs = record["runs"]
    here, there = sweep_dir.resolve(), dest.resolve()
    if here == there or here in there.parents or there in here.parents:
        raise CollectError(f"DEST_DIR {dest} and SWEEP_DIR {sweep_dir} must not hold each other")
    done = {name: entry for name, entry in runs.items()
            if entry.get("state") in ("finished", "failed")}
    names = ["sweep.json", *(f"{name}/{file}" for name in done for file in _RESULTS)]
    for name in names:  # every file is checked before any is written
        fd = open_inside(sweep_dir, name)
        if fd is not None:
            os.close(fd)
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CollectError(f"DEST_DIR {dest}: cannot make it ({exc.strerror})") from None
    record["spec_file"] = public_spec_file(record["spec_file"])
    (dest / "sweep.json").write_text(json.dumps(record, indent=2) + "\n")
    copied = []
    for name, entry in done.items():
        (dest / name).mkdir(parents=True, exist_ok=True)
        for file in _RESULTS:
            _copy(sweep_dir, f"{name}/{file}", dest / name / file)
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
