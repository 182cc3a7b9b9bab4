"""The ``sac`` variant equals Stable-Baselines3's SAC, update for update and step for step.

Needs the bench extra (``pip install -e ".[bench]"``); skips with one line without it.
The update check is :mod:`teac_np.bench.sb3_sac` (same weights, minibatches and noise, in
float64); the schedule check runs both training loops and records when they act randomly,
when they act from the policy and when they update.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch", reason="the bench extra is not installed (torch)")
pytest.importorskip("stable_baselines3", reason="the bench extra is not installed (SB3)")

from teac_np.bench import sb3_sac  # noqa: E402
from teac_np.training.config import make_config  # noqa: E402
from teac_np.training.loop import Trainer  # noqa: E402

ROUND_OFF = 1e-13  # float64: measured 5.6e-16 at worst after 100 updates


def test_eq40_to_49_sac_equals_sb3_after_1_and_100_updates():
    """`--variant sac` alone, with no option set, carries SB3's two numerical choices.
    Bug caught: a sac preset without critic_loss_half or tanh_eps."""
    diffs = sb3_sac.run(100, checkpoints=(1, 100))
    for count, per_net in diffs.items():
        for net, diff in per_net.items():
            assert diff < ROUND_OFF, f"{net} differs by {diff:.2e} after {count} updates"


def test_eq40_to_49_sac_equals_sb3_with_the_log_std_on_both_clamps():
    """With the log-std head's bias at −30, +5 and 0, one action dimension sits below the
    clamp's −20, one above its 2 and one inside, through all 100 updates; the two agree to
    1e-7, so the clamp's bounds and its zero gradient where it acts are SB3's.
    The bound is not ROUND_OFF: at σ = e^−20 the two actor gradients part by about 1e-8 of
    their size at the first update (measured; the source inside torch's float64 arithmetic
    not traced), and the actors by 2.7e-9 after 100 updates. A bound of −3 or 1 in place of
    SB3's, or a gradient that passes the clamp, parts them by 2e-3 after one update.
    Bug caught: another bound, or a gradient through a clamped log-std (untrained networks
    never reach the clamp, so the check above cannot see either)."""
    import torch

    bias = (-30.0, 5.0, 0.0)
    diffs = sb3_sac.run(100, checkpoints=(1, 100), log_std_bias=bias)
    for count, per_net in diffs.items():
        for net, diff in per_net.items():
            assert diff < 1e-7, f"{net} differs by {diff:.2e} after {count} updates"
    with sb3_sac.float64_torch():  # the clamp acts: SB3's raw log-std outside [-20, 2]
        model, _ = sb3_sac.build(log_std_bias=bias)
        s = torch.as_tensor(np.random.default_rng(0).standard_normal((64, sb3_sac.OBS_DIM)))
        raw = model.actor.log_std(model.actor.latent_pi(s)).detach().numpy()
    assert (raw[:, 0] < -20).all() and (raw[:, 1] > 2).all() and (abs(raw[:, 2]) < 2).all()


def test_random_phase_actions_are_uniform_on_the_action_box_as_sb3s(tmp_path):
    """Before learning starts both draw each action uniformly on Hopper's box [−1, 1]³
    (SB3 from the action space, ours from the action stream) and store it in [−1, 1]: the
    stored actions of 3,000 random steps of each pass a Kolmogorov–Smirnov test against
    U(−1, 1) in every dimension, and reach within 0.01 of both ends.
    Bug caught: a narrower or shifted random phase (e.g. U(−0.5, 0.5)), or a stored action
    on another scale than the policy's."""
    import gymnasium as gym
    from scipy import stats
    from stable_baselines3 import SAC

    total = 3000
    model = SAC("MlpPolicy", gym.make("Hopper-v5"), learning_starts=total + 1,
                buffer_size=total, seed=0, policy_kwargs={"net_arch": [8]}, device="cpu")
    model.learn(total)
    cfg = make_config("sac", hidden=(8,), batch_size=16, total_steps=total,
                      eval_every=10**6, buffer_size=total)
    ours = Trainer(cfg, tmp_path / "run").run(progress=False).buffer.act[:total]
    for name, acts in (("SB3", model.replay_buffer.actions[:total, 0]), ("teac-np", ours)):
        for j in range(acts.shape[1]):
            a = acts[:, j].astype(np.float64)
            assert stats.kstest(a, stats.uniform(-1, 2).cdf).pvalue > 1e-3, (name, j)
            assert a.min() < -0.99 and a.max() > 0.99 and np.abs(a).max() <= 1, (name, j)


@pytest.mark.parametrize("ours", [{"critic_loss_half": False, "tanh_eps": 1e-6},
                                  {"critic_loss_half": True, "tanh_eps": 0.0}],
                         ids=["no-half", "exact-tanh"])
