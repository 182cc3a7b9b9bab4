"""PPO's equations, one test each (numbers are the PPO paper's: Eq. 6 the ratio, Eq. 7 the
clipped surrogate, Eq. 9 the value loss and entropy, Eq. 11-12 GAE), its normalisers, its
networks' initialisation, and its place in the gradient-check report."""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.checks import suite
from teac_np.core import nn
from teac_np.ppo import losses as L
from teac_np.ppo.agent import PPOAgent
from teac_np.ppo.normalize import ObsNormalizer, RewardScaler, RunningMeanStd, count_after
from teac_np.ppo.trainer import PPOTrainer
from teac_np.training.checkpoint import CheckpointError
from teac_np.training.ppo_config import make_ppo_config


def test_ppo_eq6_ratio_is_exp_of_the_log_ratio_and_one_at_the_rollout_policy():
    rng = np.random.default_rng(0)
    u, mu = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    ls = np.array([-0.5, 0.1, 0.3])
    old = L.gaussian_log_prob(u, mu, ls)
    assert np.allclose(L.ratio(old, old), 1.0)
    new = L.gaussian_log_prob(u, mu + 0.1, ls)
    direct = np.prod(np.exp(-0.5 * ((u - mu - 0.1) / np.exp(ls)) ** 2)
                     / np.exp(-0.5 * ((u - mu) / np.exp(ls)) ** 2), axis=1)
    assert np.allclose(L.ratio(new, old), direct, rtol=1e-12)


def test_ppo_eq6_gaussian_log_prob_is_the_density_of_a_diagonal_normal():
    from scipy.stats import norm

    rng = np.random.default_rng(1)
    u, mu, ls = rng.standard_normal((4, 2)), rng.standard_normal((4, 2)), np.array([-1.0, 0.4])
    want = norm.logpdf(u, mu, np.exp(ls)).sum(axis=1)
    assert np.allclose(L.gaussian_log_prob(u, mu, ls), want, rtol=1e-12)


@pytest.mark.parametrize("r,adv,grad_flows", [
    (1.5, 1.0, False), (1.5, -1.0, True), (0.5, 1.0, True), (0.5, -1.0, False),
    (1.1, 1.0, True), (0.9, -1.0, True)])
def test_ppo_eq7_clipped_surrogate_value_and_gradient_on_each_side_of_the_clip(r, adv,
                                                                            grad_flows):
    loss, d_r, clipped = L.clipped_surrogate(np.array([r]), np.array([adv]), 0.2)
    assert loss == pytest.approx(-min(r * adv, np.clip(r, 0.8, 1.2) * adv))
    assert d_r[0] == (pytest.approx(-adv) if grad_flows else 0.0)
    assert clipped == float(abs(r - 1) > 0.2)


def test_ppo_eq7_on_the_kink_the_gradient_is_the_inside_one():
    """At r = 1 ± ε both terms are equal; the derivative from inside the interval is taken,
    which is what PyTorch's min (ties split) and clamp (bounds inclusive) give in sum."""
    r = np.array([1.2, 0.8, 1.2, 0.8])
    adv = np.array([1.0, 1.0, -1.0, -1.0])
    _, d_r, clipped = L.clipped_surrogate(r, adv, 0.2)
    assert np.allclose(d_r, -adv / 4)
    assert clipped == 0.0  # |r − 1| = ε is not counted as clipped


def test_ppo_eq7_the_clip_fraction_counts_only_ratios_strictly_outside():
    """With ε = 0.25 the boundaries 1.25 and 0.75 are exact in binary (with ε = 0.2,
    1.2 − 1 rounds below 0.2, and ≥ and > could not be told apart)."""
    r = np.array([1.25, 0.75, 1.3, 0.7, 1.0])
    _, _, clipped = L.clipped_surrogate(r, np.ones(5), 0.25)
    assert clipped == 2 / 5


def test_ppo_eq7_advantages_are_normalised_per_minibatch_with_bessels_correction():
    adv = np.array([1.0, 2.0, 4.0])
    out = L.normalize_advantages(adv)
    assert np.allclose(out, (adv - adv.mean()) / (np.std(adv, ddof=1) + 1e-8))
    assert out.std(ddof=1) == pytest.approx(1.0, rel=1e-7)


