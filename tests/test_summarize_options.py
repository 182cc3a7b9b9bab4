"""``teac-np summarize --window/--marks`` on long runs, and a peer's runs (SB3's, made by
``python -m teac_np.bench.peer_train``) grouped beside ours, on run directories written by
hand."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from helpers_analysis import table_rows
from test_summarize import sweep_tree, write_run

from teac_np import cli
from teac_np.analysis.runs import find_runs, group_runs, run_labels
from teac_np.analysis.summarize import step_text, summarize

STEPS = np.arange(1, 101) * 10_000  # 10k ... 1M, PPO's evaluations


def long_runs(root, offset=0.0, seeds=(0, 1)):
    """Our PPO's 1M-step runs as a sweep names them: the return is step / 500 + 10·seed."""
    for seed in seeds:
        write_run(root / "variant=ppo" / f"seed={seed}", (STEPS / 500 + offset + 10 * seed)
                  .tolist(), variant="ppo", total=1_000_000, every=10_000)


def peer_runs(root, offset=0.0, seeds=(0, 1)):
    """SB3's PPO runs under peer=sb3-ppo/seed=K, with the config peer_train writes."""
    for seed in seeds:
        run = root / "peer=sb3-ppo" / f"seed={seed}"
        write_run(run, (STEPS / 500 + offset + 10 * seed).tolist(), total=1_000_000,
                  every=10_000)
        config = {"peer": "sb3", "algo": "ppo", "env": "Hopper-v5", "total_steps": 1_000_000,
                  "seed": seed, "eval_every": 10_000, "n_steps": 2048}
        (run / "config.json").write_text(json.dumps({"config": config}))


def test_window_and_marks_score_the_steps_given_and_name_them_in_the_headers(tmp_path):
    """Bug caught: the window not reaching the score (80k–100k kept), a header that still
    says 80k–100k, or a mark's column not at its last evaluation at or before it."""
    long_runs(tmp_path / "ours")
    table = summarize([tmp_path / "ours"], window=["900_000", "1e6"], marks=["105000", 1e6])
    (row,) = table_rows(table)  # 105k: the evaluation at 100k, the last at or before it
    # evaluations 900k, 910k, …, 1M: mean step 950k → 1900, +10·seed
    assert row["evaluations 900k–1M, mean over seeds"] == "1905 (1900–1910)"
    assert row["IQM [95% CI]"] == "1905 [1900, 1910]"
    assert row["return at 100,000"] == "205 (200–210)"
    assert row["return at 1,000,000"] == "2005 (2000–2010)"
    assert list(row)[2:4] == ["return at 100,000", "return at 1,000,000"]
    (default,) = table_rows(summarize([tmp_path / "ours"]))  # 80k–100k: mean step 90k → 180
    assert default["evaluations 80k–100k, mean over seeds"] == "185 (180–190)"
    assert list(default)[2:4] == ["return at 50,000", "return at 100,000"]


def test_versus_over_a_window_compares_ours_with_a_peers_runs_in_one_command(tmp_path, capsys):
    """Our PPO (variant=ppo) against SB3's (peer=sb3-ppo in the path, peer and algo in its
    config): both ways of grouping give each its own row. Bug caught: SB3's runs grouped as
    "unknown", or refused by --by variant for lacking the field."""
    long_runs(tmp_path / "ours", offset=100.0)
    peer_runs(tmp_path / "sb3")
    args = ["summarize", str(tmp_path / "ours"), str(tmp_path / "sb3"), "--by", "variant",
            "--versus", "variant=sb3-ppo", "--window", "900000", "1000000", "--marks",
            "100000", "1000000"]
    assert cli.main(args) == 0
    rows = {r["group"]: r for r in table_rows(capsys.readouterr().out)}
    assert list(rows) == ["variant=ppo", "variant=sb3-ppo"]
    column = "900k–1M minus variant=sb3-ppo (95% Welch t interval); P(better) [95% CI]"
    assert rows["variant=sb3-ppo"][column] == "reference"
    assert rows["variant=ppo"][column].startswith("+100 (")  # 1905 + 100 against 1905
    assert rows["variant=ppo"][column].endswith("2 vs 2 seeds); P(better) 1.00 [1.00, 1.00]")
    assert rows["variant=sb3-ppo"]["return at 100,000"] == "205 (200–210)"
    by_path = group_runs(find_runs([tmp_path / "ours", tmp_path / "sb3"]))  # no --by
    assert list(by_path) == ["variant=ppo", "peer=sb3-ppo"]
    shutil.copytree(tmp_path / "sb3" / "peer=sb3-ppo" / "seed=0", tmp_path / "alone" / "run0")
    by_config = group_runs(find_runs([tmp_path / "alone"]))
    assert list(by_config) == ["sb3-ppo"]  # a run given alone: its label from its config


