"""The lint runs with the tests: ruff over the package, the tests, scripts and notebooks.

Only the project's own paths are named, so an environment inside the clone (``.venv``,
which Ruff also skips through ``extend-exclude``) is never linted.
"""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = ["teac_np", "tests", "scripts", "notebooks", "docs"]
OUTPUT = {"build"}  # git-ignored build output (the site copies source files into it)


def test_ruff_clean():
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is not installed: pip install -e '.[dev]'")
    result = subprocess.run([ruff, "check", *PATHS], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr



def test_lint_paths_are_every_python_directory_of_the_project():
    """A new top-level directory with Python files must be added to PATHS to be linted."""
    dirs = {d.name for d in ROOT.iterdir() if d.is_dir() and not d.name.startswith(".")
            and not d.name.endswith(".egg-info") and d.name not in OUTPUT
            and next(d.rglob("*.py"), None)}
    assert dirs <= set(PATHS), sorted(dirs - set(PATHS))