def test_ppo_eq9_value_loss_forms():
    v, ret, old = np.array([1.0, 0.0, 2.0]), np.array([0.5, 1.0, 0.0]), np.array([0.5, 0.5, 1.0])
    plain, d_plain = L.value_loss(v, ret, old, "none", 0.2, half=False)
    assert plain == pytest.approx(np.mean((v - ret) ** 2))
    assert np.allclose(d_plain, 2 * (v - ret) / 3)
    half, _ = L.value_loss(v, ret, old, "none", 0.2, half=True)
    assert half == pytest.approx(plain / 2)
    v_c = old + np.clip(v - old, -0.2, 0.2)  # [0.7, 0.3, 1.2]
    pred, d_pred = L.value_loss(v, ret, old, "prediction", 0.2, half=False)
    assert pred == pytest.approx(np.mean((v_c - ret) ** 2))
    assert np.allclose(d_pred, 0.0)  # every prediction moved more than ε: clipped, no gradient
    worst, d_worst = L.value_loss(v, ret, old, "max", 0.2, half=True)
    assert worst == pytest.approx(0.5 * np.mean(np.maximum((v - ret) ** 2, (v_c - ret) ** 2)))
    # sample 0: unclipped error 0.5 > clipped 0.2, gradient flows; sample 1: clipped error
    # 0.7 < 1.0 unclipped, flows; sample 2: clipped 1.2 < 2.0, flows through the unclipped
    assert np.allclose(d_worst, (v - ret) / 3)


def test_ppo_eq9_entropy_of_the_state_independent_gaussian():
    ls = np.array([-0.3, 0.2])
    want = np.sum(0.5 * np.log(2 * np.pi * np.e * np.exp(2 * ls)))
    assert L.gaussian_entropy(ls) == pytest.approx(want)


def _direct_gae(rew, val, nxt, term, ended, gamma, lam):
    """A_t = Σ_l (γλ)^l δ_{t+l} up to the end of t's episode (or the rollout)."""
    T = len(rew)
    delta = [rew[t] + gamma * (1 - term[t]) * nxt[t] - val[t] for t in range(T)]
    out = []
    for t in range(T):
        total, k = 0.0, t
        while k < T:
            total += (gamma * lam) ** (k - t) * delta[k]
            if ended[k]:
                break
            k += 1
        out.append(total)
    return np.array(out)


def test_ppo_eq11_eq12_gae_equals_a_direct_sum_over_small_episodes():
    rng = np.random.default_rng(2)
    T = 9
    rew, val, nxt = rng.standard_normal(T), rng.standard_normal(T), rng.standard_normal(T)
    term = np.array([0, 0, 1, 0, 0, 0, 0, 0, 0], float)  # a termination at 2
    ended = np.array([0, 0, 1, 0, 0, 1, 0, 0, 0], float)  # and a truncation at 5
    adv, ret = L.gae(rew, val, nxt, term, ended, 0.97, 0.9)
    assert np.allclose(adv, _direct_gae(rew, val, nxt, term, ended, 0.97, 0.9), rtol=1e-12)
    assert np.allclose(ret, adv + val)
    assert adv[2] == pytest.approx(rew[2] - val[2])  # termination: no value after it
    assert adv[5] == pytest.approx(rew[5] + 0.97 * nxt[5] - val[5])  # truncation: V(s')
    lam1, _ = L.gae(rew, val, nxt, term, ended, 0.97, 1.0)
    d4, d5 = rew[4] + 0.97 * nxt[4] - val[4], rew[5] + 0.97 * nxt[5] - val[5]
    assert lam1[4] == pytest.approx(d4 + 0.97 * d5)  # the sum stops at the truncation


