"""The peer runner: SB3's SAC trained and evaluated by teac-np's protocol (bench extra)."""

from __future__ import annotations

import builtins
import csv
import json
import signal

import numpy as np
import pytest

pytest.importorskip("torch", reason="the bench extra is not installed (torch)")
pytest.importorskip("stable_baselines3", reason="the bench extra is not installed (SB3)")

from teac_np.bench import peer_train  # noqa: E402
from teac_np.training.envs import make_env  # noqa: E402
from teac_np.training.evaluate import deterministic_returns  # noqa: E402
from teac_np.training.progress import CSV_COLUMNS, install_sigint  # noqa: E402

SMALL = ["--steps", "600", "--eval-every", "200", "--eval-episodes", "2",
         "--learning-starts", "200", "--net-arch", "16", "16"]


def _rows(run):
    with open(run / "progress.csv") as fh:
        return list(csv.DictReader(fh))


def test_sb3_sac_run_has_teac_np_columns_and_evaluations(tmp_path):
    run = tmp_path / "sb3-sac" / "seed=3"
    assert peer_train.main(["--algo", "sac", "--seed", "3", "--out", str(run), *SMALL]) == 0
    rows = _rows(run)
    assert list(rows[0]) == list(CSV_COLUMNS)
    assert [int(r["step"]) for r in rows] == [200, 400, 600]
    # SB3 trains once per step after step 200, and after the callback of its step
    assert [int(r["updates"]) for r in rows] == [0, 199, 399]
    betas = [float(r["beta"]) for r in rows]
    assert betas[0] == 1.0 and betas[2] < betas[1] < 1.0  # the learned temperature moves
    assert all(r["alpha"] == "nan" for r in rows)  # SAC has no KL dual: not reported, NaN
    config = json.loads((run / "config.json").read_text())["config"]
    assert (config["peer"], config["algo"], config["seed"]) == ("sb3", "sac", 3)


def test_evaluation_env_is_seeded_as_teac_np_train_seeds_its_own(tmp_path):
    """eval_seed is the seed Trainer gives its evaluation environment (the same episodes
    follow from it), and an SB3 policy is evaluated deterministically, in [−1, 1]^A."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from teac_np.training.config import make_config
    from teac_np.training.loop import Trainer

    trainer = Trainer(make_config("sac", hidden=(8,), seed=5), tmp_path / "ours")
    ours = make_env("Hopper-v5")
    ours.reset(seed=peer_train.eval_seed(5))
    expect = deterministic_returns(trainer.agent, ours, 2)
    again = deterministic_returns(trainer.agent, trainer.eval_env, 2)
    assert again == expect  # eval_seed is the seed of teac-np's own evaluation env
    model = SAC("MlpPolicy", gym.make("Hopper-v5"), policy_kwargs={"net_arch": [8]}, seed=0)
    env_a, env_b = make_env("Hopper-v5"), make_env("Hopper-v5")
    for env in (env_a, env_b):
        env.reset(seed=peer_train.eval_seed(5))
    policy = peer_train.SB3Policy(model)
    assert deterministic_returns(policy, env_a, 2) == deterministic_returns(policy, env_b, 2)
    assert np.all(np.abs(policy.act(env_a.reset()[0])) <= 1.0)


def test_a_directory_holding_a_run_is_refused_in_one_line(tmp_path, capsys):
    run = tmp_path / "r"
    run.mkdir()
    (run / "progress.csv").write_text("step\n")
    assert peer_train.main(["--algo", "sac", "--out", str(run), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--out {run} already holds a run" in err


def test_progress_lines_every_thousand_steps_and_none_without_the_flag(tmp_path, capsys):
    """A sweep reads a peer run's progress from these lines (its step and rate)."""
    class Model:  # what the callback reads of an SB3 model between its steps
        num_timesteps = 0

    for lines, expect in ((True, ["progress step=1000 total=2000", "progress step=2000 "
                                                                  "total=2000"]), (False, [])):
        callback = peer_train.make_callback(tmp_path, None, 10**9, 1, lines=lines)
        callback.model, callback.locals = Model(), {"total_timesteps": 2000, "infos": []}
        callback._on_training_start()
        for step in range(1, 2001):
            callback.model.num_timesteps = callback.num_timesteps = step
            callback._on_step()
        out = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("progress")]
        assert [ln.rsplit(" sps=", 1)[0] for ln in out] == expect


