"""``teac-np summarize`` and ``plot --by`` on run directories written by hand."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from helpers_analysis import table_rows
from scipy import stats

from teac_np import cli
from teac_np.analysis.plotting import numeric_values
from teac_np.analysis.runs import find_runs, group_runs
from teac_np.analysis.summarize import summarize, welch_interval
from teac_np.training.progress import CSV_COLUMNS


def write_run(run_dir, returns, variant="teac", tau=0.005, total=100_000, alpha=1.0,
              every=4_000, sps=200.0):
    """A run whose evaluation ``k`` (at step every·(k+1)) returned ``returns[k]``."""
    run_dir.mkdir(parents=True)
    config = {"variant": variant, "tau": tau, "seed": 0, "total_steps": total, "env": "Hopper-v5",
              "learn_alpha": True, "learn_beta": True}
    (run_dir / "config.json").write_text(json.dumps({"config": config}))
    with open(run_dir / "progress.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for k, ret in enumerate(returns):
            step = every * (k + 1)
            row = dict.fromkeys(CSV_COLUMNS, 0.0)
            row.update(step=step, wall_time=step / sps, eval_return_mean=ret, alpha=alpha,
                       beta=0.5)
            writer.writerow(row)


def sweep_tree(root):
    """Two τ values × two seeds, named as a sweep names its runs."""
    steps = np.arange(1, 26) * 4_000  # 4k ... 100k
    for tau in (0.005, 0.1):
        for seed in (0, 1):
            returns = steps / 100 + (1000 if tau == 0.1 else 0) + 10 * seed
            write_run(root / f"tau={tau}" / f"seed={seed}", returns.tolist(), tau=tau)
    write_run(root / "tau=0.5" / "seed=0", [50.0] * 11, tau=0.5, alpha=2e3)  # stopped at 44k


def test_summarize_groups_by_swept_value_and_reports_each_column(tmp_path):
    sweep_tree(tmp_path)
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], by=["tau"]))}
    assert list(rows) == ["tau=0.005", "tau=0.1", "tau=0.5"]
    small = rows["tau=0.005"]
    assert small["seeds"] == "2"
    assert small["return at 48,000"] == "485 (480–490)"  # 48k/100 + 10·seed
    assert small["return at 100,000"] == "1005 (1000–1010)"
    # evaluations at 80k, 84k, …, 100k: mean step 90k → 900, +10·seed
    assert small["evaluations 80k–100k, mean over seeds"] == "905 (900–910)"
    # two seeds: the bootstrap's ends are the two scores (each resample of both is 1/4)
    assert small["IQM [95% CI]"] == small["mean [95% CI]"] == "905 [900, 910]"
    assert small["stopped early"] == "0" and small["env-steps/s"] == "200 (200–200)"
    stopped = rows["tau=0.5"]
    assert stopped["stopped early"] == "1" and stopped["return at 100,000"] == "—"
    assert stopped["IQM [95% CI]"] == stopped["mean [95% CI]"] == "—"  # no 80k–100k score
    assert stopped["α or β left [1e-3, 1e3]"] == "1 (α above: 1)"
    assert small["α or β left [1e-3, 1e3]"] == "0"
    assert stopped["last step reached"] == "44,000"


def test_summarize_cli_default_groups_are_the_swept_values_without_the_seed(tmp_path, capsys):
    sweep_tree(tmp_path)
    assert cli.main(["summarize", str(tmp_path)]) == 0
    groups = [r["group"] for r in table_rows(capsys.readouterr().out)]
    assert groups == ["tau=0.005", "tau=0.1", "tau=0.5"]


def test_groups_by_a_field_come_in_the_order_of_its_values_numbers_by_value(tmp_path):
    for tau in (10.0, 2.0, 0.5):
        write_run(tmp_path / f"tau={tau}" / "seed=0", [1.0], tau=tau)
    write_run(tmp_path / "other" / "seed=0", [1.0], tau=2.0)  # no swept tau: its config's
    given = [tmp_path / "tau=10.0" / "seed=0", tmp_path / "other" / "seed=0",
             tmp_path / "tau=0.5" / "seed=0", tmp_path / "tau=2.0" / "seed=0"]
    groups = group_runs(given, by=["tau"])
    assert list(groups) == ["tau=0.5", "tau=2.0", "tau=10.0"]  # as text, "10.0" < "2.0"
    assert [run for run, _, _ in groups["tau=2.0"]] == given[1:2] + given[3:]


def test_welch_interval_matches_the_textbook_formula():
    # a = [1, 2, 3], b = [0, 0, 1]: variances 1 and 1/3, se² = 1/3 + 1/9 = 4/9, and the
    # Welch–Satterthwaite df = (4/9)² / ((1/3)²/2 + (1/9)²/2) = 3.2
    diff, low, high = welch_interval([1.0, 2.0, 3.0, np.nan], [0.0, 0.0, 1.0])
    half = stats.t.ppf(0.975, 3.2) * 2 / 3
    assert diff == pytest.approx(5 / 3)
    assert (low, high) == (pytest.approx(5 / 3 - half), pytest.approx(5 / 3 + half))
    assert welch_interval([5.0, 5.0], [2.0, 2.0])[0] == 3.0  # no spread: no interval
    assert np.isnan(welch_interval([5.0, 5.0], [2.0, 2.0])[1])
    assert welch_interval([5.0, 6.0], [2.0])[0] == 3.5  # one seed: no interval
    assert np.isnan(welch_interval([5.0, 6.0], [2.0])[1])


def test_welch_interval_covers_the_true_difference_95_percent_of_the_time_at_3_seeds():
    rng = np.random.default_rng(11)
    trials, hits = 2000, 0
    for _ in range(trials):
        a, b = rng.normal(10.0, 1.0, 3), rng.normal(0.0, 3.0, 3)  # unequal variances
        _, low, high = welch_interval(a, b)
        hits += low <= 10.0 <= high
    # (a percentile bootstrap of the same data covers about 79%: see the README)
    assert 0.935 <= hits / trials <= 0.985, hits / trials


def test_summarize_versus_adds_the_difference_from_one_group(tmp_path, capsys):
    sweep_tree(tmp_path)
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], ["tau"], "tau=0.005"))}
    column = "80k–100k minus tau=0.005 (95% Welch t interval); P(better) [95% CI]"
    assert rows["tau=0.005"][column] == "reference"
    # scores 1900 and 1910 against 900 and 910: se = √(50/2 + 50/2) = √50, df = 2; every
    # run above every reference run, in every resample: P(better) 1 [1, 1]
    half = stats.t.ppf(0.975, 2) * np.sqrt(50)
    assert rows["tau=0.1"][column] == f"+1000 ({1000 - half:+.0f} to {1000 + half:+.0f}; " \
        "2 vs 2 seeds); P(better) 1.00 [1.00, 1.00]"
    assert rows["tau=0.5"][column] == "— (0 vs 2 seeds)"  # stopped at 44k: no score
    for seed, (low, high) in enumerate(((5.0, 7.0), (6.0, 9.0))):  # two more environments
        write_run(tmp_path / "walker" / "tau=0.005" / f"seed={seed}", [low] * 25, tau=0.005)
        write_run(tmp_path / "walker" / "tau=0.1" / f"seed={seed}", [high] * 25, tau=0.1)
    write_run(tmp_path / "cheetah" / "tau=0.1" / "seed=0", [1.0] * 25, tau=0.1)
    for env, folder in (("Walker2d-v5", "walker"), ("HalfCheetah-v5", "cheetah")):
        for path in (tmp_path / folder).rglob("config.json"):
            path.write_text(path.read_text().replace("Hopper-v5", env))
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], ["tau"], "tau=0.005"))}
    assert list(rows)[:3] == ["HalfCheetah-v5: tau=0.1", "Hopper-v5: tau=0.005",
                              "Hopper-v5: tau=0.1"]  # environment first, then τ by value
    assert rows["Walker2d-v5: tau=0.1"][column].startswith("+2 (")  # 8 - 5.5: its own env's
    assert rows["Walker2d-v5: tau=0.1"][column].endswith("P(better) 1.00 [1.00, 1.00]")
    assert rows["Hopper-v5: tau=0.1"][column].startswith("+1000 (")
    assert rows["HalfCheetah-v5: tau=0.1"][column] == "no such group here"
    assert cli.main(["summarize", str(tmp_path), "--by", "tau", "--versus", "tau=9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--versus tau=9: no such group" in err


def test_summarize_iqm_is_the_mean_of_the_middle_half_and_p_better_of_equal_groups_half(
        tmp_path):
    """Eight seeds scoring 100, …, 700 and 10,000: the IQM is the mean of 300–600, the mean
    1,600; a group of the same scores is better half the time. Bug caught: the IQM column
    showing the mean, or the columns swapped."""
    scores = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 10_000.0]
    for tau in (0.005, 0.1):
        for seed, score in enumerate(scores):
            write_run(tmp_path / f"tau={tau}" / f"seed={seed}", [score] * 25, tau=tau)
    write_run(tmp_path / "tau=0.5" / "seed=0", [1.0] * 25, tau=0.5)  # one seed
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], ["tau"], "tau=0.005"))}
    assert rows["tau=0.1"]["IQM [95% CI]"].startswith("450 [")
    assert rows["tau=0.1"]["mean [95% CI]"].startswith("1600 [")
    versus = rows["tau=0.1"]["80k–100k minus tau=0.005 (95% Welch t interval); P(better) [95% CI]"]
    assert versus.startswith("+0 (") and " P(better) 0.50 [" in versus
    assert rows["tau=0.5"]["IQM [95% CI]"] == "1 (no interval)"
    assert rows["tau=0.5"]["80k–100k minus tau=0.005 (95% Welch t interval); P(better) [95% CI]"] \
        .endswith("8 seeds); P(better) 0.00 (no interval)")


def test_group_by_an_unknown_field_is_an_error_naming_it(tmp_path):
    sweep_tree(tmp_path)
    with pytest.raises(ValueError, match="--by gamma_x"):
        group_runs(find_runs([tmp_path]), by=["gamma_x"])


def test_find_runs_refuses_a_directory_without_runs(tmp_path):
    with pytest.raises(FileNotFoundError, match="holds no run"):
        find_runs([tmp_path])


def test_plot_by_field_writes_both_figures(tmp_path, capsys):
    sweep_tree(tmp_path / "sw")
    out = tmp_path / "fig.png"
    assert cli.main(["plot", str(tmp_path / "sw"), "--by", "tau", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    assert (tmp_path / "fig_diagnostics.png").exists()
    # by a numeric field: a second row, each seed's 80k-100k score against τ
    groups = group_runs(find_runs([tmp_path / "sw"]), ["tau"])
    assert numeric_values(groups, ["tau"]) == {"tau=0.005": 0.005, "tau=0.1": 0.1,
                                               "tau=0.5": 0.5}
    assert numeric_values(group_runs(find_runs([tmp_path / "sw"]), ["variant"]),
                          ["variant"]) is None
    assert _png_size(out)[1] == 2 * 4.2 * 120  # two rows of 4.2 inches at 120 dpi
    assert cli.main(["plot", str(tmp_path / "sw"), "--by", "variant", "--out", str(out)]) == 0
    assert _png_size(out)[1] == 4.2 * 120


def _png_size(path):
    header = path.read_bytes()[16:24]  # the IHDR chunk: width, height
    return int.from_bytes(header[:4], "big"), int.from_bytes(header[4:], "big")


def test_the_first_runs_table_is_what_summarize_prints_from_the_committed_csvs():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "results" / "README.md").read_text()
    names = {"teac": "teac-paper", "sac": "sac-eq48"}  # the configurations' stable names
    for line in summarize([root / "results" / "hopper"], names=names).splitlines():
        assert line in readme, f"results/README.md lacks the summarize row: {line}"


def test_a_sweeps_runs_still_going_are_marked_and_not_counted_as_stopped(tmp_path):
    sweep_tree(tmp_path)
    record = {"runs": {"tau=0.5/seed=0": {"state": "running"}}}
    (tmp_path / "sweep.json").write_text(json.dumps(record))
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], by=["tau"]))}
    assert rows["tau=0.5"]["stopped early"] == "0"
    assert rows["tau=0.5"]["last step reached"] == "44,000 (going)"
    record["runs"]["tau=0.5/seed=0"]["state"] = "failed"
    (tmp_path / "sweep.json").write_text(json.dumps(record))
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], by=["tau"]))}
    assert rows["tau=0.5"]["stopped early"] == "1"


def test_the_duals_column_counts_runs_and_names_each_dual_and_side():
    """A run whose α blew up and whose β fell to 0 counts once, under both; a fixed dual
    (SAC's α ≡ 0) never counts.

    Bug caught: counting runs per side (two for one run), or α's 0 in a `sac` run.
    """
    from teac_np.analysis.summarize import _duals_cell

    def run(alpha, beta, learn_alpha=True):
        prog = {"alpha": np.array(alpha, dtype=float), "beta": np.array(beta, dtype=float)}
        return None, prog, {"learn_alpha": learn_alpha, "learn_beta": True}

    both = run([1.0, 5e3], [0.5, 0.0])
    beta_slack = run([1.0, 0.9], [0.5, 0.0])
    sac = run([0.0, 0.0], [0.5, 0.4], learn_alpha=False)
    assert _duals_cell([both, beta_slack, sac]) == "2 (α above: 1, β below: 2)"
    assert _duals_cell([sac]) == "0"
    ppo = (None, {"value_loss": np.array([1.0, 0.5])}, {"algo": "ppo"})
    assert _duals_cell([ppo]) == "—"  # PPO has no dual: no count, not a count of 0
    fixed = run([0.0, 0.0], [0.2, 0.2], learn_alpha=False)
    assert _duals_cell([(None, fixed[1], {"learn_alpha": False, "learn_beta": False})]) == "—"
