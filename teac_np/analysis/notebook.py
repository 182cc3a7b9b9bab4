"""Helpers for the teaching notebooks in ``notebooks/``; the algorithm does not need them.

Every notebook starts the same way: read the small-mode switch, pick a figure directory,
set NumPy's print options, save each figure where the notebook tests look for it. This
module holds that setup once.

* ``SMALL``: ``True`` when ``TEAC_NP_SMALL=1`` (fewer steps, smaller networks, fewer
  Monte Carlo samples).
* ``FIGDIR``: where figures are written: ``TEAC_NP_FIGDIR`` if set, else a fresh temporary
  directory; created once, when this module is imported.
* ``savefig(fig, name)``, ``repo_root()``, ``setup_printing()``.

matplotlib is imported only inside ``savefig``, so importing this module stays light.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

SMALL: bool = os.environ.get("TEAC_NP_SMALL") == "1"


def _figure_dir() -> Path:
    """``TEAC_NP_FIGDIR`` if set and non-empty, else a new temporary directory; created."""
    figdir = Path(os.environ.get("TEAC_NP_FIGDIR") or tempfile.mkdtemp(prefix="teac_np_figures_"))
    figdir.mkdir(parents=True, exist_ok=True)
    return figdir


FIGDIR: Path = _figure_dir()


def setup_printing() -> None:
    """NumPy print options shared by the notebooks: 4 decimals, no scientific noise."""
    np.set_printoptions(precision=4, suppress=True, linewidth=100)


def savefig(fig, name: str) -> None:
    """Lay out ``fig``, write it to ``FIGDIR / name`` at 100 dpi and show it.

    The notebook tests check that every promised figure is written to ``FIGDIR``. Nothing
    is returned, so a cell that ends with the call shows the figure and no path.
    """
    import matplotlib.pyplot as plt

    path = FIGDIR / name
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.show()


def repo_root(*starts: Path) -> Path:
    """The repository root: the nearest directory holding ``pyproject.toml`` and ``teac_np/``.

    Searched upward from each of ``starts`` in turn; by default from the working directory,
    then from this package's location (for a notebook opened elsewhere). Requiring the
    ``teac_np`` directory as well skips an unrelated project's ``pyproject.toml``.
    Raises ``FileNotFoundError`` naming the places searched when there is none (for example
    when the package is installed from a wheel and run outside a checkout).
    """
    if not starts:
        starts = (Path.cwd(), Path(__file__).parent)
    searched = []
    for start in starts:
        start = Path(start).resolve()
        searched.append(str(start))
        for candidate in (start, *start.parents):
            if (candidate / "pyproject.toml").is_file() and (candidate / "teac_np").is_dir():
                return candidate
    raise FileNotFoundError("no directory holding pyproject.toml and teac_np/ above "
                            + " or ".join(searched))
