"""The training loop on real MuJoCo (Hopper-v5): run files, exact resume, seeding, NaN stops.

Every run here is the tiny run of ``helpers_train`` (under a second each).
"""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest
from helpers_train import (
    TINY,
    assert_same_state,
    progress_numbers,
    progress_rows,
    run_tiny,
    tiny_config,
)

from teac_np import __version__, cli
from teac_np.training import checkpoint, provenance
from teac_np.training import loop as train
from teac_np.training.config import make_config
from teac_np.training.envs import EnvError
from teac_np.training.loop import Trainer, TrainingError
from teac_np.training.progress import CSV_COLUMNS


def test_smoke_run_writes_config_progress_and_checkpoint(tmp_path):
    trainer = run_tiny(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["teac_np_version"] == __version__
    assert saved["config"] == trainer.config.to_dict()
    assert saved["config"]["eta"] is None and saved["config"]["gamma"] == 0.99  # resolved
    env = saved["environments"][0]
    assert len(saved["environments"]) == 1 and env == provenance.environment()
    assert env["numpy"] == np.__version__ and env["mujoco"] and env["gymnasium"]
    # NumPy's SIMD dispatch is recorded (its AVX-512 and AVX2 kernels give runs that part):
    # the targets this CPU runs, not every target NumPy was built with
    import platform

    from numpy._core._multiarray_umath import __cpu_features__
    assert all(__cpu_features__[target] for target in env["numpy_simd"].split())
    if platform.machine() in ("x86_64", "AMD64"):  # NumPy 2 dispatches beyond x86-64-v2
        assert env["numpy_simd"], "no SIMD target recorded on an x86-64 CPU"
    rows = progress_rows(tmp_path)
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [int(r["step"]) for r in rows] == [300, 600]
    assert [int(r["updates"]) for r in rows] == [150, 450]
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows)
    arrays, meta = checkpoint.load(tmp_path / "checkpoint.npz")
    assert int(arrays["loop.counters"][0]) == 600
    assert meta["env"] == "Hopper-v5" and meta["obs_dim"] == 11 and meta["act_dim"] == 3
    assert meta["exact_episode"] is True
    assert not (tmp_path / "checkpoint.npz.tmp").exists()


def _raise_sigint_after(trainer, k):
    """Press Ctrl-C (a real SIGINT to this process) right after environment step ``k``."""
    step = trainer._env_step

    def wrapped():
        step()
        if trainer.t + 1 == k:
            assert signal.getsignal(signal.SIGINT) == trainer._on_sigint
            signal.raise_signal(signal.SIGINT)
            assert trainer._stop

    trainer._env_step = wrapped


RESUME_CASES = {
    # name: (total_steps of the first half, Ctrl-C after this step or None, config overrides)
    "eval-boundary": (300, None, {}),
    "mid-episode": (450, None, {}),
    "ctrl-c": (600, 410, {}),
    "eval-between-update-blocks": (420, None, {"update_every": 100, "eval_every": 150}),
}


@pytest.mark.parametrize("case", list(RESUME_CASES))
def test_resume_is_bit_exact(tmp_path, case):
    """N steps straight == N/2 steps, save, resume, N/2 more: every array and CSV number."""
    first, ctrl_c, overrides = RESUME_CASES[case]
    straight = run_tiny(tmp_path / "straight", **overrides)
    half = Trainer(tiny_config(**{**overrides, "total_steps": first}), tmp_path / "split")
    if ctrl_c is not None:
        _raise_sigint_after(half, ctrl_c)
    half.run(progress=False)
    stop = ctrl_c or first
    assert half.t == stop
    if stop % TINY["eval_every"]:
        assert half.ep_len > 0, "the stop should land inside an episode"
    _, meta = checkpoint.load(tmp_path / "split" / "checkpoint.npz")
    assert meta["exact_episode"] is True

    resumed = train.resume(tmp_path / "split", total_steps=TINY["total_steps"])
    assert resumed.t == stop
    resumed.run(progress=False)
    assert resumed.t == straight.t == TINY["total_steps"]
    assert_same_state(straight, resumed)
    split_config = json.loads((tmp_path / "split" / "config.json").read_text())
    assert split_config["environments"] == [provenance.environment()]  # kept, not repeated
    a, b = progress_numbers(tmp_path / "straight"), progress_numbers(tmp_path / "split")
    assert a.shape == b.shape
    mismatch = np.argwhere(~((a == b) | (np.isnan(a) & np.isnan(b))))
    names = [c for c in CSV_COLUMNS if c != "wall_time"]
    assert mismatch.size == 0, (f"progress.csv differs at (row, column) "
                                f"{[(int(i), names[j]) for i, j in mismatch]}")


def test_same_seed_same_numbers_other_seed_differs(tmp_path):
    run_tiny(tmp_path / "a", seed=3)
    run_tiny(tmp_path / "b", seed=3)
    run_tiny(tmp_path / "c", seed=4)
    a, b, c = (progress_numbers(tmp_path / name) for name in "abc")
    np.testing.assert_array_equal(a, b)
    assert a.shape == c.shape
    assert not np.array_equal(a[:, 1:], c[:, 1:])  # column 0 is the step