def test_ppo_eq11_truncation_bootstraps_from_v_of_s_prime_and_termination_does_not(tmp_path):
    """In the loop: a time-limit cut stores V(s') of the last observation and GAE uses it;
    a fall (termination) stores nothing and GAE stops at r − V(s)."""
    config = make_ppo_config(n_steps=256, n_minibatches=4, max_episode_steps=25,
                             total_steps=512)
    trainer = PPOTrainer(config, tmp_path / "run")
    last = {}
    step = trainer.env.step

    def spy(action):
        out = step(action)
        last["obs"] = out[0]  # the observation this step returns, before any reset
        return out

    trainer.env.step = spy
    want = {}
    for t in range(256):
        trainer.env_step()
        if trainer.rollout.ended[t] and not trainer.rollout.terminated[t]:
            want[t] = trainer.agent.value(trainer.agent.obs_norm(last["obs"]))[0]
    ro = trainer.rollout
    truncated = np.flatnonzero((ro.ended > 0) & (ro.terminated == 0))
    terminated = np.flatnonzero(ro.terminated > 0)
    assert truncated.size and terminated.size
    for t in truncated:
        assert ro.boot[t] == want[t] != 0.0
    assert np.all(ro.boot[terminated] == 0.0)
    data = ro.advantages(0.0, config.gamma, config.gae_lambda)
    for t in terminated:
        assert data["adv"][t] == pytest.approx(ro.rew[t] - ro.val[t])
    for t in truncated:
        assert data["adv"][t] == pytest.approx(ro.rew[t] + config.gamma * ro.boot[t] - ro.val[t])


def test_ppo_epoch_kl_is_kl_of_the_policy_before_the_epoch_from_the_one_after():
    """epoch_kl = mean over states of KL(π_before ‖ π_after), the closed form for diagonal
    Gaussians written out here; the update moves the log-std, so the reverse KL differs."""
    config = make_ppo_config(n_steps=64, n_minibatches=2, n_epochs=1, lr=3e-2)
    rng = np.random.default_rng(5)
    agent = PPOAgent(4, 2, config, rng)
    obs, act = rng.standard_normal((64, 4)), rng.standard_normal((64, 2))
    mu_p, ls_p = agent.policy_value(obs)[0], agent.log_std.copy()
    data = {"obs": obs, "act": act, "logp": L.gaussian_log_prob(act, mu_p, ls_p),
            "val": agent.value(obs), "adv": rng.standard_normal(64),
            "ret": rng.standard_normal(64)}
    info = agent.update(data, np.random.default_rng(6), config.lr)
    mu_q, ls_q = agent.policy_value(obs)[0], agent.log_std.copy()

    def kl(mu_a, ls_a, mu_b, ls_b):  # KL(N_a ‖ N_b), summed over the action's dimensions
        return np.mean(np.sum(ls_b - ls_a + (np.exp(2 * ls_a) + (mu_a - mu_b) ** 2)
                              / (2 * np.exp(2 * ls_b)) - 0.5, axis=1))

    forward, reverse = kl(mu_p, ls_p, mu_q, ls_q), kl(mu_q, ls_q, mu_p, ls_p)
    assert abs(forward - reverse) > 1e-3 * forward
    assert info["epoch_kl"] == pytest.approx(forward, rel=1e-10)


def _cut_at(trainer, step, terminated, truncated):
    """Make the environment's step number ``step`` (from 1) end as given; returns a dict
    whose "obs" is the observation the last step returned (before any reset)."""
    seen, env_step = {}, trainer.env.step

    def stepping(action):
        obs, r, term, trunc, info = env_step(action)
        if trainer.t + 1 == step:
            term, trunc = terminated, truncated
        seen["obs"] = obs
        return obs, r, term, trunc, info

    trainer.env.step = stepping
    return seen


