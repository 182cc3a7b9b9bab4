"""The registered gradient checks of PPO: each loss's partial derivatives, and the whole
minibatch loss (Eq. 9) through the policy, its log-std and the value network.

Inputs keep away from the kinks (ratios not within 0.05 of 1 ± ε, value changes not within
0.05 of ±ε), where the one-sided derivatives differ (``derivations/ppo_clip.md``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from teac_np.checks.gradcheck import check_grad, vjp_check
from teac_np.ppo import losses as L
from teac_np.ppo.agent import PPOAgent
from teac_np.training.ppo_config import make_ppo_config

EPS = 0.2


def _away(rng, n, centre, margin=0.05, spread=0.5):
    """n values in centre ± spread, none within ``margin`` of the kinks 1 ± ε (ratios)."""
    x = rng.uniform(centre - spread, centre + spread, n)
    for kink in (1.0 - EPS, 1.0 + EPS):
        close = np.abs(x - kink) < margin
        x[close] = kink + np.sign(x[close] - kink + 1e-12) * margin * 2
    return x


def check_ratio_and_log_prob(rng):
    """Eq. 6: ∂r/∂log π = r; and log N's partials in μ and ℓ."""
    logp, old = rng.normal(-2, 0.3, 6), rng.normal(-2, 0.3, 6)
    g = rng.standard_normal(6)
    u, mu, ls = rng.standard_normal((6, 3)), rng.standard_normal((6, 3)), rng.uniform(-1, 0.5, 3)
    gl = rng.standard_normal(6)
    d_mu, d_ls = L.gaussian_log_prob_grads(u, mu, ls)

    def f_lp():
        return np.sum(L.gaussian_log_prob(u, mu, ls) * gl)

    return [check_grad("PPO ratio d_logp", lambda: np.sum(L.ratio(logp, old) * g), logp,
                       g * L.ratio(logp, old)),
            check_grad("Gaussian log π d_mu", f_lp, mu, d_mu * gl[:, None]),
            check_grad("Gaussian log π d_log_std", f_lp, ls, gl @ d_ls)]


def check_clipped_surrogate(rng):
    """Eq. 7: d L/d r on both sides of both clips (no sample on a kink)."""
    r = _away(rng, 12, 1.0, spread=0.45)
    adv = rng.standard_normal(12)
    _, d_r, _ = L.clipped_surrogate(r, adv, EPS)
    return [check_grad("PPO clipped surrogate d_ratio", lambda: L.clipped_surrogate(r, adv, EPS)[0],
                       r, d_r)]


def check_value_loss(rng):
    """Eq. 9's value loss in its three forms, d L_V / d V."""
    out = []
    for mode in ("none", "prediction", "max"):
        old = rng.standard_normal(10)
        v = old + _away(rng, 10, 0.0, spread=0.5) * 1.0
        for kink in (-EPS, EPS):  # keep V − V_old off ±ε
            close = np.abs(v - old - kink) < 0.05
            v[close] += 0.15
        ret = rng.standard_normal(10)
        _, d_v = L.value_loss(v, ret, old, mode, EPS, half=(mode == "max"))
        out.append(check_grad(f"PPO value loss [{mode}] d_V",
                              lambda mode=mode, v=v, ret=ret, old=old: L.value_loss(
                                  v, ret, old, mode, EPS, half=(mode == "max"))[0], v, d_v))
    return out


def _batch(agent, rng, n):
    """A minibatch whose stored log π differs from the current one (some ratios clipped)."""
    obs = rng.standard_normal((n, agent.obs_dim))
    mu, v = agent.policy_value(obs)
    act = mu + np.exp(agent.log_std) * rng.standard_normal(mu.shape)
    logp = L.gaussian_log_prob(act, mu, agent.log_std)
    ratio = _away(rng, n, 1.0, spread=0.5)
    return {"obs": obs, "act": act, "logp": logp - np.log(ratio), "adv": rng.standard_normal(n),
            "ret": v + rng.standard_normal(n), "val": v + rng.uniform(-0.5, 0.5, n)}


def _agent(rng, hidden, **overrides):
    config = make_ppo_config(hidden=hidden, ent_coef=0.01, dtype="float64", **overrides)
    agent = PPOAgent(3, 2, config, rng)
    for net in (agent.actor, agent.critic):  # non-zero, non-symmetric biases and head
        net.flat[...] += 0.3 * rng.standard_normal(net.flat.shape)
    agent.log_std[...] = rng.uniform(-0.8, 0.3, 2)
    return agent


def check_ppo_loss_chain(rng):
    """The whole minibatch loss (Eq. 9, normalised advantages, CleanRL's clipped value loss)
    against every parameter, element-wise, on a small agent."""
    agent = _agent(rng, (5, 4))
    batch = _batch(agent, rng, 8)
    grad, _ = agent.loss_grad(batch)
    views = SimpleNamespace(actor=agent.actor.named(grad[agent.slices[0]]),
                            critic=agent.critic.named(grad[agent.slices[2]]))

    def f():
        return agent.loss_grad(batch)[1]["loss"]

    out = []
    for part in ("actor", "critic"):
        net = getattr(agent, part)
        for name, p in net.params.items():
            out.append(check_grad(f"PPO loss d_{part}.{name}", f, p, getattr(views, part)[name]))
    out.append(check_grad("PPO loss d_log_std", f, agent.log_std, grad[agent.slices[1]]))
    return out


def check_ppo_loss_full_size(rng):
    """Random-direction check of the whole loss at full size (64x64, SB3's value loss)."""
    agent = PPOAgent(11, 3, make_ppo_config("ppo-sb3", value_clip="prediction", ent_coef=0.01),
                     rng)
    agent.actor.flat[...] += 0.05 * rng.standard_normal(agent.actor.flat.shape)
    batch = _batch(agent, rng, 64)
    grad, _ = agent.loss_grad(batch)
    return [vjp_check("PPO loss 64x64 d_params", lambda: agent.loss_grad(batch)[1]["loss"],
                      agent.flat, grad, rng)]


PPO_CHECKS = [check_ratio_and_log_prob, check_clipped_surrogate, check_value_loss,
              check_ppo_loss_chain, check_ppo_loss_full_size]