def _poison_updates(trainer, after, poison):
    """Call ``poison(info)`` on every update once ``n_updates`` exceeds ``after``."""
    update = trainer.agent.update

    def wrapped(batch):
        info = update(batch)
        return poison(info) if trainer.agent.n_updates > after else info

    trainer.agent.update = wrapped


def _scripted_kl(trainer):
    """Batch KLs by update number: 10τ on the first block after each evaluation, exactly τ
    (not above it) on updates 201-250, 100τ at update 220, 0 otherwise; critic losses of
    n/1000 at update n, but 7 at update 120 and 9 at update 230. TINY updates 150 times
    before the evaluation at step 300 and 300 times more before 600."""
    tau = trainer.config.tau

    def script(info):
        n = trainer.agent.n_updates
        kl = 10 * tau if n <= 50 or 151 <= n <= 200 else tau if 201 <= n <= 250 else 0.0
        loss = {120: 7.0, 230: 9.0}.get(n, n / 1000)
        return {**info, "kl_exact": 100 * tau if n == 220 else kl, "critic_loss": loss}

    _poison_updates(trainer, 0, script)


@pytest.mark.parametrize("stop", [None, 410])
def test_kl_over_tau_and_the_maxima_count_every_update_since_the_last_evaluation(tmp_path, stop):
    # stop=410: Ctrl-C after update 250 (the blocks at steps 350 and 400), then resume; the
    # counts of updates 151-250 must survive in the checkpoint
    trainer = Trainer(tiny_config(), tmp_path)
    tau = trainer.config.tau
    _scripted_kl(trainer)
    if stop is not None:
        _raise_sigint_after(trainer, stop)
        trainer.run(progress=False)
        assert trainer.t == stop and trainer.agent.n_updates == 250
        trainer = train.resume(tmp_path)
        _scripted_kl(trainer)
    trainer.run(progress=False)
    rows = progress_rows(tmp_path)
    assert [float(r["kl_over_tau"]) for r in rows] == [50 / 150, 51 / 300]
    assert [float(r["kl_exact_max"]) for r in rows] == [10 * tau, 100 * tau]
    assert [float(r["critic_loss_max"]) for r in rows] == [7.0, 9.0]


def test_a_run_stopped_before_its_first_evaluation_resumes(tmp_path):
    # before the first evaluation the last evaluation's return is NaN, and the checkpoint
    # holds it: resume must accept that NaN (and only there)
    trainer = Trainer(tiny_config(), tmp_path)
    _raise_sigint_after(trainer, 120)
    trainer.run(progress=False)
    assert trainer.t == 120 and not (tmp_path / "progress.csv").exists()
    resumed = train.resume(tmp_path)
    resumed.run(progress=False)
    assert resumed.t == resumed.config.total_steps and progress_rows(tmp_path)


def _assert_last_good_checkpoint(run_dir, step=300, updates=150):
    arrays, _ = checkpoint.load(run_dir / "checkpoint.npz")
    assert int(arrays["loop.counters"][0]) == step
    assert [int(r["step"]) for r in progress_rows(run_dir)] == [step]
    resumed = train.resume(run_dir)
    assert (resumed.t, resumed.agent.n_updates) == (step, updates)
    assert np.all(np.isfinite(resumed.agent.critic.flat))
    resumed.run(progress=False)
    assert resumed.t == TINY["total_steps"]


def test_nan_loss_stops_with_training_error_naming_quantity_and_step(tmp_path):
    trainer = Trainer(tiny_config(), tmp_path)
    # Updates 1-150 happen by the evaluation at step 300; update 151 is in the block at 350.
    _poison_updates(trainer, 150, lambda info: {**info, "critic_loss": float("nan")})
    with pytest.raises(TrainingError, match=r"critic_loss became nan at step 350 \(update 151\)"):
        trainer.run(progress=False)
    _assert_last_good_checkpoint(tmp_path)


def test_nan_in_parameters_stops_with_training_error(tmp_path):
    trainer = Trainer(tiny_config(), tmp_path)

    def corrupt_on_last_update_of_block(info):
        if trainer.agent.n_updates == 200:  # the 50th update of the block at step 350
            trainer.agent.critic.flat[0] = np.nan
        return info

    _poison_updates(trainer, 150, corrupt_on_last_update_of_block)
    with pytest.raises(TrainingError, match=r"critic parameters hold NaN or inf at step 350"):
        trainer.run(progress=False)
    _assert_last_good_checkpoint(tmp_path)


def _record_steps(env, log):
    step = env.step

    def wrapped(action):
        out = step(action)
        log.append((out[0].copy(), bool(out[2]), bool(out[3])))
        return out

    env.step = wrapped