@pytest.mark.parametrize("last", ["truncated", "mid-episode"])
def test_ppo_loop_gae_at_the_rollouts_end_and_the_explained_variance(tmp_path, last):
    """The update's advantages against a direct sum (Eq. 11-12) whose values after each step
    are found independently: the next row's V, V(s') of the last observation at a
    truncation (spied at each step), and after the rollout's last step V of the state it
    led to (mid-episode) or of its last observation (a truncation there). The logged
    explained variance is 1 − Var(R − V)/Var(R) of the returns R = A + V."""
    config = make_ppo_config(n_steps=64, n_minibatches=2, n_epochs=1, total_steps=64,
                             eval_every=64, eval_episodes=1, max_episode_steps=15)
    trainer = PPOTrainer(config, tmp_path / "run")
    seen = _cut_at(trainer, 64, False, last == "truncated")
    after, env_step, agent = {}, trainer.env_step, trainer.agent

    def spying():  # V of the state after each step, before the update can change V
        env_step()
        i, ro = trainer.rollout.pos - 1, trainer.rollout
        cut = ro.ended[i] and not ro.terminated[i]
        after[i] = agent.value(agent.obs_norm(seen["obs"]) if cut else trainer.obs_n)[0]

    trainer.env_step = spying
    got, update = {}, agent.update

    def capturing(data, rng, lr, orders=None):
        ro = trainer.rollout
        nxt = np.where(ro.ended > 0, [after[i] for i in range(64)], np.append(ro.val[1:], 0.0))
        nxt[63] = after[63]
        got["want"] = _direct_gae(ro.rew, ro.val, nxt, ro.terminated, ro.ended,
                                  config.gamma, config.gae_lambda)
        got["data"] = {k: np.array(v) for k, v in data.items()}
        return update(data, rng, lr, orders)

    agent.update = capturing
    trainer.run(progress=False)
    ro = trainer.rollout
    assert bool(ro.ended[63]) == (last == "truncated") and not ro.terminated[63]
    assert np.sum((ro.ended > 0) & (ro.terminated == 0)) >= 2
    data = got["data"]
    np.testing.assert_allclose(data["adv"], got["want"], rtol=1e-12, atol=1e-12)
    ret, val = data["adv"] + data["val"], data["val"]
    want_ev = 1.0 - np.var(ret - val) / np.var(ret)
    assert trainer.last_info["explained_variance"] == pytest.approx(want_ev, rel=1e-12)


def test_ppo_loop_resets_the_discounted_return_at_a_truncation(tmp_path):
    """G starts again from 0 after every end of an episode, the time limit's cuts included
    (episodes cut at 15 steps here): the next episode's first scaled reward is r / σ of a
    G that is r alone."""
    config = make_ppo_config(n_steps=256, n_minibatches=4, max_episode_steps=15)
    trainer = PPOTrainer(config, tmp_path / "run")
    cuts = 0
    for _ in range(200):
        trainer.env_step()
        i = trainer.rollout.pos - 1
        if trainer.rollout.ended[i]:
            cuts += not trainer.rollout.terminated[i]
            assert trainer.rewards.ret == 0.0
        else:
            assert trainer.rewards.ret != 0.0
    assert cuts >= 3


def test_ppo_running_normalisers_match_the_statistics_of_every_sample():
    """Chan's merge of batches equals the mean and variance of all samples and the prior
    (1e-4 of a sample with mean 0 and variance 1)."""
    rng = np.random.default_rng(3)
    data = rng.normal(2.0, 3.0, (50, 2))
    rms = RunningMeanStd((2,))
    for chunk in (data[:1], data[1:20], data[20:21], data[21:]):
        rms.update(chunk)
    w = 1e-4
    mean = data.sum(axis=0) / (50 + w)
    second = (np.sum(data**2, axis=0) + w * 1.0) / (50 + w)  # E[x²] with the prior's 0² + 1
    assert rms.count == pytest.approx(50 + w)
    assert np.allclose(rms.mean, mean, rtol=1e-12)
    assert np.allclose(rms.var, second - mean**2, rtol=1e-10)
    norm = ObsNormalizer(2, clip=1.0)
    norm.rms = rms
    assert np.all(np.abs(norm(data * 100)) <= 1.0)


def test_ppo_reward_scaler_divides_by_the_std_of_the_discounted_return():
    scaler = RewardScaler(0.5, clip=1e6)  # no clip here: the first variances are tiny
    rewards = [1.0, 2.0, 3.0]
    out = [scaler(r, ended=(i == 1)) for i, r in enumerate(rewards)]
    returns = [1.0, 2.5, 3.0]  # G ← γG + r, reset after the episode ends at index 1
    rms = RunningMeanStd(())
    for i, g in enumerate(returns):
        rms.update(np.array([g]))
        assert out[i] == pytest.approx(rewards[i] / np.sqrt(rms.var + 1e-8))


