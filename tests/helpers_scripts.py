"""Loading a file of ``scripts/`` (not a package) as a module, and running a ``main``, for
their tests."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name):
    """``scripts/NAME.py`` as a module."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def exit_code_of(main, argv):
    """``main(argv)``'s exit code, whether it returns it or raises SystemExit."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code
