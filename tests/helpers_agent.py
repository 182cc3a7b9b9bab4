"""Shared by the agent tests: a small float64 agent, its batch and noise, captures of the
gradients handed to Adam, and the Eq. 41 / 42 / 45 objectives written out independently of
``teac_np.core.losses`` for finite differences. Their log-densities come from
``helpers_independent`` (not ``teac_np.core.distributions``), so a mistake in the
tanh-Gaussian density cannot cancel between the agent and these objectives."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from helpers_independent import tanh_normal_log_density

from teac_np.checks.gradcheck import check_grad
from teac_np.core.agent import TEACAgent
from teac_np.training.config import VARIANT_PRESETS, make_config

OBS, ACT, N = 3, 2, 8
# The losses are piecewise polynomials of the parameters, so a centred difference with
# h = 1e-4 has a negligible O(h²) error, while at h = 1e-6 round-off (ε·|L|/h ≈ 2e-10)
# swamps gradient elements of size 1e-7. Measured worst errors at h = 1e-4: about 3e-7.
H, TOL = 1e-4, 1e-5


def make_agent(variant="paper", perturb_old=0.1, seed=0, **overrides):
    """A float64 agent with (16, 16) networks and, by default, θ̂ ≠ θ. The objectives here
    are the paper's, so the agent keeps the paper's numerics (Eq. 42 without a ½, the exact
    tanh correction) unless a test overrides them, whatever its variant's preset sets."""
    overrides = {"alpha_init": 0.7, "beta_init": 0.4, **VARIANT_PRESETS[variant],
                 "critic_loss_half": False, "tanh_eps": 0.0, **overrides}
    cfg = make_config(variant, dtype="float64", hidden=(16, 16), **overrides)
    rng = np.random.default_rng(seed)
    agent = TEACAgent(OBS, ACT, cfg, rng)
    agent.old_actor.flat[...] += perturb_old * rng.standard_normal(agent.old_actor.flat.shape)
    return agent


def make_batch(seed=1):
    rng = np.random.default_rng(seed)
    s, s2 = rng.standard_normal((N, OBS)), rng.standard_normal((N, OBS))
    a, r = rng.uniform(-0.9, 0.9, (N, ACT)), rng.standard_normal(N)
    d = np.zeros(N)
    d[[2, 5]] = 1.0
    return s, a, r, s2, d


def noise(seed=2):
    return np.random.default_rng(seed).standard_normal((2 * N, ACT))


def capture(agent):
    """Record (a copy of) the gradient each network optimiser receives."""
    seen = {}
    for name in ("critic", "actor"):
        opt = getattr(agent, f"{name}_opt")

        def step(grad, name=name, inner=opt.step):
            seen[name] = grad.copy()
            inner(grad)

        opt.step = step
    return seen


def snapshot(agent):
    return SimpleNamespace(actor=agent.actor.clone(), old=agent.old_actor.clone(),
                           critic=agent.critic.clone(), target=agent.critic_target.clone(),
                           alpha=agent.alpha, beta=agent.beta)


def run_update(agent, batch=None, xi=None, xi_old=None):
    batch = make_batch() if batch is None else batch
    xi = noise() if xi is None else xi
    snap, seen = snapshot(agent), capture(agent)
    info = agent.update(batch, xi=xi, xi_old=xi_old)
    return SimpleNamespace(snap=snap, seen=seen, info=info, batch=batch, xi=xi)


# --- the losses written out ----------------------------------------------------------


def policy_sample(actor, s, xi):
    """u = μ + σξ, a = tanh u and log π(a|s), the density from ``helpers_independent``."""
    mu, log_std, _ = actor.forward(s)
    u = mu + np.exp(log_std) * xi
    return u, np.tanh(u), tanh_normal_log_density(u, mu, log_std)


def old_logp_at(old, s, u):
    mu, log_std, _ = old.forward(s)
    return tanh_normal_log_density(u, mu, log_std)


def twin_min(critic, s, a):
    q = critic.forward(s, a)[0]
    return np.minimum(q[0], q[1])


def target_y(snap, run, cfg, alpha, beta, target=None, independent_old=None):
    """Eq. 40-41: y = r + γ(1−d)(min Q̄(s',a') − (α+β) log π_θ(a'|s') + α log π_θ̂(a'|s'))."""
    s, a, r, s2, d = run.batch
    u2, a2, logp2 = policy_sample(snap.actor, s2, run.xi[N:])
    if independent_old is None:
        logp_old2 = old_logp_at(snap.old, s2, u2)
    else:
        logp_old2 = policy_sample(snap.old, s2, independent_old[N:])[2]
    q_targ = twin_min(snap.target if target is None else target, s2, a2)
    return r + cfg.gamma * (1 - d) * (q_targ - (alpha + beta) * logp2 + alpha * logp_old2)


def critic_objective(critic, s, a, y):
    """Eq. 42: Σ_j mean_i (Q_φj(s_i, a_i) − y_i)²."""
    q = critic.forward(s, a)[0]
    return float(np.sum(np.mean((q - y) ** 2, axis=1)))


def actor_objective(actor, old, critic, s, xi, alpha, beta, old_term=True):
    """Eq. 45: mean((α+β) log π_θ(ã|s) − α log π_θ̂(ã|s) − min Q(s, ã)), ã = f_θ(ξ; s)."""
    u, a_pi, logp = policy_sample(actor, s, xi)
    old_part = alpha * old_logp_at(old, s, u) if old_term else 0.0
    return float(np.mean((alpha + beta) * logp - old_part - twin_min(critic, s, a_pi)))


def fd_critic_check(run, y, critic=None, tol=TOL):
    c = (run.snap.critic if critic is None else critic).clone()
    s, a = run.batch[:2]
    return check_grad("critic gradient", lambda: critic_objective(c, s, a, y), c.flat,
                      run.seen["critic"], tol, H)


def fd_actor_check(run, critic, alpha, beta, old_term=True, tol=TOL):
    actor, s = run.snap.actor.clone(), run.batch[0]
    return check_grad("actor gradient", lambda: actor_objective(
        actor, run.snap.old, critic, s, run.xi[:N], alpha, beta, old_term), actor.flat,
        run.seen["actor"], tol, H)


# --- Eq. 40-46: the gradients and the order of Algorithm 1 -----------------------------