def test_eq41_time_limit_cuts_bootstrap_and_terminations_do_not(tmp_path):
    """The buffer's d is ``terminated``: a time-limit cut keeps (1 − d) = 1 in Eq. 41."""
    trainer = Trainer(tiny_config(max_episode_steps=20), tmp_path)
    log = []
    _record_steps(trainer.env, log)
    trainer.run(progress=False)
    n = TINY["total_steps"]
    assert len(log) == n == trainer.buffer.size
    obs2 = np.array([o for o, _, _ in log], dtype=np.float32)
    terminated = np.array([t for _, t, _ in log])
    cut = np.array([tr and not t for _, t, tr in log])
    assert terminated.sum() > 0 and cut.sum() > 0, "need both kinds of episode end"
    done = trainer.buffer.done[:n]
    np.testing.assert_array_equal(done[terminated], 1.0)
    np.testing.assert_array_equal(done[cut], 0.0)
    np.testing.assert_array_equal(done, terminated.astype(np.float32))
    # s' of the last transition is the real last observation, not the next episode's start.
    np.testing.assert_array_equal(trainer.buffer.next_obs[:n], obs2)
    ends = np.flatnonzero(terminated | cut)[:-1]
    assert not np.array_equal(trainer.buffer.obs[ends + 1], obs2[ends])


def test_pendulum_trains_and_resume_restarts_the_episode(tmp_path):
    """Not MuJoCo: no simulator state is saved, so the episode in progress restarts."""
    half = run_tiny(tmp_path, env="Pendulum-v1", total_steps=450)
    assert half.ep_len == 50  # Pendulum's episodes are 200 steps: the stop is mid-episode
    _, meta = checkpoint.load(tmp_path / "checkpoint.npz")
    assert meta["exact_episode"] is False and meta["obs_dim"] == 3
    resumed = train.resume(tmp_path, total_steps=600)
    assert (resumed.t, resumed.ep_len, resumed.ep_return) == (450, 0, 0.0)
    resumed.run(progress=False)
    assert resumed.t == 600
    assert [int(r["step"]) for r in progress_rows(tmp_path)] == [300, 600]


@pytest.mark.parametrize("env_id, message", [
    ("NoSuchEnv-v0", "cannot make environment 'NoSuchEnv-v0'"),
    ("CartPole-v1", r"Discrete action space; TEAC needs a continuous \(Box\) action space"),
])
def test_unusable_environment_is_refused_before_any_file(tmp_path, env_id, message):
    with pytest.raises(EnvError, match=message):
        train.train(tiny_config(env=env_id), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_an_unusable_environment_for_ppo_names_ppo(tmp_path, capsys):
    assert cli.main(["train", "--algo", "ppo", "--env", "CartPole-v1", "--out",
                     str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Discrete action space; PPO needs a continuous (Box) " \
        "action space" in err, err
    assert not (tmp_path / "run").exists()


def test_train_refuses_a_directory_holding_a_run(tmp_path):
    run_tiny(tmp_path, total_steps=300)
    with pytest.raises(FileExistsError, match="--resume"):
        train.train(tiny_config(), tmp_path, progress=False)


def test_module_colon_env_id_form_is_accepted_and_a_missing_module_refused(tmp_path):
    from teac_np.training.envs import make_env

    env = make_env("gymnasium.envs.mujoco:Hopper-v5")
    assert env.spec.id == "Hopper-v5"
    env.close()
    with pytest.raises(EnvError, match="nosuchmodule"):
        train.train(tiny_config(env="nosuchmodule:Foo-v0"), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_cut_is_terminal_stores_the_time_limit_cuts_as_terminals_and_nothing_else(tmp_path):
    """`cut_is_terminal` marks each transition that a time-limit cut ends as terminal, so the
    target takes no bootstrap there, and leaves every other row as the default stores it: the
    terminations stay terminal, the cuts' s' stays the episode's last observation.
    Bug caught: the flag ignored, or applied to every transition, or to the terminations only."""
    total, limit = 150, 20  # uniform random actions, no update: Hopper falls or is cut
    buffers = {}
    for flag in (False, True):
        cfg = make_config("sac", hidden=(8,), batch_size=16, total_steps=total,
                                eval_every=10**6, buffer_size=total, max_episode_steps=limit,
                                cut_is_terminal=flag)
        buffers[flag] = Trainer(cfg, tmp_path / str(flag)).run(progress=False).buffer
    bootstrap, cut_terminal = buffers[False], buffers[True]
    for name in ("obs", "act", "rew", "next_obs"):
        np.testing.assert_array_equal(getattr(cut_terminal, name)[:total],
                                      getattr(bootstrap, name)[:total], err_msg=name)
    ends = np.flatnonzero(np.any(bootstrap.next_obs[:total - 1] != bootstrap.obs[1:total], axis=1))
    terminations = np.flatnonzero(bootstrap.done[:total])
    cuts = np.setdiff1d(ends, terminations)
    assert len(cuts) >= 2 and len(terminations) >= 1, (cuts, terminations)  # both endings occur
    starts = np.concatenate([[0], ends + 1])
    assert all(c - starts[starts <= c].max() + 1 == limit for c in cuts)  # each cut at the limit
    np.testing.assert_array_equal(np.flatnonzero(cut_terminal.done[:total]),
                                  np.union1d(terminations, cuts))
