"""``teac-np binds``: how often the trust region binds, on run directories written by hand."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from helpers_analysis import table_rows

from teac_np import cli
from teac_np.analysis.binds import binding_fraction, binds, spearman
from teac_np.training.progress import CSV_COLUMNS


def write_bind_run(run_dir, fraction, alpha, kl_max, ret, tau=0.005, learn_alpha=True,
                   env="Hopper-v5", kl=lambda k: 0.0, beta=lambda k: 0.0):
    """25 evaluations 4k apart; updates start after the first (150, then 4,000 per row);
    ``fraction``, ``alpha``, ``kl_max``, ``kl`` (the last block's batch exact KL) and
    ``beta`` give row k's values."""
    run_dir.mkdir(parents=True)
    config = {"variant": "teac", "tau": tau, "seed": 0, "total_steps": 100_000,
              "env": env, "learn_alpha": learn_alpha, "learn_beta": True}
    (run_dir / "config.json").write_text(json.dumps({"config": config}))
    with open(run_dir / "progress.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for k in range(25):
            row = dict.fromkeys(CSV_COLUMNS, 0.0)
            updates = 0 if k == 0 else 150 + 4_000 * (k - 1)
            row.update(step=4_000 * (k + 1), wall_time=k + 1.0, eval_return_mean=ret,
                       alpha=alpha(k), beta=beta(k), kl_exact=kl(k), updates=updates,
                       kl_exact_max=kl_max(k) if k else "nan",
                       kl_over_tau=fraction(k) if k else "nan")
            writer.writerow(row)


def test_binding_fraction_weighs_each_row_by_its_updates():
    prog = {"step": np.array([4e3, 8e3, 12e3, 16e3]), "updates": np.array([0, 100, 400, 1000.]),
            "kl_over_tau": np.array([np.nan, 1.0, 0.5, 0.0])}
    assert binding_fraction(prog) == pytest.approx((100 + 150) / 1000)  # unweighted: 0.5
    assert binding_fraction(prog, after=8e3) == pytest.approx(150 / 900)
    assert np.isnan(binding_fraction({"step": prog["step"], "updates": prog["updates"]}))


def test_spearman_is_one_for_any_increasing_map_and_handles_ties():
    x = np.array([3.0, -1.0, 2.5, 10.0, 0.0])
    assert spearman(x, np.exp(x))[0] == pytest.approx(1.0)
    assert spearman(x, -x**3)[0] == pytest.approx(-1.0)
    # ranks of [1, 2, 2, 3] are [0, 1.5, 1.5, 3]; Pearson of those with [0, 1, 2, 3]
    want = np.corrcoef([0, 1.5, 1.5, 3], [0, 1, 2, 3])[0, 1]
    assert spearman([1, 2, 2, 3], [5, 6, 7, 8]) == (pytest.approx(want), 4)
    assert np.isnan(spearman([1, 2], [3, 4])[0])
    assert spearman([1, np.nan, 2, 3, 4], [1, 9, 2, 3, 4]) == (pytest.approx(1.0), 4)


def test_binds_table_reports_fractions_kl_alpha_return_and_correlations(tmp_path):
    # tau=0.001 exceeds on every update early and on none after 80k; tau=1 never does and
    # its α falls to 0; a SAC run (α not learned) is in the table but not the correlations
    early = lambda k: 1.0 if k < 20 else 0.0  # noqa: E731  rows 20..24 are steps 84k..100k
    for seed, ret in enumerate((900.0, 1000.0)):
        # the last block's KL is 0.001 k (row 0, before any update, logs 0.7: not counted)
        # and β ends at 0.2 and 0.4
        write_bind_run(tmp_path / "tau=0.001" / f"seed={seed}", early,
                       lambda k, s=seed: 1.0 + k * (4 + s) / 24,  # last: 5 and 6
                       lambda k: 0.5 if k == 3 else 0.01, ret, tau=0.001,
                       kl=lambda k: 0.001 * k if k else 0.7,
                       beta=lambda k, s=seed: 0.2 * (s + 1) * k / 24)
        write_bind_run(tmp_path / "tau=1.0" / f"seed={seed}", lambda k: 0.0,
                       lambda k: max(0.0, 1.0 - k / 10), lambda k: 0.02, ret + 1000, tau=1.0)
    write_bind_run(tmp_path / "tau=2.0" / "seed=0", lambda k: 0.0, lambda k: 0.0,
                   lambda k: 0.02, 5000.0, tau=2.0, learn_alpha=False)
    text = binds([tmp_path], by=["tau"])
    rows = {r["group"]: r for r in table_rows(text.split("\n\n")[0])}
    updates = np.diff([0] + [0 if k == 0 else 150 + 4_000 * (k - 1) for k in range(25)])
    early_share = updates[1:20].sum() / updates.sum()
    small = rows["tau=0.001"]
    assert small["updates with exact KL > τ"] == f"{100 * early_share:.1f}% " \
        f"({100 * early_share:.1f}%–{100 * early_share:.1f}%)"
    assert small["the same, after 80k"] == "0.0% (0.0%–0.0%)"
    assert small["largest batch exact KL"] == "0.5 (0.5–0.5)"
    assert small["α at the last evaluation"] == "5.5 (5–6)"
    assert small["batch exact KL, mean over evaluations"] == "0.0125 (0.0125–0.0125)"  # k 1..24
    assert small["β at the last evaluation"] == "0.3 (0.2–0.4)"
    assert small["evaluations 80k–100k, mean over seeds"] == "950 (900–1000)"
    assert rows["tau=1.0"]["updates with exact KL > τ"] == "0.0% (0.0%–0.0%)"
    assert rows["tau=1.0"]["α at the last evaluation"] == "0 (0–0)"
    assert rows["tau=2.0"]["seeds"] == "1"
    # the 4 runs that learn α: return ranks [0, 1, 2, 3]; exceeding ranks [2.5, 2.5, 0.5,
    # 0.5]: r = -4/√20 = -0.894; α = [5, 6, 0, 0] ranks [2, 3, 0.5, 0.5]: r = -3.5/√22.5
    assert "with the fraction of updates with exact KL > τ, over the 4 runs that learn α " \
        "(pooled across groups): -0.89" in text
    assert "with α at the last evaluation, over the 4 runs that learn α (pooled across " \
        "groups): -0.74" in text


def test_over_several_environments_the_correlations_are_per_environment(tmp_path):
    """Returns on two tasks are on other scales: pooled, a task with high returns and a
    slack bound would make any correlation. Within each task here the return rises with the
    exceeding fraction (+1), while pooled it would fall.

    Bug caught: pooling the runs of all environments into one correlation.
    """
    for env, base, share in (("Hopper-v5", 1000.0, 0.8), ("HalfCheetah-v5", 6000.0, 0.1)):
        for seed in range(3):
            write_bind_run(tmp_path / f"env={env}" / f"seed={seed}",
                           lambda k, f=share + 0.05 * seed: f, lambda k, s=seed: 1.0 + s,
                           lambda k: 0.02, base + 100 * seed, env=env)
    text = binds([tmp_path], by=["env"])
    for env in ("Hopper-v5", "HalfCheetah-v5"):
        assert ("with the fraction of updates with exact KL > τ, over the 3 runs on "
                f"{env} that learn α (pooled across groups): +1.00") in text
    assert "over the 6 runs" not in text


def test_binds_cli_prints_the_table_draws_the_figure_and_refuses_bad_input(tmp_path, capsys):
    write_bind_run(tmp_path / "runs" / "tau=0.1" / "seed=0", lambda k: 0.25, lambda k: 1.0,
                   lambda k: 0.3, 500.0)
    fig = tmp_path / "binds.png"
    assert cli.main(["binds", str(tmp_path / "runs"), "--plot", str(fig)]) == 0
    assert "| tau=0.1 | 1 | 25.0% (25.0%–25.0%)" in capsys.readouterr().out
    assert fig.stat().st_size > 10_000
    (tmp_path / "empty").mkdir()
    for argv, named in ((["binds", str(tmp_path / "empty")], "holds no run"),
                        (["binds", str(tmp_path / "runs"), "--plot",
                          str(tmp_path / "missing" / "f.png")], "not a writable directory"),
                        (["binds", str(tmp_path / "runs"), "--by", "nope"], "--by nope")):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err
