"""PPO runs with the project's tools: exact resume (normalisers and rollout position),
hostile checkpoints refused in one line, and train/eval/sweep/summarize on PPO runs."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from teac_np import cli
from teac_np.ppo.trainer import PPOTrainer, resume
from teac_np.training import checkpoint
from teac_np.training.ppo_config import make_ppo_config
from teac_np.training.runner import config_flags
from teac_np.training.sweep_spec import expand

SMALL = dict(total_steps=1536, n_steps=256, n_minibatches=4, n_epochs=2, eval_every=300,
             eval_episodes=1, max_episode_steps=100)


def _rows(path):
    return [{k: v for k, v in row.items() if k != "wall_time"} for row in
            csv.DictReader(open(path))]


def _stopped_at(config, out, step):
    """A run stopped (as by Ctrl-C) after ``step`` steps, mid-rollout."""
    trainer = PPOTrainer(config, out)
    env_step = trainer.env_step

    def stepping():
        env_step()
        trainer._stop = trainer.t >= step

    trainer.env_step = stepping
    return trainer.run(progress=False)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo") / "straight"
    return PPOTrainer(make_ppo_config(**SMALL), out).run(progress=False)


def test_ppo_resume_is_exact_with_normalisers_and_rollout_position(straight, tmp_path):
    stopped = _stopped_at(make_ppo_config(**SMALL), tmp_path / "b", 900)
    assert stopped.t == 900 and stopped.rollout.pos == 900 - 3 * 256
    resumed = resume(tmp_path / "b").run(progress=False)
    assert np.array_equal(resumed.agent.flat, straight.agent.flat)
    assert np.array_equal(resumed.agent.obs_norm.rms.var, straight.agent.obs_norm.rms.var)
    assert resumed.rewards.rms.var == straight.rewards.rms.var
    assert resumed.rewards.ret == straight.rewards.ret
    assert _rows(tmp_path / "b" / "progress.csv") == _rows(straight.out / "progress.csv")


def _hostile(straight, tmp_path, key, value):
    arrays, meta = checkpoint.load(straight.out / "checkpoint.npz")
    arrays[key] = value(arrays[key].copy())
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text((straight.out / "config.json").read_text())
    checkpoint.save(run / "checkpoint.npz", arrays, {k: v for k, v in meta.items()
                                                     if k != "format"})
    return run


def _set(index, value):
    def edit(a):
        a.reshape(-1)[index] = value
        return a
    return edit


@pytest.mark.parametrize("key,edit,words", [
    ("rollout.pos", lambda a: np.array(256), "rollout.pos = 256 is out of range"),
    ("rollout.pos", lambda a: np.array(-1), "rollout.pos = -1 is out of range"),
    ("ppo.obs_rms.count", lambda a: np.array(-2.0), "ppo.obs_rms.count = -2.0 is out of range"),
    ("ppo.obs_rms.var", _set(3, -1.0), "ppo.obs_rms.var[3] = -1.0 is out of range"),
    ("ppo.ret_rms.var", lambda a: np.array(-1.0), "ppo.ret_rms.var = -1.0 is out of range"),
    ("ppo.opt.t", lambda a: np.array(-1), "ppo.opt.t = -1 is out of range"),
    ("ppo.opt.v", _set(0, -1.0), "ppo.opt.v[0] = -1.0 is out of range"),
    ("loop.counters", _set(0, 2**62), "loop.counters[0] (step)"),
    ("loop.counters", _set(1, 10**9), "loop.counters[1] (episode length)"),
    ("ppo.n_updates", lambda a: np.array(5), "ppo.n_updates = 5 is not"),
    ("rollout.ended", _set(0, 2.0), "rollout.ended[0] = 2.0 is out of range"),
])
def test_ppo_hostile_checkpoint_is_refused_in_one_line(straight, tmp_path, capsys, key, edit,
                                                      words):
    run = _hostile(straight, tmp_path, key, edit)
    code = cli.main(["train", "--resume", str(run), "--steps", "2000", "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and words in err and "Traceback" not in err, err


def test_ppo_eval_of_a_policy_with_non_finite_outputs_is_one_line(straight, tmp_path, capsys):
    arrays, meta = checkpoint.load(straight.out / "checkpoint.npz")
    head = 65 * 3  # the policy head's [W2; b2], the actor's last block
    start = 12 * 64 + 65 * 64
    arrays["ppo.params"][start:start + head] = 1e308  # finite weights whose outputs overflow
    path = tmp_path / "checkpoint.npz"
    checkpoint.save(path, arrays, {k: v for k, v in meta.items() if k != "format"})
    code = cli.main(["eval", str(path), "--episodes", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "not finite" in err, err
    assert str(path) in err and "Warning" not in err


def test_ppo_train_eval_resume_summarize_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "r"
    assert cli.main(["train", "--algo", "ppo", "--out", str(out), "--steps", "512",
                     "--n-steps", "256", "--n-minibatches", "4", "--n-epochs", "1",
                     "--eval-every", "256", "--eval-episodes", "1", "--progress", "none"]) == 0
    assert cli.main(["eval", str(out / "checkpoint.npz"), "--episodes", "1"]) == 0
    assert cli.main(["train", "--resume", str(out), "--steps", "768", "--progress",
                     "none"]) == 0
    assert cli.main(["summarize", str(out)]) == 0
    text = capsys.readouterr().out
    assert "return over 1 episodes" in text and "| ppo | 1 |" in text
    header = open(out / "progress.csv").readline().strip().split(",")
    for column in ("clip_fraction", "approx_kl", "epoch_kl", "explained_variance", "entropy"):
        assert column in header
    assert cli.main(["train", "--algo", "ppo", "--resume", str(out), "--n-epochs", "3"]) == 2
    assert "only --steps may change" in capsys.readouterr().err


def test_ppo_sweep_spec_runs_are_ppo_configs_whose_flags_rebuild_them():
    spec = {"base": {"algo": "ppo", "total_steps": 4096, "n_steps": 1024},
            "grid": {"variant": ["ppo", "ppo-sb3"], "seed": [0, 1]}}
    runs = expand(spec)
    assert [r.name for r in runs] == ["variant=ppo/seed=0", "variant=ppo-sb3/seed=0",
                                      "variant=ppo/seed=1", "variant=ppo-sb3/seed=1"]
    for run in runs:
        flags = ["train", "--out", "x", *config_flags(run.config)]
        args = cli.build_parser(flags).parse_args(flags)
        assert cli._config_from_args(args) == run.config
    assert runs[1].config.value_clip == "none" and runs[0].config.value_clip == "max"


def test_ppo_bench_line_measures_ours_and_prints_both(monkeypatch, capsys):
    from teac_np.bench import ppo_speed

    monkeypatch.setattr(ppo_speed, "N_STEPS", 128)
    monkeypatch.setattr(ppo_speed, "sb3_in_subprocess", lambda rollouts, seed: 50.0)
    ours, theirs = ppo_speed.print_ppo(1, 0)
    out = capsys.readouterr().out
    assert ours > 0 and theirs == 50.0
    assert f"teac-np PPO: {ours:,.0f} env-steps/s" in out and "SB3 PPO:     50 env-steps/s" in out


def test_ppo_resume_reads_the_algorithm_from_the_run(straight, capsys):
    """``train --resume`` of a PPO run takes PPO's flags (and refuses them but --steps);
    ``--algo teac`` on a PPO run is refused in one line."""
    assert cli.main(["train", "--resume", str(straight.out), "--n-epochs", "3"]) == 2
    assert "only --steps may change (got n_epochs)" in capsys.readouterr().err
    assert cli.main(["train", "--algo", "teac", "--resume", str(straight.out)]) == 2
    assert "holds a ppo run" in capsys.readouterr().err


def test_ppo_config_too_large_for_memory_is_refused_before_allocating(tmp_path, capsys):
    """A config.json may not make a resume allocate more than the machine has."""
    import json

    from teac_np.training.ppo_config import check_ppo_memory

    big = make_ppo_config(hidden=(8192,) * 16)
    with pytest.raises(ValueError, match=r"hidden=\[8192, .*GiB, more than this machine"):
        check_ppo_memory(big, 11, 3, available=2**30)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"config": big.to_dict()}))
    checkpoint.save(run / "checkpoint.npz", {}, {"algo": "ppo", "config": big.to_dict()})
    assert cli.main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "GiB" in err, err