def test_run_labels_name_a_peers_runs_by_peer_and_algorithm():
    peers = [{"peer": "sb3", "algo": "ppo", "seed": k} for k in range(2)]
    assert run_labels([*peers, {"variant": "sac", "seed": 0}]) == ["sb3-ppo", "sb3-ppo", "sac"]
    assert run_labels([{"peer": "sb3", "algo": "sac"}, {}]) == ["sb3-sac", "unknown"]


@pytest.mark.parametrize("flags, words", [
    (["--window", "100000", "80000"], "--window 100000 80000: START must be below END"),
    (["--window", "90000", "90000"], "--window 90000 90000: START must be below END"),
    (["--window", "-4000", "100000"], "--window -4000 100000: -4000 is negative"),
    (["--window", "80k", "100000"], "--window 80k 100000: '80k' is not a whole number"),
    (["--window", "8.5e4", "nan"], "'nan' is not a whole number"),
    (["--window", "100000", "200000"], "--window 100000 200000: outside the runs, whose "
                                       "evaluations span 4,000–100,000 steps"),
    (["--window", "81000", "83000"], "--window 81000 83000: outside the runs"),
    (["--marks", "2000"], "--marks 2000: outside the runs, whose evaluations span 4,000–"),
    (["--marks", "50000", "200000"], "--marks 200000: outside the runs"),
    (["--marks", "-1"], "--marks -1: -1 is negative"),
    (["--marks", "1e400"], "--marks 1e400: '1e400' is not a whole number"),
    (["--marks", "97000", "99000"], "two marks fall on one evaluation (the last at or before "
                                    "each: 96,000, 96,000)"),
])
def test_a_bad_window_or_mark_is_one_line_naming_the_flag(tmp_path, capsys, flags, words):
    sweep_tree(tmp_path)  # evaluations every 4k, to 100k
    assert cli.main(["summarize", str(tmp_path), *flags]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1, captured.err
    assert words in captured.err and "Traceback" not in captured.err, captured.err


def test_explicit_default_window_and_marks_print_the_default_table(tmp_path):
    """Given as flags, 80k–100k and 50k, 100k are the defaults' table, headers and all."""
    sweep_tree(tmp_path)
    default = summarize([tmp_path], ["tau"], "tau=0.005")
    given = summarize([tmp_path], ["tau"], "tau=0.005", window=[80_000, 100_000],
                      marks=[50_000, 100_000])
    assert given == default
    assert "| evaluations 80k–100k, mean over seeds |" in default
    assert default.splitlines()[0].endswith(
        "| 80k–100k minus tau=0.005 (95% Welch t interval); P(better) [95% CI] |")


def test_step_text_writes_headers_steps():
    assert [step_text(s) for s in (80_000, 100_000, 1_000_000, 1_500_000, 12_345, 0)] == \
        ["80k", "100k", "1M", "1500k", "12,345", "0"]


def test_a_window_of_one_step_is_argparses_error_on_one_line(tmp_path, capsys):
    sweep_tree(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["summarize", str(tmp_path), "--window", "90000"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.count("\n") == 1, err
    assert "argument --window: expected 2 arguments" in err


def test_a_field_of_another_algorithm_is_left_out_of_a_ppo_runs_label(tmp_path):
    """PPO's runs beside SAC's in one table by ``--by variant log_std_min`` (PPO has no
    log-std clamp): PPO's row is ``variant=ppo``, SAC's keeps its clamp. Bug caught: PPO's
    runs refused for lacking the field, or labelled ``log_std_min=None``; or a misspelt
    field, of no algorithm, let through instead of named."""
    long_runs(tmp_path / "ppo", seeds=(0,))
    sac = tmp_path / "sac" / "seed=0"
    write_run(sac, [100.0] * 25, variant="sac")
    config = json.loads((sac / "config.json").read_text())
    config["config"]["log_std_min"] = -20.0
    (sac / "config.json").write_text(json.dumps(config))
    runs = find_runs([tmp_path / "ppo", tmp_path / "sac"])
    assert sorted(group_runs(runs, by=["variant", "log_std_min"])) == [
        "variant=ppo", "variant=sac, log_std_min=-20.0"]
    with pytest.raises(ValueError, match="--by log_std_mn: run .* has no swept value or "
                                         "config field 'log_std_mn'"):
        group_runs(runs, by=["variant", "log_std_mn"])


def test_a_group_on_another_evaluation_grid_names_its_own_step_in_the_mark_column(tmp_path):
    """SAC evaluated every 4,000 steps beside PPO every 10,000, in one table: the 50k
    column holds PPO's evaluation at 50,000 and SAC's at 48,000, and the header names the
    step most groups share, so the other group's cell names its own. Bug caught: SAC's cell
    empty ("—") because it has no evaluation at 50,000, another evaluation taken, or a step
    left unnamed."""
    long_runs(tmp_path / "ppo", seeds=(0,))
    runs = [(tmp_path / "ppo" / "variant=ppo" / "seed=0", 10_000)]
    for variant in ("sac", "teac"):
        run = tmp_path / variant / "seed=0"
        write_run(run, (np.arange(1, 26) * 4_000 / 100).tolist(), variant=variant)
        runs.append((run, 4_000))
    for run, every in runs:
        config = json.loads((run / "config.json").read_text())
        config["config"]["eval_every"] = every
        (run / "config.json").write_text(json.dumps(config))
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], by=["variant"]))}
    assert rows["variant=ppo"]["return at 48,000"] == "100 (100–100) at 50,000"  # 50k / 500
    assert rows["variant=sac"]["return at 48,000"] == "480 (480–480)"
    assert rows["variant=teac"]["return at 100,000"] == "1000 (1000–1000)"
    one_each = summarize([tmp_path / "ppo", tmp_path / "sac"], by=["variant"])
    rows = {r["group"]: r for r in table_rows(one_each)}  # one group each: the later step
    assert rows["variant=ppo"]["return at 50,000"] == "100 (100–100)"
    assert rows["variant=sac"]["return at 50,000"] == "480 (480–480) at 48,000"


