"""Our PPO against Stable-Baselines3's, update for update (runs with the ``bench`` extra).

From the same initial weights, the same rollout (collected by our loop on Hopper-v5, with
time-limit truncations in it), the same normaliser state and the same minibatch order, one
epoch of our update and one epoch of SB3's ``PPO.train`` must give the same parameters to
float64 round-off. What had to be matched is listed in ``derivations/ppo_vs_sb3.md``; the
test sets each of those here, and a change on either side fails it.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common import policies as sb3_policies  # noqa: E402
from stable_baselines3.common.running_mean_std import RunningMeanStd  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from teac_np.ppo.losses import gaussian_log_prob  # noqa: E402
from teac_np.ppo.normalize import ObsNormalizer, RewardScaler  # noqa: E402
from teac_np.ppo.normalize import RunningMeanStd as OurRMS  # noqa: E402
from teac_np.ppo.trainer import PPOTrainer  # noqa: E402
from teac_np.training.envs import make_env  # noqa: E402
from teac_np.training.ppo_config import make_ppo_config  # noqa: E402

T, BATCH = 256, 64
TOL = 1e-13  # float64 round-off: the largest gap measured is 1.8e-15 (advantages, returns)


def _collect(tmp_path, config):
    """A rollout of T steps from our loop (no update): the trainer and its data."""
    trainer = PPOTrainer(config, tmp_path / "run")
    for _ in range(T):
        trainer.env_step()
    return trainer


def _sb3_model(config, ent_coef, clip_range_vf):
    import gymnasium as gym

    venv = DummyVecEnv([lambda: gym.make("Hopper-v5")])
    model = sb3.PPO("MlpPolicy", venv, n_steps=T, batch_size=BATCH, n_epochs=1,
                    learning_rate=config.lr, gamma=config.gamma, gae_lambda=config.gae_lambda,
                    clip_range=config.clip_eps, clip_range_vf=clip_range_vf, ent_coef=ent_coef,
                    vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm,
                    normalize_advantage=True, seed=0, device="cpu",
                    policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]},
                                   "activation_fn": torch.nn.Tanh, "log_std_init": 0.0,
                                   "ortho_init": True})
    model.policy.double()  # the optimiser keeps the same Parameter objects
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))  # learn() would set it; train() is called alone
    return model


def _linears(model):
    p = model.policy
    return ([p.mlp_extractor.policy_net[0], p.mlp_extractor.policy_net[2], p.action_net],
            [p.mlp_extractor.value_net[0], p.mlp_extractor.value_net[2], p.value_net])


def _copy_weights(agent, model):
    """Our weights into SB3's policy: a torch Linear's weight is our W transposed."""
    actor_layers, critic_layers = _linears(model)
    with torch.no_grad():
        for net, mods in ((agent.actor, actor_layers), (agent.critic, critic_layers)):
            for i, mod in enumerate(mods):
                mod.weight.copy_(torch.from_numpy(net.params[f"W{i}"].T.copy()))
                mod.bias.copy_(torch.from_numpy(net.params[f"b{i}"].copy()))
        model.policy.log_std.copy_(torch.from_numpy(agent.log_std.copy()))


def _max_param_diff(agent, model):
    actor_layers, critic_layers = _linears(model)
    worst = float(np.max(np.abs(model.policy.log_std.detach().numpy() - agent.log_std)))
    for net, mods in ((agent.actor, actor_layers), (agent.critic, critic_layers)):
        for i, mod in enumerate(mods):
            worst = max(worst, float(np.max(np.abs(mod.weight.detach().numpy().T
                                                   - net.params[f"W{i}"]))),
                        float(np.max(np.abs(mod.bias.detach().numpy() - net.params[f"b{i}"]))))
    return worst


def _fill_sb3_buffer(model, trainer, last_value):
    """Our rollout in SB3's buffer, in float64. SB3 adds γ·V(s') to the reward of a
    truncated step (``collect_rollouts``) and marks the next step as an episode start."""
    ro, buf, gamma = trainer.rollout, model.rollout_buffer, trainer.config.gamma
    truncated = (ro.ended > 0) & (ro.terminated == 0)
    buf.reset()
    buf.observations = ro.obs[:, None, :].copy()
    buf.actions = ro.act[:, None, :].copy()
    buf.rewards = (ro.rew + gamma * ro.boot * truncated)[:, None]
    buf.episode_starts = np.append(0.0, ro.ended[:-1])[:, None]
    buf.values = ro.val[:, None].copy()
    buf.log_probs = ro.logp[:, None].copy()
    buf.advantages = np.zeros((T, 1))
    buf.returns = np.zeros((T, 1))
    buf.pos, buf.full = T, True
    buf.compute_returns_and_advantage(torch.tensor([[last_value]], dtype=torch.float64),
                                      np.array([ro.ended[-1]]))
    return truncated


@pytest.mark.parametrize("value_clip,ent_coef", [("none", 0.0), ("prediction", 0.01)])
def test_ppo_eq7_eq9_eq11_one_epoch_equals_stable_baselines3(tmp_path, monkeypatch,
                                                            value_clip, ent_coef):
    config = make_ppo_config("ppo-sb3", n_steps=T, n_minibatches=T // BATCH, n_epochs=1,
                             max_episode_steps=25, value_clip=value_clip, ent_coef=ent_coef,
                             lr_schedule="constant", total_steps=10 * T)
    trainer = _collect(tmp_path, config)
    agent = trainer.agent
    last_value = float(agent.value(trainer.obs_n)[0])
    # SB3's buffer casts actions to float32 when it draws a minibatch: both sides get
    # the rollout's actions rounded to float32 (the old log π stays the rollout's)
    trainer.rollout.act[...] = trainer.rollout.act.astype(np.float32)
    data = trainer.rollout.advantages(last_value, config.gamma, config.gae_lambda)

    model = _sb3_model(config, ent_coef, 0.2 if value_clip == "prediction" else None)
    _copy_weights(agent, model)
    truncated = _fill_sb3_buffer(model, trainer, last_value)
    assert truncated.any() and trainer.rollout.terminated.any()  # both kinds of ending
    # GAE with both kinds of ending (Eq. 11-12)
    assert np.max(np.abs(model.rollout_buffer.advantages[:, 0] - data["adv"])) < TOL
    assert np.max(np.abs(model.rollout_buffer.returns[:, 0] - data["ret"])) < TOL
    # SB3 casts observations to float32 in preprocess_obs; both run in float64 here
    monkeypatch.setattr(sb3_policies, "preprocess_obs", lambda obs, space, **kw: obs)
    obs_t = torch.from_numpy(data["obs"])
    _, logp_t, _ = model.policy.evaluate_actions(obs_t, torch.from_numpy(data["act"]))
    ours = gaussian_log_prob(data["act"], agent.actor.predict(data["obs"]), agent.log_std)
    assert np.max(np.abs(logp_t.detach().numpy() - ours)) < TOL

    # SB3's buffer draws its order from NumPy's legacy global generator
    order = np.random.RandomState(1234).permutation(T)  # noqa: NPY002
    np.random.seed(1234)  # noqa: NPY002
    model.train()
    info = agent.update(data, None, config.lr, orders=[order])
    assert info["grad_norm"] > config.max_grad_norm  # the clip acted: it is compared too
    diff = _max_param_diff(agent, model)
    print(f"max |ours - SB3| over every parameter after one epoch: {diff:.2e}")
    assert diff < TOL, diff


def test_ppo_running_normalisers_equal_vecnormalize():
    """Observation and reward normalisation against SB3's VecNormalize on the same episodes
    (with truncations), and the running mean/var update against SB3's RunningMeanStd."""
    import gymnasium as gym

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (300, 3))
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5", max_episode_steps=40)]),
                        gamma=0.99, clip_obs=10.0, clip_reward=10.0)
    venv.seed(7)
    theirs = [venv.reset()[0]]
    env = make_env("Hopper-v5", 40)
    obs_norm, rewards = ObsNormalizer(11), RewardScaler(0.99)
    ours = [obs_norm.update(env.reset(seed=7)[0])]
    r_theirs, r_ours = [], []
    for a in actions:
        o, r, _, _ = venv.step(a[None])
        theirs.append(o[0])
        r_theirs.append(float(r[0]))
        o2, r2, term, trunc, _ = env.step(a)
        r_ours.append(rewards(np.float32(r2), term or trunc))  # DummyVecEnv keeps float32
        if term or trunc:
            o2, _ = env.reset()
        ours.append(obs_norm.update(o2))
    # VecNormalize returns float32 observations and rewards; its statistics are float64
    assert np.allclose(theirs, ours, rtol=2e-7, atol=1e-7)
    assert np.allclose(r_theirs, r_ours, rtol=2e-7, atol=1e-7)
    for mine, sb3_rms in ((obs_norm.rms, venv.obs_rms), (rewards.rms, venv.ret_rms)):
        assert np.allclose(sb3_rms.mean, mine.mean, rtol=1e-12, atol=1e-15)
        assert np.allclose(sb3_rms.var, mine.var, rtol=1e-12, atol=0)
        assert sb3_rms.count == pytest.approx(mine.count, rel=1e-15)
    a, b = RunningMeanStd(shape=(2,)), OurRMS((2,))
    for batch in (rng.standard_normal((5, 2)), rng.standard_normal((1, 2)) * 3):
        a.update(batch)
        b.update(batch)
    assert np.allclose(a.mean, b.mean, rtol=1e-14) and np.allclose(a.var, b.var, rtol=1e-14)
