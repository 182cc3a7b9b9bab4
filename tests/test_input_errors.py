"""Every input error, in every command, ends in one line naming the file, key or flag:
through the real command line, no traceback, a non-zero exit. The command lines' own
errors are in test_command_lines.py, progress.csv's in test_progress_csv.py, the
scripts' input files in test_script_inputs.py."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import test_run_integrity
from test_hostile_files import TINY_PENDULUM, assert_one_line_error, run_cli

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