def test_name_labels_a_group_by_its_configurations_stable_name(tmp_path):
    """``--name GROUP NAME`` relabels a group in the table, and ``--versus`` takes the name;
    a group that is not there, a group named twice, a name already another group's label
    or one name for two groups is one line naming the flag. Bug caught: a name dropped (the
    table reads ``variant=sac, log_std_min=-20.0``), two groups merged under one name, or a
    misspelt group let through so that the table silently keeps the field-based label."""
    for variant, offset in (("sac", 0.0), ("teac", 50.0)):
        for seed in (0, 1):
            run = tmp_path / variant / f"seed={seed}"
            write_run(run, [100.0 + offset + seed] * 25, variant=variant)
            config = json.loads((run / "config.json").read_text())
            config["config"]["log_std_min"] = -20.0
            (run / "config.json").write_text(json.dumps(config))
    runs = find_runs([tmp_path])
    by = ["variant", "log_std_min"]
    names = {"variant=sac, log_std_min=-20.0": "sac-eq48",
             "variant=teac, log_std_min=-20.0": "teac-dual-adam"}
    groups = group_runs(runs, by=by, names=names)
    assert list(groups) == ["sac-eq48", "teac-dual-adam"]
    assert [len(members) for members in groups.values()] == [2, 2]
    rows = {r["group"]: r for r in table_rows(summarize([tmp_path], by, "sac-eq48",
                                                        names=names))}
    assert set(rows) == {"sac-eq48", "teac-dual-adam"}
    assert rows["teac-dual-adam"][next(k for k in rows["teac-dual-adam"]
                                       if k.startswith("80k–100k minus sac-eq48"))
                                  ].startswith("+50")
    # only the groups named are relabelled
    one = group_runs(runs, by=by, names={"variant=teac, log_std_min=-20.0": "teac-dual-adam"})
    assert list(one) == ["variant=sac, log_std_min=-20.0", "teac-dual-adam"]
    with pytest.raises(ValueError, match=r"--name 'variant=tea': no such group; the groups "
                                         r"are variant=sac, log_std_min=-20.0; variant=teac"):
        group_runs(runs, by=by, names={"variant=tea": "x"})
    with pytest.raises(ValueError, match="'sac-eq48': given to two groups"):
        group_runs(runs, by=by, names=dict.fromkeys(names, "sac-eq48"))
    with pytest.raises(ValueError, match="is another group's label"):
        group_runs(runs, by=by, names={"variant=teac, log_std_min=-20.0":
                                       "variant=sac, log_std_min=-20.0"})


def test_name_flag_errors_are_one_line(tmp_path, capsys):
    """The command line's ``--name``: a group named twice, and a group that is not there,
    each exit 2 with one line naming ``--name`` (no traceback)."""
    write_run(tmp_path / "sac" / "seed=0", [100.0] * 25, variant="sac")
    for argv in (["summarize", str(tmp_path), "--by", "variant", "--name", "variant=sac", "a",
                  "--name", "variant=sac", "b"],
                 ["binds", str(tmp_path), "--by", "variant", "--name", "variant=sax", "a"],
                 ["plot", str(tmp_path), "--by", "variant", "--name", "variant=sax", "a",
                  "--out", str(tmp_path / "f.png")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--name 'variant=sa" in err, err


def test_a_by_field_named_twice_is_one_line(tmp_path, capsys):
    """``--by seed seed`` would label groups ``seed=0, seed=0``: summarize, binds and plot
    refuse it, exit 2, in one line naming the field."""
    write_run(tmp_path / "sac" / "seed=0", [100.0] * 25, variant="sac")
    for argv in (["summarize", str(tmp_path), "--by", "variant", "seed", "variant"],
                 ["binds", str(tmp_path), "--by", "seed", "seed"],
                 ["plot", str(tmp_path), "--by", "seed", "seed", "--out",
                  str(tmp_path / "f.png")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "the field is named twice" in err, err
