"""Every input error, in every command, ends in one line naming the file, key or flag.

Issue 10, defects 5 and 6: through the real command line, no traceback, a non-zero exit.
"""

from __future__ import annotations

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


def test_bench_steps_zero_is_refused():
    code, _, err = run_cli("bench", "--steps", "0", "--no-peers")
    assert code == 2 and "--steps: must be at least 1" in err and "Traceback" not in err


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
    (None, ["progress.csv line 2", "not a number"]),
])
def test_plot_refuses_truncated_or_columnless_progress(run, tmp_path, content, words):
    path = run / "progress.csv"
    header = path.read_text().splitlines()[0]
    path.write_text(header + "\n200,0.5\n" if content is None else content)
    code, _, err = run_cli("plot", run, "--out", tmp_path / "fig.png")
    assert_one_line_error(code, err, *words)


def test_plot_refuses_malformed_config_and_unwritable_out(run, tmp_path):
    code, _, err = run_cli("plot", run, "--out", tmp_path / "nodir" / "fig.png")
    assert_one_line_error(code, err, "nodir")
    (run / "config.json").write_text("{")
    code, _, err = run_cli("plot", run, "--out", tmp_path / "fig.png")
    assert_one_line_error(code, err, "config.json", "not readable JSON")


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
    assert code == 2 and "--episodes: must be at least 1" in err
