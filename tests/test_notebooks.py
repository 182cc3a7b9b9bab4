"""The teaching notebooks: each runs top to bottom on a real kernel, matches its source, and
draws its figures.

Every notebook is executed headless with nbclient on the ``python3`` kernel, in small mode
(``TEAC_NP_SMALL=1``), from ``notebooks/`` as the working directory, with its figures
written to a temporary ``TEAC_NP_FIGDIR``. Notebook 6 also runs against a directory of
small fake run directories (``TEAC_NP_RESULTS_DIR``) to exercise the committed-results
path, and against an empty one to check that it skips gracefully.
"""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from helpers_scripts import load_script
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

EXPECTED_FIGURES = {
    "01_networks_and_backprop": ["01_fd_step_size.png", "01_gradcheck_suite.png"],
    "02_squashed_gaussian": ["02_tanh_correction.png", "02_densities.png", "02_entropy.png"],
    "03_critic": ["03_critic_steps.png", "03_lemma1_convergence.png"],
    "04_actor": ["04_closed_form.png", "04_actor_iterates.png", "04_three_fixed_points.png",
                 "04_lemma2.png"],
    "05_dual_variables": ["05_duals_trust_region_active.png", "05_duals_entropy_active.png",
                          "05_direct_vs_log.png", "05_eta_rules.png"],
    "06_training_on_hopper": ["06_learning_curve.png", "06_plot_runs_curve.png",
                              "06_plot_runs_diagnostics.png", "06_trust_region.png"],
    "07_paper_vs_published_code": ["07_old_logp_estimators.png", "07_actor_gradients.png",
                                   "07_dual_schemes.png", "07_short_run.png"],
    "08_why_the_paper_diverges": ["08_cascade.png", "08_dual_step.png"],
    "09_two_trust_regions": ["09_ratio_distribution.png", "09_epoch_kl_vs_tau.png",
                             "09_far_sample.png"],
}
RESULTS_FIGURES = ["06_results_curve.png", "06_results_diagnostics.png"]
SKIP_MESSAGE = "No committed results under"


def _load_sync_script():
    return load_script("sync_notebooks")


def execute(name, monkeypatch, figdir, **env):
    """Run ``notebooks/<name>.ipynb`` on a fresh kernel; return the executed notebook."""
    monkeypatch.setenv("TEAC_NP_SMALL", "1")
    monkeypatch.setenv("TEAC_NP_FIGDIR", str(figdir))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    before = set(NB_DIR.iterdir())
    client = NotebookClient(nb, kernel_name="python3", timeout=600,
                            resources={"metadata": {"path": str(NB_DIR)}})
    client.execute()  # raises CellExecutionError, with the traceback, on any cell error
    created = set(NB_DIR.iterdir()) - before
    assert not created, f"{name} wrote into notebooks/: {sorted(p.name for p in created)}"
    return nb


def stdout_of(nb):
    return "".join(out.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                   for out in cell.get("outputs", []) if out.get("output_type") == "stream")


def assert_pngs(figdir, names):
    for name in names:
        path = Path(figdir) / name
        assert path.is_file(), f"figure {name} was not written"
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE, f"{name} is not a PNG"
        assert len(data) > 1024, f"{name} is only {len(data)} bytes"


def make_fake_results(directory):
    """Tiny runs in the committed layout <variant>_seed<k>; seed 2 left out on purpose."""
    from teac_np.training.config import make_config
    from teac_np.training.loop import Trainer

    for variant in ("teac", "sac"):
        for seed in (0, 1):
            config = make_config(variant, env="Hopper-v5", seed=seed, total_steps=600,
                                 hidden=(16, 16), start_steps=300, update_after=200,
                                 eval_every=200, eval_episodes=1)
            Trainer(config, Path(directory) / f"{variant}_seed{seed}").run(progress=False)


# --- structure and sync (no kernel) --------------------------------------------------------


def test_every_notebook_has_a_source_a_pair_and_expected_figures():
    sources = sorted(p.stem for p in NB_DIR.glob("[0-9][0-9]_*.py"))
    assert sources == sorted(EXPECTED_FIGURES)
    for stem in sources:
        assert (NB_DIR / f"{stem}.ipynb").is_file(), f"{stem}.ipynb is missing"


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_ipynb_is_in_sync_with_its_py_source(name):
    from_py = jupytext.read(NB_DIR / f"{name}.py", fmt="py:percent")
    from_ipynb = jupytext.read(NB_DIR / f"{name}.ipynb")
    cells_py = [(c.cell_type, c.source) for c in from_py.cells]
    cells_ipynb = [(c.cell_type, c.source) for c in from_ipynb.cells]
    assert cells_py == cells_ipynb, (f"{name}.ipynb is stale: run python "
                                     "scripts/sync_notebooks.py")
    assert from_ipynb.metadata["kernelspec"]["name"] == "python3"


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_ipynb_is_committed_without_outputs(name):
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"cell {i} has outputs"


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_notebook_opens_with_what_it_teaches_and_closes_with_what_to_try_next(name):
    nb = jupytext.read(NB_DIR / f"{name}.py", fmt="py:percent")
    first, last = nb.cells[0], nb.cells[-1]
    assert first.cell_type == "markdown" and first.source.startswith("# ")
    assert "Eq." in first.source, "the opening cell names the equations it teaches"
    assert last.cell_type == "markdown" and "What to try next" in last.source


def test_sync_script_reproduces_the_committed_notebooks(tmp_path):
    sync = _load_sync_script()
    for py_path in sync.sources():
        (tmp_path / py_path.name).write_text(py_path.read_text(encoding="utf-8"))
    assert len(sync.sync(check=True, directory=tmp_path)) == len(EXPECTED_FIGURES)
    sync.sync(directory=tmp_path)
    assert sync.sync(check=True, directory=tmp_path) == []
    for py_path in sync.sources():
        ipynb = py_path.with_suffix(".ipynb")
        assert (tmp_path / ipynb.name).read_text() == ipynb.read_text(), ipynb.name


# --- execution on a real kernel ------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_notebook_executes_and_draws_its_figures(name, monkeypatch, tmp_path):
    execute(name, monkeypatch, tmp_path)
    assert_pngs(tmp_path, EXPECTED_FIGURES[name])


def test_06_plots_committed_results_from_run_directories(monkeypatch, tmp_path):
    results = tmp_path / "results"
    make_fake_results(results)
    figdir = tmp_path / "figures"
    nb = execute("06_training_on_hopper", monkeypatch, figdir, TEAC_NP_RESULTS_DIR=str(results))
    assert_pngs(figdir, EXPECTED_FIGURES["06_training_on_hopper"] + RESULTS_FIGURES)
    text = stdout_of(nb)
    assert "found 4 runs" in text and "teac_seed2" in text  # the missing seeds are named
    assert "teac: 2 seeds" in text and "sac: 2 seeds" in text


def test_06_skips_the_committed_results_when_absent(monkeypatch, tmp_path):
    empty = tmp_path / "no_results"
    empty.mkdir()
    figdir = tmp_path / "figures"
    nb = execute("06_training_on_hopper", monkeypatch, figdir, TEAC_NP_RESULTS_DIR=str(empty))
    assert SKIP_MESSAGE in stdout_of(nb)
    assert not any((figdir / name).exists() for name in RESULTS_FIGURES)
