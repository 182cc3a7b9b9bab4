"""A run directory cannot be mixed: one process at a time, and resume trusts the run.

Through the real command line (issue 10, defects 3, 4 and 7): two concurrent ``train``
processes, another run's checkpoint copied in, an edited ``config.json``, out-of-range
counters, a ``progress.csv`` cut mid-line, ``--resume`` with ``--out``, and the NaN stop.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers_train import progress_rows
from test_hostile_files import TINY_PENDULUM, assert_one_line_error, assert_refused, run_cli

from teac_np import cli
from teac_np.training import checkpoint, rundir
from teac_np.training import loop as training
from teac_np.training.config import make_config


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    """A finished 300-step Pendulum-v1 run (evaluations at 200 and 300)."""
    out = tmp_path_factory.mktemp("pendulum") / "run"
    assert cli.main(["train", "--out", str(out), *TINY_PENDULUM]) == 0
    return out


@pytest.fixture
def run(tmp_path, pendulum):
    return shutil.copytree(pendulum, tmp_path / "run")


def _edit_checkpoint(run_dir, edit):
    path = run_dir / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    edit(arrays, meta)
    checkpoint.save(path, arrays, meta)


def test_second_train_on_a_locked_directory_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "run"
    flags = [a if a != "300" else "3000" for a in TINY_PENDULUM]
    first = subprocess.Popen([sys.executable, "-m", "teac_np.cli", "train", "--out", str(out),
                              *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = out / rundir.LOCK_NAME
    deadline = time.monotonic() + 60
    while not (lock.exists() and lock.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.05)
    code, _, err = run_cli("train", "--out", out, *TINY_PENDULUM)
    second_done_while_first_ran = first.poll() is None
    assert_one_line_error(code, err, f"PID {first.pid}", str(out))
    _, first_err = first.communicate(timeout=120)
    assert first.returncode == 0, first_err
    assert second_done_while_first_ran
    assert [int(r["step"]) for r in progress_rows(out)] == [200, 400, 600, 800, 1000, 1200,
                                                           1400, 1600, 1800, 2000, 2200, 2400,
                                                           2600, 2800, 3000]
    arrays, _ = checkpoint.load(out / "checkpoint.npz")
    assert int(arrays["loop.counters"][0]) == 3000
    # Released at exit, so the run can be resumed.
    assert cli.main(["train", "--resume", str(out), "--steps", "3000", "--no-progress"]) == 0


def test_lock_is_held_by_resume_until_run_returns(run):
    trainer = training.resume(run)
    with pytest.raises(rundir.RunDirError, match=r"in use by another teac-np process \(PID"):
        training.resume(run)
    trainer.run(progress=False)
    training.resume(run).run(progress=False)  # free again


def test_another_environments_checkpoint_is_refused_naming_both(run, tmp_path):
    other = tmp_path / "other"
    assert cli.main(["train", "--out", str(other), *TINY_PENDULUM[2:], "--env",
                     "InvertedPendulum-v5"]) == 0
    shutil.copy(other / "checkpoint.npz", run / "checkpoint.npz")
    before = (run / "progress.csv").read_text(), (run / "config.json").read_text()
    code, _, err = run_cli("train", "--resume", run)
    assert_one_line_error(code, err, "env='InvertedPendulum-v5'", "env='Pendulum-v1'")
    assert ((run / "progress.csv").read_text(), (run / "config.json").read_text()) == before


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A finished 128-step PPO run on Hopper-v5 (rollouts of 64 steps)."""
    out = tmp_path_factory.mktemp("ppo") / "run"
    assert cli.main(["train", "--algo", "ppo", "--out", str(out), "--steps", "128",
                     "--n-steps", "64", "--n-minibatches", "2", "--n-epochs", "1",
                     "--eval-every", "128", "--eval-episodes", "1", "--progress",
                     "none"]) == 0
    return out


def _meta(**changes):
    """An edit of a checkpoint's metadata: each key set to its value, or removed (None)."""
    def edit(arrays, meta):
        for key, value in changes.items():
            meta.pop(key) if value is None else meta.__setitem__(key, value)
    return edit


FORMAT_1 = checkpoint.FORMAT_1