def test_ctrl_c_stops_a_peer_run_with_exit_130_and_one_line(tmp_path, capsys, monkeypatch):
    def interrupted(args, settings):
        raise KeyboardInterrupt

    monkeypatch.setattr(peer_train, "train_peer", interrupted)
    assert peer_train.main(["--algo", "sac", "--out", str(tmp_path / "r"), *SMALL]) == 130
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "stopped before step 600" in err


@pytest.mark.parametrize("second, exits", [("pending", False), ("raised", False),
                                           ("signalled", False), ("signalled", True)])
def test_a_second_ctrl_c_while_the_first_is_reported_ends_the_same_way(tmp_path, capsys,
                                                                      monkeypatch, second,
                                                                      exits):
    """A sweep's driver passes each of its Ctrl-Cs on to the run, so a second one can come
    while the first is handled: exit 130 still, and no traceback. One pending before SIGINT
    is ignored is caught (and the line still printed); while the line is printed SIGINT is
    ignored (a real one does nothing) and a KeyboardInterrupt raised cuts it short; then
    the caller's handler is back, or, in a process that ends with main's code, SIGINT stays
    ignored through the interpreter's exit (torch's exit callbacks)."""
    def interrupted(args, settings):
        raise KeyboardInterrupt

    seen, ignored = [], []

    def pending_then_ignored(handler):
        if second == "pending" and not ignored:
            ignored.append("pending")
            raise KeyboardInterrupt
        return install_sigint(handler)

    def interrupted_print(*words, **kwargs):
        seen.append(signal.getsignal(signal.SIGINT))
        if second == "raised":
            raise KeyboardInterrupt
        if second == "signalled":
            signal.raise_signal(signal.SIGINT)
        builtins.print(*words, **kwargs)

    monkeypatch.setattr(peer_train, "train_peer", interrupted)
    monkeypatch.setattr(peer_train, "install_sigint", pending_then_ignored)
    monkeypatch.setattr(peer_train, "print", interrupted_print, raising=False)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's own
    try:
        code = peer_train.main(["--algo", "sac", "--out", str(tmp_path / "r"), *SMALL],
                               exits=exits)
    except KeyboardInterrupt:
        pytest.fail("the second Ctrl-C escaped main")
    finally:
        after = signal.signal(signal.SIGINT, before)
    err = capsys.readouterr().err
    assert code == 130 and "Traceback" not in err, err
    assert seen == [signal.SIG_IGN]
    assert after is (signal.SIG_IGN if exits else signal.default_int_handler)
    assert ("stopped before step 600" in err) == (second != "raised"), err


@pytest.mark.parametrize("flag, value, words", [
    ("--seed", "-1", "argument --seed: must be in 0..4,294,967,295, got -1"),
    ("--seed", "4294967296", "argument --seed: must be in 0..4,294,967,295"),
    ("--steps", "0", "argument --steps: must be in 1..1,000,000,000,000, got 0"),
])
def test_a_bad_number_is_one_line_naming_its_flag(capsys, flag, value, words):
    with pytest.raises(SystemExit) as exit_info:
        peer_train.main(["--algo", "sac", "--out", "unused", flag, value])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and words in err, err


def test_an_out_that_is_a_file_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert peer_train.main(["--algo", "sac", "--out", str(blocker / "run"), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--out {blocker / 'run'}: cannot make it" in err


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_networks_beyond_this_machines_memory_are_one_line_before_torch_allocates(
        tmp_path, capsys, algo):
    """Sixteen layers of 8,192 units are valid widths that no laptop holds: refused in one
    line naming --net-arch, before a model or a run directory exists.
    Bug caught: torch asked for tens of GiB (a MemoryError traceback, or the machine swaps)."""
    out = tmp_path / "run"
    argv = ["--algo", algo, "--out", str(out), "--net-arch", *["8192"] * 16]
    assert peer_train.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--net-arch:" in err and "GiB" in err, err
    assert not out.exists()
    settings = dict(peer_train.ALGOS[algo])
    peer_train.check_peer_memory(algo, settings, 11, 3, available=2**40)  # its own widths fit
    with pytest.raises(peer_train.PeerError, match="--net-arch: .*more than this machine"):
        peer_train.check_peer_memory(algo, settings, 11, 3, available=2**10)