def test_ppo_running_normalisers_resume_exactly_and_refuse_bad_state():
    rng = np.random.default_rng(4)
    a, b = RewardScaler(0.99), RewardScaler(0.99)
    for r in rng.standard_normal(7):
        a(r, False)
    b.load_state(a.state("x"), "x")
    assert [a(r, False) for r in (0.3, -1.0)] == [b(r, False) for r in (0.3, -1.0)]
    bad = a.state("x")
    bad["x.count"] = np.array(-1.0)
    with pytest.raises(CheckpointError, match=r"x.count = -1.0 is out of range"):
        b.load_state(bad, "x")
    bad = a.state("x")
    bad["x.var"] = np.array(-0.5)
    with pytest.raises(CheckpointError, match=r"x.var = -0.5 is out of range"):
        b.load_state(bad, "x")


def test_ppo_normaliser_count_after_n_samples_is_the_loops_rounded_sum():
    """``count_after(n)``, which a resume holds a count to, is 1e-4 + 1 + ... + 1 as
    ``update`` rounds it: equal to the loop's own sums, and one more sample is one more
    rounded addition across powers of two (where the sums round)."""
    rms, counts = RunningMeanStd(()), []
    for _ in range(3000):
        rms.update(np.zeros(1))
        counts.append(rms.count)
    assert [count_after(n) for n in range(1, 3001)] == counts
    for k in (11, 20, 33, 45, 52):
        for n in range(2**k - 3, 2**k + 3):
            assert count_after(n) + 1.0 == count_after(n + 1), (k, n)
    assert count_after(0) == 1e-4 and count_after(10**12) - 1e-4 == 10**12


def test_ppo_orthogonal_initialisation_and_gains():
    rng = np.random.default_rng(5)
    agent = PPOAgent(11, 3, make_ppo_config(), rng)
    W0, W2 = agent.actor.params["W0"], agent.actor.params["W2"]  # (11, 64) and (64, 3)
    assert np.allclose(W0 @ W0.T, 2.0 * np.eye(11))  # orthonormal rows times √2
    assert np.allclose(W2.T @ W2, 1e-4 * np.eye(3))  # the policy head's gain 0.01
    Wv = agent.critic.params["W2"]
    assert np.allclose(Wv.T @ Wv, 1.0)
    assert all(np.all(agent.actor.params[f"b{i}"] == 0) for i in range(3))
    assert np.all(agent.log_std == 0.0)
    with pytest.raises(ValueError, match="one gain per layer"):
        nn.orthogonal_init(agent.actor, [1.0], rng)


def test_ppo_learning_rate_schedules():
    from teac_np.ppo.trainer import learning_rate

    cfg = make_ppo_config(total_steps=8192, n_steps=2048)
    assert learning_rate(cfg, 0, 2048) == pytest.approx(3e-4)  # CleanRL: 1 − k/K
    assert learning_rate(cfg, 3, 8192) == pytest.approx(3e-4 / 4)
    sb3 = make_ppo_config("ppo-sb3", total_steps=8192, n_steps=2048)
    assert learning_rate(sb3, 0, 2048) == pytest.approx(3e-4 * 0.75)  # SB3: after the rollout
    assert learning_rate(sb3, 3, 8192) == 0.0


def test_ppo_eq6_to_eq12_checks_are_in_the_gradcheck_report():
    names = [r.name for r in suite.run_all(seed=0)]
    for want in ("PPO ratio d_logp", "PPO clipped surrogate d_ratio", "PPO value loss [max] d_V",
                 "PPO loss d_log_std", "PPO loss d_actor.W0", "PPO loss d_critic.W2",
                 "PPO loss 64x64 d_params (random direction)"):
        assert want in names
    assert all(r.passed for r in suite.run_all(seed=0) if r.name.startswith("PPO"))