@pytest.mark.parametrize("algo, edit, command, words", [
    ("teac", _meta(env="Hopper-v5"), "train", "checkpoint.npz: env = 'Hopper-v5' in its "
     "metadata, but the run's config.json has env 'Pendulum-v1'"),
    ("teac", _meta(env="Hopper-v5"), "eval", "checkpoint.npz: env = 'Hopper-v5' in its "
     "metadata, but its config has env 'Pendulum-v1'"),
    ("teac", _meta(format=FORMAT_1), "train", f"checkpoint.npz: format = '{FORMAT_1}' in its "
     f"metadata, but '{checkpoint.FORMAT}' is what"),
    ("teac", _meta(algo="ppo"), "train", "checkpoint.npz is not a TEAC checkpoint: its "
     "metadata records algo = 'ppo'; the run's config.json is TEAC's"),
    ("teac", _meta(algo="ppo"), "eval", "checkpoint.npz: its metadata records algo = 'ppo', "
     "but its config has no algo, so is TEAC's, not PPO's"),
    ("ppo", _meta(env="Walker2d-v5"), "train", "checkpoint.npz: env = 'Walker2d-v5' in its "
     "metadata, but the run's config.json has env 'Hopper-v5'"),
    ("ppo", _meta(env="Walker2d-v5"), "eval", "checkpoint.npz: env = 'Walker2d-v5' in its "
     "metadata, but its config has env 'Hopper-v5'"),
    ("ppo", _meta(format=FORMAT_1), "train", f"checkpoint.npz: format = '{FORMAT_1}' in its "
     f"metadata, but '{checkpoint.FORMAT}' is every PPO checkpoint's"),
    ("ppo", _meta(algo=None), "train", "checkpoint.npz is not a PPO checkpoint: its metadata "
     "records no algo (a TEAC checkpoint's has none); the run's config.json is PPO's"),
    ("ppo", _meta(algo=None), "eval", "checkpoint.npz: its metadata records no algo (a TEAC "
     "checkpoint's has none), but its config is PPO's (algo = 'ppo'), not TEAC's; a PPO "
     "checkpoint's metadata records algo = 'ppo' (removed?)"),
], ids=["teac-env", "teac-env-eval", "teac-format", "teac-algo", "teac-algo-eval", "ppo-env",
        "ppo-env-eval", "ppo-format", "ppo-no-algo", "ppo-no-algo-eval"])
def test_metadata_contradicting_the_run_or_its_own_config_is_refused_by_key(
        tmp_path, pendulum, ppo_run, capsys, algo, edit, command, words):
    """train --resume holds the metadata to the run's config.json (its algorithm, env and,
    as config.json records it, its format); eval holds it to its own config."""
    run = shutil.copytree(pendulum if algo == "teac" else ppo_run, tmp_path / "run")
    _edit_checkpoint(run, edit)
    argv = (["train", "--resume", run, "--steps", "400", "--progress", "none"]
            if command == "train" else ["eval", run / "checkpoint.npz", "--episodes", "1"])
    assert_refused(capsys, argv, words)


def test_a_checkpoint_or_config_of_the_other_algorithm_is_named_as_such(tmp_path, pendulum,
                                                                        ppo_run, capsys):
    """A PPO checkpoint in a TEAC run's directory, a TEAC checkpoint in a PPO run's, and a
    PPO config.json whose algo was removed name the algorithm (not "unknown variant")."""
    run = shutil.copytree(pendulum, tmp_path / "teac")
    shutil.copy(ppo_run / "checkpoint.npz", run / "checkpoint.npz")
    assert_refused(capsys, ["train", "--resume", run], "is not a TEAC checkpoint: its metadata "
                   "records algo = 'ppo'; the run's config.json is TEAC's")
    run = shutil.copytree(ppo_run, tmp_path / "ppo")
    shutil.copy(pendulum / "checkpoint.npz", run / "checkpoint.npz")
    assert_refused(capsys, ["train", "--resume", run], "is not a PPO checkpoint: its metadata "
                   "records no algo")
    run = shutil.copytree(ppo_run, tmp_path / "no-algo")
    record = json.loads((run / "config.json").read_text())
    del record["config"]["algo"]
    (run / "config.json").write_text(json.dumps(record))
    assert_refused(capsys, ["train", "--resume", run], "config.json does not hold a TEAC "
                   "config: the config has variant 'ppo', a PPO one, but no algo, which every "
                   "PPO config records as algo = 'ppo' (removed?)")


@pytest.mark.parametrize("field, value", [("seed", 7), ("variant", "sac"), ("tau", 0.1)])
def test_checkpoint_of_another_config_is_refused(run, field, value):
    def edit(arrays, meta):
        values = {k: v for k, v in meta["config"].items() if k != "variant"}
        meta["config"] = make_config(value if field == "variant" else meta["config"]["variant"],
                                     **{**values, **({} if field == "variant" else
                                                     {field: value})}).to_dict()
    _edit_checkpoint(run, edit)
    code, _, err = run_cli("train", "--resume", run)
    assert_one_line_error(code, err, f"{field}=", "config.json")