def test_each_sb3_choice_is_needed_for_equality(ours):
    """With one of SB3's choices left at ours, the critics part after one update: the
    options are what makes the check above exact, not a check too loose to notice."""
    diffs = sb3_sac.run(1, checkpoints=(1,), **ours)[1]
    assert diffs["critic"] > 1e-9, diffs


def _sb3_schedule(total, learning_starts):
    """When SB3's SAC acts from its policy and when it trains, by ``num_timesteps``."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Hopper-v5"), learning_starts=learning_starts,
                train_freq=1, gradient_steps=1, batch_size=16, buffer_size=total, seed=0,
                policy_kwargs={"net_arch": [8]}, device="cpu")
    policy_steps, update_steps = [], []
    predict = model.predict

    def record_predict(obs, *args, **kwargs):
        policy_steps.append(model.num_timesteps)
        return predict(obs, *args, **kwargs)

    def record_train(gradient_steps, batch_size):
        update_steps.extend([model.num_timesteps] * gradient_steps)

    model.predict, model.train = record_predict, record_train
    model.learn(total)
    return policy_steps, update_steps


def _our_schedule(total, learning_starts, tmp_path):
    """The same, for teac-np's loop with SB3's schedule set by flags."""
    cfg = make_config("sac", hidden=(8,), batch_size=16, buffer_size=total, total_steps=total,
                      eval_every=total, eval_episodes=1, start_steps=learning_starts,
                      update_after=learning_starts + 1, update_every=1, updates_per_step=1.0)
    trainer = Trainer(cfg, tmp_path / "run")
    policy_steps, update_steps = [], []
    act, update = trainer.agent.act, trainer.agent.update

    def record_act(obs, deterministic=False):
        if not deterministic:  # evaluation acts deterministically
            policy_steps.append(trainer.t)
        return act(obs, deterministic)

    def record_update(batch, *args, **kwargs):
        update_steps.append(trainer.t)
        return update(batch, *args, **kwargs)

    trainer.agent.act, trainer.agent.update = record_act, record_update
    trainer.run(progress=False)
    return policy_steps, update_steps


def test_sb3_schedule_by_flags_matches_sb3_learn(tmp_path):
    """SB3's learning_starts=L, train_freq=1, gradient_steps=1 is ``--start-steps L
    --update-after L+1 --update-every 1``: the same steps are random, the same steps act
    from the policy, and the updates come after the same environment steps."""
    total, starts = 300, 100
    sb3_policy, sb3_updates = _sb3_schedule(total, starts)
    our_policy, our_updates = _our_schedule(total, starts, tmp_path)
    assert our_policy == sb3_policy and our_policy[0] == starts
    assert our_updates == sb3_updates
    assert len(our_updates) == total - starts and our_updates[0] == starts + 1
    np.testing.assert_array_equal(np.diff(our_updates), 1)



def test_time_limit_truncation_is_stored_as_sb3_stores_it(tmp_path):
    """A time-limit cut bootstraps in both: the done flag SB3's buffer hands to its update,
    dones · (1 − timeouts), is 0 at a truncation, as ours is; and both store the episode's
    final observation as s', not the next episode's first."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    total, limit = 35, 10  # random actions only; cuts after steps 10, 20 and 30
    cuts = np.arange(limit - 1, total - 1, limit)  # buffer rows of the cut transitions
    model = SAC("MlpPolicy", gym.make("Hopper-v5", max_episode_steps=limit),
                learning_starts=total + 1, buffer_size=total, seed=0, device="cpu")
    model.learn(total)
    buf = model.replay_buffer
    sb3 = {"done": buf.dones[:total, 0] * (1 - buf.timeouts[:total, 0]),
           "obs": buf.observations[:total, 0], "next_obs": buf.next_observations[:total, 0]}
    assert np.array_equal(np.flatnonzero(buf.timeouts[:total, 0]), cuts), "SB3 saw the cuts"
    cfg = make_config("sac", hidden=(8,), batch_size=16, total_steps=total, eval_every=10**6,
                      buffer_size=total, max_episode_steps=limit)
    b = Trainer(cfg, tmp_path / "run").run(progress=False).buffer
    ours = {"done": b.done[:total], "obs": b.obs[:total], "next_obs": b.next_obs[:total]}
    for name, stored in (("SB3", sb3), ("teac-np", ours)):
        assert not stored["done"].any(), f"{name}: a transition was stored as terminal"
        for i in cuts:  # s' of the cut is the last observation, then the env was reset
            assert not np.array_equal(stored["next_obs"][i], stored["obs"][i + 1]), (name, i)
            np.testing.assert_array_equal(stored["next_obs"][i - 1], stored["obs"][i])
