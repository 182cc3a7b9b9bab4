"""Which code made a run: the git commit of the package's checkout, if it is one."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]


def code_commit(package_dir=PACKAGE_DIR):
    """``"<sha>"``, ``"<sha>+dirty"`` when the package's files differ from it, or None.

    Only the package's own files count as dirty (results or notes being edited beside it
    do not change the numbers). None when the package is not in a git checkout.
    """
    def git(*args):
        return subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{sha}+dirty" if dirty else sha


def recorded_commits(run_dir):
    """The commits a run's ``config.json`` lists (``[]`` when it has none or is unreadable)."""
    try:
        commits = json.loads((Path(run_dir) / "config.json").read_text()).get("code_commits", [])
        return [c for c in commits if isinstance(c, str)]
    except (OSError, ValueError, AttributeError, TypeError):
        return []