@pytest.mark.parametrize("text, words", [
    ('{"config": {"tau": -1}', ["config.json", "not readable JSON"]),
    ('{"config": 3}', ["config.json", "no \"config\" object"]),
    (None, ["config.json", "tau must be"]),
])
def test_edited_or_invalid_config_json_is_an_error(run, text, words):
    path = run / "config.json"
    if text is None:
        data = json.loads(path.read_text())
        data["config"]["tau"] = -1.0
        text = json.dumps(data)
    path.write_text(text)
    code, _, err = run_cli("train", "--resume", run)
    assert_one_line_error(code, err, *words)
    assert path.read_text() == text  # not overwritten


@pytest.mark.parametrize("key, value", [("loop.counters", [-5, 0, 0]),
                                        ("loop.counters", [300, 400, 1]),
                                        ("buffer.ptr", 999), ("buffer.ptr", -1),
                                        ("n_updates", -3)])
def test_out_of_range_counters_are_refused_and_progress_kept(run, key, value):
    _edit_checkpoint(run, lambda arrays, meta: arrays.__setitem__(
        key, np.asarray(value, dtype=np.int64)))
    before = (run / "progress.csv").read_text()
    code, _, err = run_cli("train", "--resume", run)
    assert_one_line_error(code, err, "is out of range", key)
    assert (run / "progress.csv").read_text() == before


def test_csv_cut_mid_line_and_rows_after_the_checkpoint_are_dropped(run):
    """The checkpoint is of step 300; a row of step 400 and a cut line follow in the CSV."""
    path = run / "progress.csv"
    text = path.read_text()
    fake = text.splitlines()[-1].split(",")
    fake[0], fake[2] = "400", "12345.0"
    path.write_text(text + ",".join(fake) + "\n" + "500,1.2")
    assert cli.main(["train", "--resume", str(run), "--steps", "600", "--no-progress"]) == 0
    lines = path.read_text().splitlines()
    assert [line.split(",")[0] for line in lines] == ["step", "200", "400", "600"]
    assert all(len(line.split(",")) == len(training.CSV_COLUMNS) for line in lines)
    assert "12345.0" not in path.read_text()


def test_a_csv_of_an_older_version_is_named_as_such_and_kept(run, capsys):
    path = run / "progress.csv"
    old = [",".join(line.split(",")[:-3]) for line in path.read_text().splitlines()]
    path.write_text("\n".join(old) + "\n")  # the 17 columns before kl_over_tau
    before = path.read_text()
    assert cli.main(["train", "--resume", str(run), "--steps", "600", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "written by an older teac-np" in err
    assert "kl_over_tau, kl_exact_max, critic_loss_max" in err and path.read_text() == before


def test_resume_flags(run, capsys):
    assert cli.main(["train", "--resume", str(run), "--out", str(run.parent / "x")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "cannot be given with it" in err
    assert not (run.parent / "x").exists()
    assert cli.main(["train", "--resume", str(run), "--batch-size", "16"]) == 2
    assert "only --steps may change (got batch_size)" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(run), "--env", "Pendulum-v1", "--steps", "400",
                     "--no-progress"]) == 0


def _nan_after(trainer, n):
    update = trainer.agent.update

    def poisoned(batch):
        info = update(batch)
        return {**info, "actor_loss": float("nan")} if trainer.agent.n_updates > n else info

    trainer.agent.update = poisoned


def test_nan_stop_says_whether_a_checkpoint_exists(tmp_path):
    config = make_config(env="Pendulum-v1", hidden=(8, 8), total_steps=300, start_steps=100,
                         update_after=100, update_every=50, batch_size=32, eval_every=200,
                         eval_episodes=1, buffer_size=1000)
    trainer = training.Trainer(config, tmp_path / "a")
    _nan_after(trainer, 0)
    with pytest.raises(training.TrainingError, match="no checkpoint was written") as info:
        trainer.run(progress=False)
    assert "is kept" not in str(info.value)
    assert not (tmp_path / "a" / "checkpoint.npz").exists()
    trainer = training.Trainer(config, tmp_path / "b")
    _nan_after(trainer, 150)  # update 151 is in the block after the checkpoint of step 200
    with pytest.raises(training.TrainingError, match="the checkpoint of step 200 in .* is kept"):
        trainer.run(progress=False)
