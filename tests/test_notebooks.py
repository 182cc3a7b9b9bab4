"""The teaching notebooks: each runs top to bottom on a real kernel, matches its source, and
draws its figures.

Each committed ``.ipynb`` is its ``.py`` executed (``scripts/sync_notebooks.py``), and it
records the hash of the source it was made from: a notebook whose source changed since is
stale and fails here. Every notebook is also executed headless with nbclient on the
``python3`` kernel, in small mode (``TEAC_NP_SMALL=1``), from ``notebooks/`` as the working
directory, with its figures written to a temporary ``TEAC_NP_FIGDIR``. Notebook 6 also runs
against a directory of small fake run directories (``TEAC_NP_RESULTS_DIR``) to exercise the
committed-results path, and against an empty one to check that it skips gracefully.
"""

from __future__ import annotations

import re
from pathlib import Path

import jupytext
import nbformat
import pytest
from helpers_scripts import load_script
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

RESULTS_FIGURES = ["06_results_curve.png", "06_results_diagnostics.png"]  # only with results
FIGURE_NAME = re.compile(r"[\"'](\d\d_\w+\.png)[\"']")


def promised_figures(source):
    """The figures a notebook source names (``"NN_name.png"``), but for the committed-results
    figures of notebook 6, which it draws only when the results are there."""
    names = dict.fromkeys(FIGURE_NAME.findall(Path(source).read_text(encoding="utf-8")))
    return [n for n in names if n not in RESULTS_FIGURES]


EXPECTED_FIGURES = {p.stem: promised_figures(p) for p in sorted(NB_DIR.glob("[0-9][0-9]_*.py"))}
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
    assert len(EXPECTED_FIGURES) >= 8
    for stem, figures in EXPECTED_FIGURES.items():
        assert (NB_DIR / f"{stem}.ipynb").is_file(), f"{stem}.ipynb is missing"
        assert figures, f"{stem}.py saves no figure"
        assert all(f.startswith(stem[:3]) for f in figures), (stem, figures)


def test_promised_figures_are_read_from_the_source(tmp_path):
    source = tmp_path / "05_x.py"
    source.write_text('savefig(fig, "05_a.png")\nname = \'05_b.png\'\nsavefig(fig, "05_a.png")\n')
    assert promised_figures(source) == ["05_a.png", "05_b.png"]
    assert "06_trust_region.png" in EXPECTED_FIGURES["06_training_on_hopper"]
    assert "06_results_curve.png" not in EXPECTED_FIGURES["06_training_on_hopper"]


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
def test_committed_ipynb_is_executed_from_its_current_source(name):
    """Stale (made from another version of its .py), unexecuted or failed: the test fails."""
    sync = _load_sync_script()
    reason = sync.is_stale(NB_DIR / f"{name}.py")
    assert not reason, f"{name}.ipynb is stale ({reason}): run python scripts/sync_notebooks.py"
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    assert nb.metadata["teac_np"]["mode"] in ("full", "small")
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and cell.source.strip():
            assert cell.execution_count is not None, f"{name}: cell {i} was not executed"
            errors = [o for o in cell.outputs if o.get("output_type") == "error"]
            assert not errors, f"{name}: cell {i} raised {errors[0].get('ename')}"


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_committed_ipynb_shows_its_figures(name):
    """A student who opens the .ipynb on the repository's web page sees every figure."""
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "image/png" in o.get("data", {})]
    assert len(images) >= len(EXPECTED_FIGURES[name]), (
        f"{name}.ipynb shows {len(images)} figures; its source saves {EXPECTED_FIGURES[name]}")


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_committed_ipynb_shows_no_path_of_the_machine_that_made_it(name):
    """No output shows where the sync wrote its figures (``PosixPath('/tmp/…')``) or any
    other path of the machine that executed it: a student sees the figure, not our disk."""
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    for i, cell in enumerate(nb.cells):
        for output in cell.get("outputs", []):
            text = output.get("text", "") + output.get("data", {}).get("text/plain", "")
            assert "PosixPath(" not in text and "teac_np_sync_" not in text, (
                f"{name}: cell {i} shows a path: {text[:120]!r}")
            assert str(ROOT) not in text, f"{name}: cell {i} shows {ROOT}: {text[:120]!r}"


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_notebook_opens_with_what_it_teaches_and_closes_with_what_to_try_next(name):
    nb = jupytext.read(NB_DIR / f"{name}.py", fmt="py:percent")
    first, last = nb.cells[0], nb.cells[-1]
    assert first.cell_type == "markdown" and first.source.startswith("# ")
    assert "Eq." in first.source, "the opening cell names the equations it teaches"
    assert last.cell_type == "markdown" and "What to try next" in last.source


def test_sync_script_renders_the_committed_cells_and_finds_a_stale_notebook(tmp_path):
    sync = _load_sync_script()
    for py_path in sync.sources():
        committed = nbformat.read(py_path.with_suffix(".ipynb"), as_version=4)
        rendered = sync.render(py_path)
        assert [(c.cell_type, c.source, c.id) for c in rendered.cells] == [
            (c.cell_type, c.source, c.id) for c in committed.cells], py_path.name
    source = sync.sources()[0]
    (tmp_path / source.name).write_text(source.read_text(encoding="utf-8"), encoding="utf-8")
    assert sync.sync(check=True, directory=tmp_path) == [tmp_path / f"{source.stem}.ipynb"]
    (tmp_path / f"{source.stem}.ipynb").write_text(source.with_suffix(".ipynb").read_text())
    assert sync.sync(check=True, directory=tmp_path) == []  # the committed one is current
    with (tmp_path / source.name).open("a", encoding="utf-8") as f:
        f.write("\n# %%\nprint('an edit')\n")
    assert sync.is_stale(tmp_path / source.name) == "made from another version of its source"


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
    assert "teac-paper: 2 seeds" in text and "sac-eq48: 2 seeds" in text  # by stable name


def test_06_skips_the_committed_results_when_absent(monkeypatch, tmp_path):
    empty = tmp_path / "no_results"
    empty.mkdir()
    figdir = tmp_path / "figures"
    nb = execute("06_training_on_hopper", monkeypatch, figdir, TEAC_NP_RESULTS_DIR=str(empty))
    assert SKIP_MESSAGE in stdout_of(nb)
    assert not any((figdir / name).exists() for name in RESULTS_FIGURES)


def test_sync_keeps_a_progress_bars_last_state_in_one_output():
    tidy = _load_sync_script().tidy_streams
    outputs = [nbformat.v4.new_output("stream", name="stderr", text="  0%|  | 0/9\r"),
               nbformat.v4.new_output("stream", name="stderr", text=" 50%|# | 4/9\r100%| 9/9\n"),
               nbformat.v4.new_output("stream", name="stdout", text="done\n")]
    merged = tidy(outputs)
    assert [o["name"] for o in merged] == ["stderr", "stdout"]
    assert merged[0]["text"] == "100%| 9/9\n" and merged[1]["text"] == "done\n"
