"""Every input error, in every command, ends in one line naming the file, key or flag.

Issue 10, defects 5 and 6: through the real command line, no traceback, a non-zero exit.
"""

from __future__ import annotations

import importlib
import json
import os
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import test_run_integrity
from helpers_zip import deflate_bomb, npy_header, stored, write_zip
from test_checkpoint import Payload
from test_hostile_files import TINY_PENDULUM, _npy, assert_one_line_error, run_cli

from teac_np import cli
from teac_np.training import checkpoint
from teac_np.training import loop as training

pendulum, run = test_run_integrity.pendulum, test_run_integrity.run  # the same fixtures


def test_train_out_not_a_directory_or_not_creatable(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli("train", "--out", blocker / "run", *TINY_PENDULUM)
    assert_one_line_error(code, err, str(blocker / "run"), "a file is in the way")
    code, _, err = run_cli("train", "--out", "/proc/teac-np-run", *TINY_PENDULUM)
    assert_one_line_error(code, err, "/proc/teac-np-run")


def test_updates_per_step_below_one_per_block_is_refused():
    code, _, err = run_cli("train", "--out", "unused", *TINY_PENDULUM, "--updates-per-step",
                           "0.001")
    assert_one_line_error(code, err, "updates_per_step", "update_every")


@pytest.mark.parametrize("field, value, words", [
    ("updates_per_step", 1e300, "updates_per_step must be at most 1,000, got 1e+300"),
    ("max_episode_steps", 2**70, "max_episode_steps must be at most 1,000,000,000,000"),
    ("update_after", 10**13, "update_after must be at most 1,000,000,000,000"),
    ("start_steps", 10**13, "start_steps must be at most 1,000,000,000,000"),
])
def test_a_count_no_run_reaches_is_refused_on_the_command_line_and_in_a_file(
        run, capsys, field, value, words):
    """--updates-per-step 1e300 made a block of 10^300 updates (train hung), and a
    checkpoint recording max_episode_steps = 2^70 made eval of Pendulum-v1 (no terminal
    state) run one endless episode: each is now held to a bound, like total_steps."""
    from teac_np.training.config import make_config
    from teac_np.training.evaluate import load_agent

    with pytest.raises(ValueError, match=re.escape(words)):
        make_config("teac", **{field: value})
    path = run / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    meta["config"][field] = value
    checkpoint.save(path, arrays, meta)
    with pytest.raises(checkpoint.CheckpointError, match=re.escape(f"invalid config: {words}")):
        load_agent(path)
    assert cli.main(["eval", str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err


def test_bench_steps_zero_is_refused():
    code, _, err = run_cli("bench", "--steps", "0", "--no-peers")
    assert code == 2 and "--steps: must be in 1..1,000,000,000,000, got 0" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("key, value", [("rng.batch_rng", "not json"),
                                        ("rng.agent", '{"bit_generator": "PCG64"}'),
                                        ("rng.eval_env", "[1, 2]")])
def test_malformed_generator_state_is_named(run, key, value):
    path = run / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    arrays[key] = np.array(value)
    checkpoint.save(path, arrays, meta)
    code, _, err = run_cli("train", "--resume", run)
    assert_one_line_error(code, err, key, str(path))


@pytest.mark.parametrize("content, words", [
    ("", ["progress.csv has no rows"]),
    ("step,wall_time\n", ["progress.csv has no rows"]),
    ("a,b\n1,2\n", ["progress.csv lacks the column(s) step, eval_return_mean"]),
    (None, ["progress.csv line 2: 2 fields, but the header names"]),
])
def test_plot_refuses_truncated_or_columnless_progress(run, tmp_path, content, words):
    path = run / "progress.csv"
    header = path.read_text().splitlines()[0]
    path.write_text(header + "\n200,0.5\n" if content is None else content)
    code, _, err = run_cli("plot", run, "--out", tmp_path / "fig.png")
    assert_one_line_error(code, err, *words)


@pytest.mark.parametrize("argv", [["eval", "CK", "--seed", "-1"], ["eval", "CK", "--seed",
                                   str(2**64)], ["bench", "--seed", "-1"]])
def test_a_seed_out_of_range_is_one_line_naming_the_flag(run, capsys, argv):
    """eval --seed -1 was gymnasium's traceback, bench --seed -1 numpy's message without
    the flag; both take the seeds the configs take, 0 .. 2^32 - 1."""
    argv = [str(run / "checkpoint.npz") if a == "CK" else a for a in argv]
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1, err
    assert f"argument --seed: must be in 0..4,294,967,295, got {argv[-1]}" in err


def test_evaluate_checkpoint_refuses_a_negative_seed_before_reading_the_file(tmp_path):
    from teac_np.training.evaluate import evaluate_checkpoint

    with pytest.raises(ValueError, match="--seed must be in 0..4,294,967,295, got -1"):
        evaluate_checkpoint(tmp_path / "none.npz", 1, -1)


def _field(header, row, column, value):
    """``row`` (a progress.csv line under ``header``) with ``column``'s field ``value``."""
    fields = row.split(",")
    fields[header.split(",").index(column)] = value
    return ",".join(fields)


PROGRESS_CASES = {  # name: (the lines after the header, given the header; the words)
    "huge field": (lambda h, r: [r, "1" * 200_000 + r[3:]], "line 3: field larger than"),
    "extra field": (lambda h, r: [r, r + ",9"], "line 3: 21 fields, but the header names 20"),
    "nan step": (lambda h, r: [_field(h, r, "step", "nan")], "column step is 'nan'"),
    "inf step": (lambda h, r: [_field(h, r, "step", "inf")], "column step is 'inf'"),
    "negative step": (lambda h, r: [_field(h, r, "step", "-5")],
                      "line 2: column step is '-5', not a whole number >= 0"),
    "repeated step": (lambda h, r: [r, r], "line 3: column step is '200', not above '200'"),
    "negative alpha": (lambda h, r: [_field(h, r, "alpha", "-5")],
                       "line 2: column alpha is '-5', not a number >= 0"),
    "updates falling": (lambda h, r: [_field(h, r, "updates", "100"),
                                      _field(h, _field(h, r, "step", "300"), "updates", "99")],
                        "line 3: column updates is '99', below '100' on line 2"),
    "huge return": (lambda h, r: [_field(h, r, "eval_return_mean", "1e308")],
                    "column eval_return_mean is '1e308', not a number within ±1e+100"),
    "nan return": (lambda h, r: [_field(h, r, "eval_return_mean", "nan")],
                   "column eval_return_mean is 'nan'"),
}


@pytest.mark.parametrize("command", ["plot", "summarize", "binds"])
@pytest.mark.parametrize("case", list(PROGRESS_CASES))
def test_analysis_refuses_a_garbled_progress_csv_in_one_line(run, tmp_path, capsys, command,
                                                             case):
    """A field over csv's limit, a row longer than the header, a NaN, inf, negative or
    repeated step, a return no run reaches: one line naming the file and the line, where a
    traceback (csv.Error, KeyError, OverflowError) or a table of garbage came before."""
    path = run / "progress.csv"
    header, first = path.read_text().splitlines()[:2]
    lines, words = PROGRESS_CASES[case]
    path.write_text("\n".join([header, *lines(header, first)]) + "\n")
    argv = [command, str(run)] + (["--out", str(tmp_path / "fig.png")] if command == "plot"
                                  else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path} " in err and words in err, err


def test_analysis_refuses_progress_that_is_not_utf8_or_names_a_column_twice(run, capsys):
    path = run / "progress.csv"
    header, first = path.read_text().splitlines()[:2]
    for data, words in [(f"{header}\n{first}\n".encode() + b"\xff,\x80\n", "not UTF-8 text"),
                        (f"{header},step\n{first},7\n".encode(), "names 'step' more than once")]:
        path.write_bytes(data)
        assert cli.main(["summarize", str(run)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and words in err, err


RANGE_CASES = [  # (column, its values on the lines of steps 100, 200, ...; the words)
    ("step", ["2.5"], "column step is '2.5', not a whole number >= 0"),
    ("wall_time", ["-1"], "column wall_time is '-1', not a number >= 0"),
    ("wall_time", ["nan"], "column wall_time is 'nan', not a number within"),
    ("wall_time", ["10", "9.5"], "line 3: column wall_time is '9.5', below '10' on line 2"),
    ("eval_return_std", ["-0.5"], "column eval_return_std is '-0.5', not a number >= 0"),
    ("eval_return_std", ["nan"], "column eval_return_std is 'nan', not a number within"),
    ("updates", ["2.5"], "column updates is '2.5', not a whole number >= 0"),
    ("updates", ["-1"], "column updates is '-1', not a whole number >= 0"),
    ("updates", ["nan"], "column updates is 'nan', not a number within"),
    ("updates", ["50", "49"], "line 3: column updates is '49', below '50' on line 2"),
    ("critic_loss", ["-1"], "column critic_loss is '-1', not a number >= 0"),
    ("critic_loss_max", ["-1"], "column critic_loss_max is '-1', not a number >= 0"),
    ("alpha", ["-5"], "column alpha is '-5', not a number >= 0"),
    ("beta", ["-1e-9"], "column beta is '-1e-9', not a number >= 0"),
    ("kl_over_tau", ["1.5"], "column kl_over_tau is '1.5', not a number in [0, 1]"),
    ("kl_over_tau", ["-0.1"], "column kl_over_tau is '-0.1', not a number in [0, 1]"),
    ("kl_exact_max", ["-0.01"], "column kl_exact_max is '-0.01', not a number >= 0"),
    ("value_loss", ["-2"], "column value_loss is '-2', not a number >= 0"),
    ("clip_fraction", ["7"], "column clip_fraction is '7', not a number in [0, 1]"),
    ("approx_kl", ["-0.1"], "column approx_kl is '-0.1', not a number >= 0"),
    ("explained_variance", ["5"], "column explained_variance is '5', not a number <= 1"),
    ("log_std_mean", ["25"], "column log_std_mean is '25', not a number in [-20, 20]"),
    ("log_std_mean", ["-21"], "column log_std_mean is '-21', not a number in [-20, 20]"),
    ("lr", ["-3e-4"], "column lr is '-3e-4', not a number >= 0"),
    ("grad_norm", ["-1"], "column grad_norm is '-1', not a number >= 0"),
]


def _progress(directory, column, values):
    """A run directory whose progress.csv has a row per value of ``column``, at steps 100,
    200, ... (or at the values, for ``step``); returns the file's path."""
    directory.mkdir()
    if column == "step":
        lines = ["step,eval_return_mean", *(f"{v},1.0" for v in values)]
    else:
        lines = [f"step,eval_return_mean,{column}",
                 *(f"{100 * (j + 1)},1.0,{v}" for j, v in enumerate(values))]
    path = directory / "progress.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("column, values, words", RANGE_CASES,
                         ids=[f"{c}={'>'.join(v)}" for c, v, _ in RANGE_CASES])
def test_read_progress_refuses_a_value_outside_its_columns_range(tmp_path, column, values,
                                                                 words):
    """A negative α, a clip fraction of 7, a count of 2.5, a wall time that runs back: each
    is a value no run writes (progress_csv.COLUMN_RANGES), refused in one line naming the
    file, the line, the column, the value and the range."""
    from teac_np.analysis.runs import read_progress

    path = _progress(tmp_path / "run", column, values)
    with pytest.raises(ValueError) as refused:
        read_progress(path.parent)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"{path} line ") and words in message, \
        message


@pytest.mark.parametrize("column, values", [
    ("alpha", ["0", "nan", "3e8"]), ("beta", ["0", "nan"]), ("critic_loss", ["0", "nan"]),
    ("kl_over_tau", ["0", "1", "nan"]), ("clip_fraction", ["0", "1"]),
    ("explained_variance", ["1", "-1e6", "nan"]), ("log_std_mean", ["-20", "20"]),
    ("updates", ["0", "0", "7"]), ("wall_time", ["0", "0", "2.5"]), ("lr", ["0", "3e-4"]),
    ("kl_exact", ["-1.7e-16", "0.01"]), ("epoch_kl", ["-1e-17"]), ("kl_estimate", ["-0.06"]),
    ("actor_loss", ["-12436.4"]), ("eta", ["-6"]), ("a_column_of_no_writer", ["-1e100"]),
])
def test_read_progress_takes_the_values_at_the_edges_of_each_range(tmp_path, column, values):
    """What the writers can write reads: a range's own bounds, NaN before the first update,
    an updates count or wall time equal from row to row, a closed-form KL rounded below 0,
    and any number in a column without a range."""
    from teac_np.analysis.runs import read_progress

    path = _progress(tmp_path / "run", column, values)
    assert read_progress(path.parent)[column].shape == (len(values),)


def test_every_ranged_column_is_one_a_run_writes():
    """COLUMN_RANGES names columns of TEAC's, PPO's and a peer's progress.csv (a misspelt
    name would leave its column unchecked)."""
    from teac_np.analysis.progress_csv import COLUMN_RANGES
    from teac_np.ppo.progress import PPO_COLUMNS
    from teac_np.training.progress import CSV_COLUMNS

    assert set(COLUMN_RANGES) <= set(CSV_COLUMNS) | set(PPO_COLUMNS)


def test_every_committed_progress_csv_reads():
    """The ranges refuse nothing a run of this project wrote (results/, 410 runs of TEAC,
    SAC, PPO and SB3's SAC and PPO)."""
    from teac_np.analysis.runs import read_progress

    results = Path(__file__).resolve().parents[1] / "results"
    paths = sorted(results.rglob("progress.csv"))
    assert paths
    for path in paths:
        read_progress(path.parent)


@pytest.mark.parametrize("column, value", [("alpha", "-5"), ("clip_fraction", "7"),
                                           ("updates", "2.5")])
def test_summarize_refuses_a_value_outside_its_range_in_one_line(tmp_path, column, value):
    path = _progress(tmp_path / "run", column, [value])
    code, _, err = run_cli("summarize", path.parent)
    assert_one_line_error(code, err, str(path), f"line 2: column {column} is '{value}', not a")


def test_summarize_of_progress_without_wall_time_leaves_the_speed_blank(run, capsys):
    (run / "progress.csv").write_text("step,eval_return_mean\n200,5.0\n")
    assert cli.main(["summarize", str(run)]) == 0
    assert "| 5 (5–5) |" in capsys.readouterr().out


def test_plot_refuses_malformed_config_and_unwritable_out(run, tmp_path):
    code, _, err = run_cli("plot", run, "--out", tmp_path / "nodir" / "fig.png")
    assert_one_line_error(code, err, "nodir")
    (run / "config.json").write_text("{")
    code, _, err = run_cli("plot", run, "--out", tmp_path / "fig.png")
    assert_one_line_error(code, err, "config.json", "not readable JSON")


@pytest.mark.parametrize("argv, words", [
    (["plot", "RUN", "--out", "OUT/fig.txt"], "--out OUT/fig.txt: unknown figure format '.txt'"),
    (["plot", "RUN", "--out", "OUT/fig"], "--out OUT/fig: unknown figure format '(none)'"),
    (["plot", "RUN", "--out", "OUT/f.png", "--diagnostics-out", "OUT/d.txt"],
     "--diagnostics-out OUT/d.txt: unknown figure format"),
    (["binds", "RUN", "--plot", "OUT/fig.txt"], "--plot OUT/fig.txt: unknown figure format"),
    (["binds", "RUN", "--plot", "OUT/nodir/fig.png"], "--plot: cannot write OUT/nodir/fig.png"),
])
def test_a_figure_path_matplotlib_cannot_write_names_its_flag(run, tmp_path, capsys, argv,
                                                              words):
    """matplotlib's "Format 'txt' is not supported", after the figure was drawn, named
    neither the flag nor the file; a path without a suffix was written as PATH.png."""
    def fill(text):
        return text.replace("RUN", str(run)).replace("OUT", str(tmp_path))
    assert cli.main([fill(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fill(words) in err, err
    assert not list(tmp_path.glob("fig*"))


@pytest.mark.parametrize("command, field, value, words", [
    ("plot", "env", None, "config.env = None is not a string"),
    ("summarize", "env", [1], "config.env = [1] is not a string"),
    ("summarize", "total_steps", "x", "config.total_steps = 'x' is not a whole number > 0"),
    ("summarize", "total_steps", None, "config.total_steps = None is not a whole number"),
    ("summarize", "eval_every", {}, "config.eval_every = {} is not a whole number > 0"),
    ("binds", "variant", -5, "config.variant = -5 is not a string"),
    ("plot", "tau", {}, "config.tau = {} is not a string, finite number, bool, null or a "
                        "list of those"),
])
def test_analysis_refuses_a_config_json_value_of_the_wrong_type_in_one_line(
        run, tmp_path, capsys, command, field, value, words):
    """Each was a traceback (TypeError, numpy's _UFuncNoLoopError) from deep in the tables
    or the figure; now one line naming the file and the field, before anything is drawn."""
    path = run / "config.json"
    data = json.loads(path.read_text())
    data["config"][field] = value
    path.write_text(json.dumps(data))
    argv = [command, str(run)] + (["--out", str(tmp_path / "f.png")] if command == "plot"
                                  else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: {words}" in err, err


def test_ctrl_c_during_start_up_is_one_line(monkeypatch, capsys, tmp_path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(training.Trainer, "__init__", interrupted)
    assert cli.main(["train", "--out", str(tmp_path / "r"), *TINY_PENDULUM]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err


def test_weights_not_fitting_the_recorded_env_are_named(run):
    """Pendulum-v1's 3-d agent relabelled as InvertedPendulum-v5 (4-d): no matmul error."""
    path = run / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    meta["env"] = meta["config"]["env"] = "InvertedPendulum-v5"
    checkpoint.save(path, arrays, meta)
    code, _, err = run_cli("eval", path, "--episodes", "1")
    assert_one_line_error(code, err, str(path), "(3, 1)", "(4, 1)")


@pytest.mark.parametrize("video, words", [("clip.avi", ["unknown format '.avi'"]),
                                          ("missing/clip.gif", ["missing", "not writable"]),
                                          (".", ["is a directory"])])
def test_eval_checks_the_video_before_running(run, tmp_path, video, words, monkeypatch):
    from teac_np.training import evaluate

    monkeypatch.setattr(evaluate, "load_agent", lambda *a: pytest.fail("episodes were run"))
    target = tmp_path / video if video != "." else tmp_path
    assert cli.main(["eval", str(run / "checkpoint.npz"), "--video", str(target)]) == 2


@pytest.mark.parametrize("video, words", [("clip.avi", ["unknown format '.avi'"]),
                                          ("missing/clip.gif", ["missing", "not writable"])])
def test_eval_video_errors_through_the_cli(run, tmp_path, video, words):
    code, out, err = run_cli("eval", run / "checkpoint.npz", "--video", tmp_path / video)
    assert_one_line_error(code, err, *words)
    assert "return over" not in out
    code, _, err = run_cli("eval", run / "checkpoint.npz", "--episodes", "0")
    assert code == 2 and "--episodes: must be in 1..100,000, got 0" in err


# Every command line's argument errors (OneLineParser, teac_np/cli_args.py): one line, no
# usage block. Each entry: (program name, the module or script holding main, argv); every
# argv is a bad command line: an unknown flag next to the required arguments, or required
# arguments left out.
TEAC_NP = "teac_np.cli"
BAD_COMMAND_LINES = [
    ("teac-np", TEAC_NP, ["--bogus", "gradcheck"]),
    ("teac-np", TEAC_NP, ["--bogus"]),
    ("teac-np", TEAC_NP, []),
    ("teac-np", TEAC_NP, ["train", "--out", "r", "--bogus"]),
    ("teac-np", TEAC_NP, ["train", "--algo", "ppo", "--out", "r", "--bogus"]),
    ("teac-np train", TEAC_NP, ["train", "--tau", "x"]),
    ("teac-np", TEAC_NP, ["eval", "ck.npz", "--bogus"]),
    ("teac-np eval", TEAC_NP, ["eval"]),
    ("teac-np", TEAC_NP, ["eval", "--bogus"]),
    ("teac-np", TEAC_NP, ["plot", "r", "--out", "f.png", "--bogus"]),
    ("teac-np plot", TEAC_NP, ["plot", "r"]),
    ("teac-np", TEAC_NP, ["bench", "--bogus"]),
    ("teac-np", TEAC_NP, ["sweep", "s.toml", "--out", "d", "--bogus"]),
    ("teac-np sweep", TEAC_NP, ["sweep"]),
    ("teac-np", TEAC_NP, ["summarize", "r", "--bogus"]),
    ("teac-np summarize", TEAC_NP, ["summarize"]),
    ("teac-np summarize", TEAC_NP, ["summarize", "r", "--window", "1"]),
    ("teac-np", TEAC_NP, ["binds", "r", "--bogus"]),
    ("teac-np binds", TEAC_NP, ["binds"]),
    ("teac-np", TEAC_NP, ["gradcheck", "--bogus"]),
    ("teac-np bench", "teac_np.bench.speed", ["--bogus"]),
    ("teac-np bench", "teac_np.bench.speed", ["--concurrent", "2"]),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train",
     ["--algo", "sac", "--out", "r", "--bogus"]),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train", []),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train", ["--bogus"]),
    ("python -m teac_np.bench.sb3_sac", "teac_np.bench.sb3_sac", ["--bogus"]),
    ("python -m teac_np.bench.peers", "teac_np.bench.peers", ["--peer", "sb3", "--bogus"]),
    ("python -m teac_np.bench.peers", "teac_np.bench.peers", []),
    ("python -m teac_np.bench.concurrent", "teac_np.bench.concurrent",
     ["--worker", "--bogus"]),
    ("python -m teac_np.bench.concurrent", "teac_np.bench.concurrent", []),
    ("python -m teac_np.bench.ppo_speed", "teac_np.bench.ppo_speed", ["--bogus"]),
    ("python -m teac_np.checks.report", "teac_np.checks.report", ["--bogus"]),
    ("python scripts/sync_notebooks.py", "scripts/sync_notebooks", ["--bogus"]),
    ("python scripts/simd_check.py", "scripts/simd_check", ["--bogus"]),
    ("python scripts/simd_check.py", "scripts/simd_check", ["two"]),
    ("python scripts/profile_update.py", "scripts/profile_update", ["--bogus"]),
    ("python scripts/task_versions.py", "scripts/task_versions", ["--bogus"]),
    ("python scripts/tianshou_anchor.py", "scripts/tianshou_anchor", ["clone", "--bogus"]),
    ("python scripts/tianshou_anchor.py", "scripts/tianshou_anchor", []),
    ("python scripts/refresh_tables.py", "scripts/refresh_tables", ["--bogus"]),
    ("python scripts/bench_peers_check.py", "scripts/bench_peers_check", ["--bogus"]),
    ("python scripts/reference_arrays.py", "scripts/reference_arrays",
     ["save", "r.npz", "--bogus"]),
    ("python scripts/reference_arrays.py", "scripts/reference_arrays", ["save"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["s", "d", "--bogus"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["s"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["--bogus"]),
    ("python scripts/trace_kl_spikes.py", "scripts/trace_kl_spikes", ["10", "--bogus"]),
    ("python scripts/trace_kl_spikes.py", "scripts/trace_kl_spikes", []),
    ("python scripts/trace_target_terms.py", "scripts/trace_target_terms",
     ["o.npz", "0", "10", "--bogus"]),
    ("python scripts/trace_target_terms.py", "scripts/trace_target_terms", ["o.npz", "0"]),
    ("python scripts/trace_target_terms.py export", "scripts/trace_target_terms",
     ["export", "t.npz", "p", "1", "2", "--bogus"]),
    ("python scripts/trace_target_terms.py export", "scripts/trace_target_terms",
     ["export", "t.npz"]),
]


def _main_of(where):
    """The ``main`` of a module (dotted name) or of ``scripts/NAME``."""
    if where.startswith("scripts/"):
        from helpers_scripts import load_script

        return load_script(where.removeprefix("scripts/")).main
    return importlib.import_module(where).main


@pytest.mark.parametrize("prog, where, argv", BAD_COMMAND_LINES,
                         ids=[f"{w}:{' '.join(a)}" for _, w, a in BAD_COMMAND_LINES])
def test_a_bad_command_line_is_one_line_naming_the_program(capsys, tmp_path, monkeypatch,
                                                            prog, where, argv):
    monkeypatch.chdir(tmp_path)  # nothing an entry point might write lands in the clone
    main = _main_of(where)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert_one_line_error(exit_info.value.code, err)
    assert err.startswith(f"{prog}: error: ") and "usage:" not in err, err
    if "--bogus" in argv:
        assert "--bogus" in err, err


@pytest.mark.parametrize("argv", [["--help"], ["sweep", "--help"], ["train", "--algo", "ppo",
                                                                   "--help"]])
def test_help_is_still_argparse_usage_and_exit_0(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    out = capsys.readouterr().out
    assert exit_info.value.code == 0 and out.startswith("usage: teac-np"), out


@pytest.mark.parametrize("argv, message", [
    (["--bogus"], "teac-np: error: unrecognized arguments: --bogus"),
    (["eval", "--bogus"], "teac-np: error: unrecognized arguments: --bogus"),
    (["train", "--bogus"], "teac-np: error: unrecognized arguments: --bogus"),
    ([], "teac-np: error: the following arguments are required: command"),
    (["bogus"], "teac-np: error: argument command: invalid choice: 'bogus' (choose from "),
    (["eval"], "teac-np eval: error: the following arguments are required: checkpoint"),
])
def test_an_unknown_flag_is_named_even_when_an_argument_is_missing(capsys, argv, message):
    """argparse alone reports the missing subcommand or positional first, so ``teac-np
    --bogus`` read "the following arguments are required: command"; with no unknown flag
    the missing argument is still what is named."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    err = capsys.readouterr().err
    assert_one_line_error(exit_info.value.code, err)
    assert err.startswith(message), err


def test_every_command_and_script_has_a_bad_command_line_above():
    """A subcommand of teac-np or a script added later must join BAD_COMMAND_LINES."""
    from pathlib import Path

    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    tried = {argv[0] for _, where, argv in BAD_COMMAND_LINES if where == TEAC_NP and argv}
    assert set(sub.choices) <= tried, sorted(set(sub.choices) - tried)
    scripts = {f"scripts/{p.stem}" for p in (Path(__file__).parents[1] / "scripts").glob("*.py")}
    assert scripts <= {where for _, where, _ in BAD_COMMAND_LINES}


# Every integer flag or positional of every command, with its range (cli_args.int_in): one
# entry (the module or script holding main, argv before the value, argv after it, the
# argument as its error names it, lowest, highest).
SEEDS, STEPS = (0, 2**32 - 1), (1, 10**12)
PEER_TRAIN = ("teac_np.bench.peer_train", ["--algo", "sac", "--out", "r"])
INT_ARGUMENTS = [
    (TEAC_NP, ["train", "--out", "r", "--hidden"], [], "--hidden", 1, 8192),
    (TEAC_NP, ["eval", "ck.npz", "--episodes"], [], "--episodes", 1, 100_000),
    (TEAC_NP, ["eval", "ck.npz", "--seed"], [], "--seed", *SEEDS),
    (TEAC_NP, ["bench", "--steps"], [], "--steps", *STEPS),
    (TEAC_NP, ["bench", "--seed"], [], "--seed", *SEEDS),
    (TEAC_NP, ["bench", "--ppo-rollouts"], [], "--ppo-rollouts", 1, 10**12 // 2048 - 1),
    (TEAC_NP, ["bench", "--concurrent"], [], "--concurrent", 1, os.cpu_count() or 1),
    (TEAC_NP, ["sweep", "s.toml", "--out", "d", "--workers"], [], "--workers", 1, 10_000),
    ("teac_np.bench.speed", ["--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.speed", ["--concurrent"], [], "--concurrent", 1, os.cpu_count() or 1),
    ("teac_np.bench.peers", ["--peer", "sb3", "--threads"], [], "--threads", 1, 2),
    ("teac_np.bench.peers", ["--peer", "sb3", "--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.peers", ["--peer", "sb3", "--learning-starts"], [], "--learning-starts",
     0, 10**12),
    ("teac_np.bench.peers", ["--peer", "sb3", "--warmup"], [], "--warmup", 0, 10**12),
    ("teac_np.bench.peers", ["--peer", "sb3", "--seed"], [], "--seed", *SEEDS),
    ("teac_np.bench.concurrent", ["--worker", "--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.concurrent", ["--worker", "--seed"], [], "--seed", *SEEDS),
    ("teac_np.bench.ppo_speed", [], [], "rollouts", 1, 10**12 // 2048 - 1),
    ("teac_np.bench.ppo_speed", ["2"], [], "seed", *SEEDS),
    ("teac_np.bench.sb3_sac", ["--updates"], [], "--updates", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--seed"], [], "--seed", *SEEDS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--steps"], [], "--steps", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--eval-every"], [], "--eval-every", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--eval-episodes"], [], "--eval-episodes", 1, 100_000),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--threads"], [], "--threads", 1, 256),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--learning-starts"], [], "--learning-starts", 0, 10**12),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--net-arch", "16"], [], "--net-arch", 1, 8192),
    ("scripts/simd_check", ["0"], [], "SEED", *SEEDS),
    ("scripts/simd_check", ["--child"], [], "--child", *SEEDS),
    ("scripts/trace_target_terms", ["o.npz"], ["10"], "SEED", *SEEDS),
    ("scripts/trace_target_terms", ["o.npz", "0"], [], "STEPS", *STEPS),
    ("scripts/trace_target_terms", ["export", "t.npz", "p"], ["5"], "FIRST", 0, 10**15),
    ("scripts/trace_target_terms", ["export", "t.npz", "p", "0"], [], "LAST", 0, 10**15),
    ("scripts/trace_kl_spikes", [], [], "STEPS", *STEPS),
    ("scripts/trace_kl_spikes", ["10"], [], "SEED", *SEEDS),
    ("scripts/task_versions", ["--seeds"], [], "--seeds", 1, 10_000),
    ("scripts/task_versions", ["--steps"], [], "--steps", 1, 1000),
    ("scripts/profile_update", ["--updates"], [], "--updates", 1, 1_000_000),
    ("scripts/profile_update", ["--batch"], [], "--batch", 1, 100_000),
    ("scripts/profile_update", ["--hidden"], [], "--hidden", 1, 8192),
    ("scripts/profile_update", ["--seed"], [], "--seed", *SEEDS),
]
INT_CASES = [(where, [*before, value, *after], name, words)
             for where, before, after, name, low, high in INT_ARGUMENTS
             for value, words in ((str(low - 1), f"must be in {low:,}..{high:,}, got {low - 1}"),
                                  (str(high + 1), f"must be in {low:,}..{high:,}, got {high + 1}"),
                                  ("abc", "invalid int value: 'abc'"))]


def _exit_code_of(main, argv):
    """``main(argv)``'s exit code, whether it returns it or raises SystemExit."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


class Parsed(Exception):
    """A command line parsed without an error (its command is then not run)."""


@pytest.fixture
def parse_only(monkeypatch):
    """OneLineParser's parse_args and an outer parse_known_args raise Parsed where they
    would return, so that a value a broken range lets through starts no work."""
    from teac_np.cli_args import OneLineParser

    depth = [0]  # calls of the two open now

    def nested(method):
        def call(self, *args, **kwargs):
            depth[0] += 1
            try:
                result = method(self, *args, **kwargs)
            finally:
                depth[0] -= 1
            if depth[0] == 0:  # argparse's parse_args calls parse_known_args inside
                raise Parsed(args)
            return result
        return call

    for name in ("parse_args", "parse_known_args"):
        monkeypatch.setattr(OneLineParser, name, nested(getattr(OneLineParser, name)))


@pytest.mark.parametrize("where, argv, name, words", INT_CASES,
                         ids=[f"{w}:{' '.join(a)}" for w, a, _, _ in INT_CASES])
def test_an_int_argument_out_of_its_range_is_one_line_naming_it(
        capsys, tmp_path, monkeypatch, parse_only, where, argv, name, words):
    """One below the lowest, one above the highest and a word: argparse's own type=int took
    any integer, so --workers 10**13 or --concurrent 10**6 started work and a negative
    --updates or --seed ended in a traceback."""
    monkeypatch.chdir(tmp_path)
    try:
        code = _exit_code_of(_main_of(where), argv)
    except Parsed:
        pytest.fail(f"{where} {' '.join(argv)}: accepted")
    err = capsys.readouterr().err
    assert_one_line_error(code, err, f"argument {name}: {words}")


@pytest.mark.parametrize("where, argv, words", [
    ("scripts/simd_check", ["7"], "argument SEED: no committed run of seed 7"),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--net-arch", *["8"] * 17],
     "--net-arch: at most 16 widths, got 17"),
    ("scripts/profile_update", ["--hidden", *["8"] * 17], "hidden must be at most 16 layers"),
    ("scripts/trace_target_terms", ["export", "t.npz", "p", "5", "4"],
     "argument LAST: must be at least FIRST (5), got 4"),
    ("scripts/trace_target_terms", ["o.npz", "0", "10", "--batch-size", "0"],
     "batch_size must be a finite number > 0, got 0"),
])
def test_integers_each_in_range_but_wrong_together_are_one_line(capsys, tmp_path, monkeypatch,
                                                                where, argv, words):
    """What each flag's range cannot say: a seed with no committed run (it was
    simd_check's FileNotFoundError), more layers than a config takes (peer_train built a
    network of any depth; profile_update's make_config raised), LAST before FIRST, a train
    field a config refuses (trace_target_terms' make_config raised)."""
    from teac_np.bench import peer_train

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(peer_train, "train_peer", lambda *a: pytest.fail("a peer run started"))
    code = _exit_code_of(_main_of(where), argv)
    assert_one_line_error(code, capsys.readouterr().err, words)


@pytest.mark.parametrize("text, words", [
    ("-1", "must be above 0 and at most 31,536,000 seconds, got -1"),
    ("0", "must be above 0 and at most 31,536,000 seconds, got 0"),
    ("nan", "must be above 0 and at most 31,536,000 seconds, got nan"),
    ("inf", "must be above 0 and at most 31,536,000 seconds, got inf"),
    ("1e9", "must be above 0 and at most 31,536,000 seconds, got 1e9"),
    ("abc", "invalid number of seconds: 'abc'"),
])
def test_a_time_budget_out_of_its_range_is_one_line_naming_it(capsys, parse_only, text,
                                                               words):
    """bench.peers' --budget: a negative, zero, NaN or infinite budget would time nothing
    or never stop."""
    try:
        code = _exit_code_of(_main_of("teac_np.bench.peers"),
                             ["--peer", "sb3", "--budget", text])
    except Parsed:
        pytest.fail(f"--budget {text}: accepted")
    assert_one_line_error(code, capsys.readouterr().err, f"argument --budget: {words}")


def test_a_legal_time_budget_parses(parse_only):
    """The default and any time in range pass the type."""
    with pytest.raises(Parsed):
        _main_of("teac_np.bench.peers")(["--peer", "sb3", "--budget", "0.5"])


def test_no_integer_argument_is_a_bare_int():
    """A ``type=int`` or ``type=float`` takes any number; every numeric flag takes a range
    from cli_args."""
    from pathlib import Path

    root = Path(__file__).parents[1]
    files = [*(root / "teac_np").rglob("*.py"), *(root / "scripts").glob("*.py"),
             *(root / "docs").glob("*.py")]
    bare = [f"{p.relative_to(root)}:{n}" for p in files
            for n, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"(?<!d)type=(int|float)\b", line)]
    assert not bare, bare


@pytest.mark.parametrize("text, words", [
    (None, "no such file"),
    ("{", "not a sweep record"),
    ('{"runs": []}', "runs is not a table"),
    ('{"runs": {"../../outside": {"state": "finished"}}}', "is not a path inside the sweep"),
    ('{"runs": {"label=a/../../x": {"state": "finished"}}}', "is not a path inside the sweep"),
    ('{"runs": {"seed=0": "finished"}}', "entry is not a table"),
])
def test_collect_sweep_refuses_a_bad_record_in_one_line_and_writes_nothing(
        capsys, tmp_path, text, words):
    """A sweep.json's run names become paths under DEST_DIR: one naming a place outside it
    is refused before anything is copied."""
    from helpers_scripts import load_script

    sweep = tmp_path / "sweep"
    sweep.mkdir()
    if text is not None:
        (sweep / "sweep.json").write_text(text)
    dest = tmp_path / "dest" / "inner"
    code = load_script("collect_sweep").main([str(sweep), str(dest)])
    err = capsys.readouterr().err
    assert_one_line_error(code, err, str(sweep / "sweep.json"), words)
    assert not (tmp_path / "dest").exists() and not (tmp_path / "outside").exists()


def _hostile_npz(path, content, marker):
    """Write ``content`` at ``path``: bytes, a named case, or nothing (None). A pickle's
    payload would create ``marker`` if it were ever unpickled."""
    if content == "one array":
        with open(path, "wb") as fh:
            np.save(fh, np.zeros(3))
    elif content == "objects":
        np.savez(path, fine=np.zeros(2), bad=np.array([Payload(marker)], dtype=object))
    elif content == "pickle":
        path.write_bytes(pickle.dumps({"table": Payload(marker)}))
    elif content == "compressed":  # 64 MiB of zeros in a 64 kB file
        data, crc, size = deflate_bomb(npy_header(np.float64, (1 << 23,)), 1 << 26)
        write_zip(path, [stored("fine.npy", _npy(np.zeros(2))),
                         ("bomb.npy", data, zipfile.ZIP_DEFLATED, crc, size)])
    elif content is not None:
        path.write_bytes(content)


@pytest.mark.parametrize("content, words", [
    (None, "no reference file at {path}"),
    (b"not a zip", "{path} is not an .npz archive (truncated or corrupt)"),
    (b"PK\x03\x04garbage", "{path} is not a readable reference file (truncated or corrupt)"),
    ("one array", "{path} is not an .npz archive"),
    ("objects", "{path} holds pickled or object data, which is never loaded (bad has dtype "
                "object)"),
    ("pickle", "{path} holds pickled data, which is never loaded"),
    ("compressed", "{path}: member 'bomb.npy' is compressed"),
])
def test_reference_arrays_compare_refuses_an_unreadable_file_in_one_line(
        capsys, tmp_path, content, words):
    """Refused before compare computes anything, a pickle never unpickled, a compressed
    member never expanded."""
    from helpers_scripts import load_script

    ref, marker = tmp_path / "ref.npz", tmp_path / "marker"
    _hostile_npz(ref, content, marker)
    script = load_script("reference_arrays")
    script.collect = lambda: pytest.fail(f"{content!r} was read")
    code = script.main(["compare", str(ref)])
    assert_one_line_error(code, capsys.readouterr().err, words.format(path=ref))
    assert not marker.exists()


def test_reference_arrays_reads_what_save_writes_and_refuses_text(tmp_path):
    from helpers_scripts import load_script

    read_reference = load_script("reference_arrays").read_reference
    arrays = {"teac/float32/act.det": np.arange(3, dtype=np.float32),
              "teac/float64/state.n": np.int64(7),
              **{f"teac/float64/u{k}.alpha": np.float64(k / 3) for k in range(300)}}
    np.savez(tmp_path / "ref.npz", **arrays)  # what save does (more members than a checkpoint)
    read = read_reference(tmp_path / "ref.npz")
    assert sorted(read) == sorted(arrays)
    for key, value in arrays.items():
        assert read[key].dtype == value.dtype and np.array_equal(read[key], value), key
    np.savez(tmp_path / "text.npz", a=np.zeros(2), note=np.array("x"))
    with pytest.raises(ValueError, match="note is <U1, and reference arrays are numbers"):
        read_reference(tmp_path / "text.npz")


def _trace_table(rows=4):
    """A trace's table: (rows, 23) float64, steps 2, 4, ... and updates 1, 2, ..."""
    from helpers_scripts import load_script

    columns = load_script("trace_target_terms").COLUMNS
    table = np.linspace(-1, 1, rows * len(columns)).reshape(rows, len(columns))
    table[:, :2] = np.arange(1, rows + 1)[:, None] * [2, 1]
    table[-1, columns.index("critic_loss")] = np.nan  # a run that ended on a NaN
    return table


def _hostile_trace(path, case, marker):
    from helpers_scripts import load_script

    script = load_script("trace_target_terms")
    table, names = _trace_table(), " ".join(script.COLUMNS)
    fields = {"no table": dict(columns=names), "1-D table": dict(table=table[0], columns=names),
              "22 columns": dict(table=table[:, :-1], columns=names),
              "float32 table": dict(table=table.astype(np.float32), columns=names),
              "renamed column": dict(table=table, columns=names.replace("beta", "eta")),
              "22 names": dict(table=table, columns=names.removesuffix(" kl_exact")),
              "NaN update": dict(table=np.where(np.arange(23) == 1, np.nan, table),
                                 columns=names),
              "no columns": dict(table=table), "numeric columns": dict(table=table, columns=23)}
    if case in fields:
        np.savez(path, **fields[case])
    elif case == "compressed":  # what the script wrote before its traces were read safely
        np.savez_compressed(path, table=table, columns=names)
    else:
        _hostile_npz(path, case, marker)


@pytest.mark.parametrize("case, words", [
    (None, "no trace file at {path}"),
    (b"not a zip", "{path} is not an .npz archive (truncated or corrupt)"),
    (b"PK\x03\x04garbage", "{path} is not a readable trace file (truncated or corrupt)"),
    ("pickle", "{path} holds pickled data, which is never loaded"),
    ("objects", "{path} holds pickled or object data, which is never loaded"),
    ("compressed", "{path}: member 'table.npy' is compressed"),
    ("no table", "{path} has no table (a trace holds table, columns, ended and config)"),
    ("no columns", "{path} has no columns"),
    ("numeric columns", "{path}: columns is int64 (), not a text"),
    ("1-D table", "{path}: table is float64 (23,), expected float64 (updates, 23)"),
    ("22 columns", "{path}: table is float64 (4, 22), expected float64 (updates, 23)"),
    ("float32 table", "{path}: table is float32 (4, 23), expected float64 (updates, 23)"),
    ("renamed column", "{path}: its columns are not this script's (column 3 is 'eta', this "
                       "script's is 'beta')"),
    ("22 names", "{path}: its columns are not this script's (22 names, this script has 23)"),
    ("NaN update", "{path}: table's update[0] = nan is out of range: must be a whole number"),
])
def test_trace_export_refuses_a_file_that_is_not_a_trace_in_one_line(capsys, tmp_path, case,
                                                                     words):
    from helpers_scripts import load_script

    path, marker, prefix = tmp_path / "trace.npz", tmp_path / "marker", tmp_path / "out"
    _hostile_trace(path, case, marker)
    main = load_script("trace_target_terms").main
    code = _exit_code_of(main, ["export", str(path), str(prefix), "0", "10"])
    assert_one_line_error(code, capsys.readouterr().err, words.format(path=path))
    assert not marker.exists() and not list(tmp_path.glob("out_*"))


def test_trace_export_reads_what_the_replay_writes(capsys, tmp_path):
    """write_trace's file (what a replay ends with) exports: the spike rows FIRST..LAST, and
    unwritable CSVs are one line."""
    from helpers_scripts import load_script

    script = load_script("trace_target_terms")
    table = _trace_table(rows=120)
    script.write_trace(tmp_path / "trace.npz", table, "finished", "{}")
    argv = ["export", str(tmp_path / "trace.npz"), str(tmp_path / "out"), "3", "5"]
    assert _exit_code_of(script.main, argv) is None
    spike = (tmp_path / "out_spike.csv").read_text().splitlines()
    assert spike[0] == ",".join(script.COLUMNS)
    assert [row.split(",")[:2] for row in spike[1:]] == [["6", "3"], ["8", "4"], ["10", "5"]]
    blocks = (tmp_path / "out_blocks.csv").read_text().splitlines()
    assert len(blocks) == 1 + 120 // 50 and blocks[2].split(",")[:2] == ["200", "100"]
    argv[2] = str(tmp_path / "none" / "out")
    assert_one_line_error(_exit_code_of(script.main, argv), capsys.readouterr().err,
                          f"{tmp_path / 'none' / 'out_spike.csv'}: cannot write it")


def test_collect_sweep_refuses_a_destination_that_holds_the_sweep_or_is_a_file(
        capsys, tmp_path):
    from helpers_scripts import load_script

    main = load_script("collect_sweep").main
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.json").write_text('{"runs": {}}')
    for dest, words in ((sweep, "must not hold each other"), (tmp_path, "must not hold each other"),
                        (sweep / "inner", "must not hold each other")):
        assert_one_line_error(main([str(sweep), str(dest)]), capsys.readouterr().err, words)
    (tmp_path / "file").write_text("")
    code = main([str(sweep), str(tmp_path / "file" / "dest")])
    assert_one_line_error(code, capsys.readouterr().err, str(tmp_path / "file" / "dest"),
                          "cannot make it")


@pytest.mark.parametrize("argv", [["train", "--seed", "-1"], ["train", "--algo", "ppo",
                                                              "--seed", "-1"]])
def test_a_negative_seed_is_one_line_naming_seed(argv):
    code, _, err = run_cli(*argv, "--out", "unused")
    assert_one_line_error(code, err, "seed must be in 0..4,294,967,295, got -1")


def _sweep_of_two_runs(tmp_path):
    """A sweep of a finished run (config.json listing its environments), a failed one
    (config.json listing none) and a running one; each with a checkpoint never copied."""
    sweep = tmp_path / "sweep"
    runs = {"label=a/seed=0": "finished", "label=a/seed=1": "failed", "label=b/seed=0": "running"}
    sweep.mkdir()
    (sweep / "sweep.json").write_text(json.dumps(
        {"runs": {name: {"state": state} for name, state in runs.items()}}))
    for name in runs:
        (sweep / name).mkdir(parents=True)
        listed = [{"python": "3.11"}] if name.endswith("seed=0") else []
        (sweep / name / "config.json").write_text(json.dumps({"environments": listed}))
        (sweep / name / "progress.csv").write_text(f"step\n{len(name)}\n")
        (sweep / name / "checkpoint.npz").write_bytes(b"weights")
    os.utime(sweep / "label=a/seed=0" / "progress.csv", ns=(1_000_000_000, 2_000_000_000))
    return sweep


def test_collect_sweep_copies_finished_and_failed_runs_results_only(capsys, tmp_path):
    from helpers_scripts import load_script

    sweep, dest = _sweep_of_two_runs(tmp_path), tmp_path / "dest"
    assert load_script("collect_sweep").main([str(sweep), str(dest)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ["label=a/seed=0 (finished)", "label=a/seed=1 (failed)"]
    copied = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert copied == ["label=a/seed=0/config.json", "label=a/seed=0/progress.csv",
                      "label=a/seed=1/config.json", "label=a/seed=1/environment.json",
                      "label=a/seed=1/progress.csv", "sweep.json"]
    for name in ("sweep.json", "label=a/seed=0/config.json", "label=a/seed=1/progress.csv"):
        assert (dest / name).read_bytes() == (sweep / name).read_bytes(), name
    assert (dest / "label=a/seed=0/progress.csv").stat().st_mtime_ns == 2_000_000_000


def _make_bad(sweep, part, kind, outside):
    """Turn ``sweep/part`` into ``kind``: a link to a copy inside the sweep or outside it,
    a FIFO, or a directory."""
    path = sweep / part
    if kind == "fifo":
        path.unlink()
        os.mkfifo(path)
        return
    if kind == "directory":
        path.unlink()
        path.mkdir()
        return
    target = (outside if kind == "link outside" else sweep / "elsewhere") / part.replace("/", "_")
    target.parent.mkdir(exist_ok=True)
    os.rename(path, target)
    path.symlink_to(target)


@pytest.mark.parametrize("part, kind, words", [
    ("sweep.json", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("sweep.json", "link inside", "is a symbolic link to {target}; collect follows none"),
    ("sweep.json", "fifo", "is not a regular file"),
    ("sweep.json", "directory", "is not a regular file"),
    ("label=a", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("label=a/seed=1", "link inside", "is a symbolic link to {target}; collect follows none"),
    ("label=a/seed=1", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("label=a/seed=1/config.json", "link outside", "is a symbolic link to {target} (outside"),
    ("label=a/seed=1/progress.csv", "link inside", "is a symbolic link to {target}; collect"),
    ("label=a/seed=1/progress.csv", "fifo", "is not a regular file"),
    ("label=a/seed=1/config.json", "directory", "is not a regular file"),
])
def test_collect_sweep_refuses_a_link_or_a_special_file_and_copies_nothing(
        capsys, tmp_path, part, kind, words):
    """A sweep directory is untrusted input: a symbolic link anywhere below SWEEP_DIR, or a
    copied file that is not a regular file, is refused in one line before anything is
    written (a link to /etc/passwd, or to a run of another sweep, is never copied)."""
    from helpers_scripts import load_script

    sweep, outside = _sweep_of_two_runs(tmp_path), tmp_path / "outside"
    outside.mkdir()
    if part == "sweep.json" and kind != "link outside":
        record = (sweep / part).read_text()
    _make_bad(sweep, part, kind, outside)
    if part == "sweep.json" and kind == "link inside":
        assert (sweep / part).read_text() == record  # a readable record, refused all the same
    target = os.path.realpath(sweep / part)
    dest = tmp_path / "dest"
    code = load_script("collect_sweep").main([str(sweep), str(dest)])
    err = capsys.readouterr().err
    assert_one_line_error(code, err, f"{sweep / part}: {words.format(target=target)}")
    assert not dest.exists()


@pytest.mark.parametrize("buffer", [True, False])
def test_check_memory_names_what_it_counted(buffer):
    """A config too large for the machine is refused naming what was counted: the buffer
    and the networks for training, the networks alone for evaluation (``buffer=False``)."""
    from teac_np.training.config import check_memory, make_config

    config = make_config(hidden=(8192,) * 16)
    with pytest.raises(ValueError) as refused:
        check_memory(config, 11, 3, available=2**30, buffer=buffer)
    message = str(refused.value)
    assert ("buffer_size=1,000,000 and hidden=[8192" in message) is buffer, message
    assert message.startswith("buffer_size" if buffer else "hidden=[8192, "), message
    assert "GiB, more than this machine's 1.0 GiB" in message, message
    check_memory(make_config(), 11, 3, available=2**40, buffer=buffer)  # fits: no error
