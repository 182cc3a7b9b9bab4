"""The notebook helpers in ``teac_np.analysis.notebook``: small mode, the figure directory, savefig,
the repository root, and that importing them does not pull in matplotlib."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest

from teac_np.analysis import notebook

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PROBE = ("import json, sys; from teac_np.analysis import notebook as nb; "
         "print(json.dumps({'small': nb.SMALL, 'figdir': str(nb.FIGDIR), "
         "'is_dir': nb.FIGDIR.is_dir(), 'mpl': 'matplotlib' in sys.modules}))")


def probe(tmp_path, **env):
    """Import ``teac_np.analysis.notebook`` in a fresh interpreter with ``env``; what it reports."""
    full_env = {k: v for k, v in os.environ.items()
                if k not in ("TEAC_NP_SMALL", "TEAC_NP_FIGDIR")}
    full_env.update(env)
    result = subprocess.run([sys.executable, "-c", PROBE], cwd=tmp_path, env=full_env,
                            capture_output=True, text=True, timeout=60, check=True)
    return json.loads(result.stdout)


def test_figdir_honours_the_env_var_and_is_created_on_import(tmp_path):
    target = tmp_path / "figs" / "nested"
    report = probe(tmp_path, TEAC_NP_FIGDIR=str(target), TEAC_NP_SMALL="1")
    assert Path(report["figdir"]) == target and report["is_dir"] and target.is_dir()
    assert report["small"] is True


def test_figdir_defaults_to_a_fresh_temporary_directory_and_small_is_off(tmp_path):
    first, second = probe(tmp_path), probe(tmp_path, TEAC_NP_SMALL="0")
    assert first["is_dir"] and second["is_dir"]
    assert first["figdir"] != second["figdir"]
    assert Path(first["figdir"]).name.startswith("teac_np_figures_")
    assert first["small"] is False and second["small"] is False
    for report in (first, second):
        Path(report["figdir"]).rmdir()  # empty: nothing but the directory was made


def test_importing_the_helpers_does_not_import_matplotlib(tmp_path):
    assert probe(tmp_path, TEAC_NP_FIGDIR=str(tmp_path / "f"))["mpl"] is False


def test_savefig_writes_a_non_empty_png_into_figdir(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setattr(notebook, "FIGDIR", tmp_path)
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1, 2], [0, 1, 4])
    assert notebook.savefig(fig, "probe.png") is None  # a cell ending with it shows no path
    plt.close(fig)
    data = (tmp_path / "probe.png").read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 1024


def test_repo_root_finds_the_checkout_from_a_subdirectory(monkeypatch):
    monkeypatch.chdir(ROOT / "notebooks")
    assert notebook.repo_root() == ROOT
    assert notebook.repo_root(ROOT / "teac_np" / "notebook.py") == ROOT


def test_repo_root_falls_back_to_the_package_location(tmp_path, monkeypatch):
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'other'\n")
    monkeypatch.chdir(tmp_path)  # an unrelated project: its pyproject.toml is skipped
    assert notebook.repo_root() == ROOT


def test_repo_root_raises_naming_where_it_looked(tmp_path):
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'other'\n")
    with pytest.raises(FileNotFoundError, match="pyproject.toml") as info:
        notebook.repo_root(tmp_path / "a")
    assert str((tmp_path / "a").resolve()) in str(info.value)


def test_setup_printing_sets_four_decimals():
    import numpy as np

    saved = np.get_printoptions()
    try:
        notebook.setup_printing()
        assert np.array2string(np.array([1 / 3, 1e-9])) == "[0.3333 0.    ]"
    finally:
        np.set_printoptions(**saved)
