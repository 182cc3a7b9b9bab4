"""The policy, the critics and their densities written a second time, for the agent tests.

Nothing here calls ``teac_np.core``: the networks are evaluated from their flat parameter
arrays (``agent.actor.flat``, ``agent.critic.flat``) by a plain loop over the layers, and
the tanh-Gaussian density and the Gaussian KL are spelled out directly. A test that
compares the agent against these functions therefore does not share a mistake with
``teac_np.core.distributions``.

Flat layout (``MLP.layout_views``): layer i is one row-major block of shape (I + 1, O),
the first I rows its weights and the last row its bias; an ensemble of K members stores
(K, I + 1, O) per layer. The actor's head has width 2A, the means first.
"""

from __future__ import annotations

import numpy as np

LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)
CLIP = 1e-300  # the smallest argument the log below is given


def relu_net(flat, sizes, x, members=None):
    """Apply the ReLU network stored in ``flat``; x: (B, I) -> (B, O), or (K, B, O)."""
    pos, h = 0, x
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        shape = (fan_in + 1, fan_out) if members is None else (members, fan_in + 1, fan_out)
        count = int(np.prod(shape))
        block = np.asarray(flat[pos : pos + count]).reshape(shape)
        pos += count
        weight, bias = block[..., :fan_in, :], block[..., fan_in:, :]
        h = h @ weight + bias
        if i < len(sizes) - 2:
            h = np.where(h > 0.0, h, 0.0)
    assert pos == flat.size, "the flat array is not the layout these sizes describe"
    return h


def actor_heads(flat, config, obs_dim, act_dim, s):
    """The actor's mean and its log-std before the clamp, each (B, A)."""
    out = relu_net(flat, (obs_dim, *config.hidden, 2 * act_dim), s)
    return out[:, :act_dim], out[:, act_dim:]


def actor_gaussian(flat, config, obs_dim, act_dim, s):
    """μ and the clamped log-std ℓ = clip(raw, log_std_min, log_std_max), each (B, A)."""
    mu, raw = actor_heads(flat, config, obs_dim, act_dim, s)
    return mu, np.clip(raw, config.log_std_min, config.log_std_max)


def twin_q(flat, config, obs_dim, act_dim, s, a):
    """Both critics on [s, a]: (2, B)."""
    sizes = (obs_dim + act_dim, *config.hidden, 1)
    return relu_net(flat, sizes, np.concatenate([s, a], axis=1), members=2)[..., 0]


def normal_log_density(u, mu, log_std):
    """Σ_j log N(u_j; μ_j, σ_j²), written from the formula. (B, A) -> (B,)."""
    sigma = np.exp(log_std)
    return np.sum(-((u - mu) ** 2) / (2.0 * sigma**2) - np.log(sigma) - LOG_SQRT_2PI, axis=-1)


def tanh_normal_log_density(u, mu, log_std):
    """log π(tanh u) = log N(u; μ, σ²) − Σ_j log(1 − tanh² u_j), the log clipped below.

    The change of variables a = tanh u divides the density by |da/du| = 1 − tanh² u.
    """
    jacobian = 1.0 - np.tanh(u) ** 2
    return normal_log_density(u, mu, log_std) - np.sum(np.log(np.maximum(jacobian, CLIP)),
                                                       axis=-1)


def kl_normal(mu_p, log_std_p, mu_q, log_std_q):
    """KL(p ‖ q) of diagonal Gaussians, Σ_j [log(σ_q/σ_p) + (σ_p² + (μ_p − μ_q)²)/(2σ_q²) − ½]."""
    var_p, var_q = np.exp(2.0 * log_std_p), np.exp(2.0 * log_std_q)
    per_dim = np.log(np.sqrt(var_q / var_p)) + (var_p + (mu_p - mu_q) ** 2) / (2.0 * var_q)
    return np.sum(per_dim - 0.5, axis=-1)


def policy_logps(agent, actor_flat, old_flat, s, xi):
    """At ã = tanh(μ + σξ) of the actor ``actor_flat``: (u, ã, log π_θ(ã|s), log π_θ̂(ã|s))."""
    cfg, dims = agent.config, (agent.obs_dim, agent.act_dim)
    mu, log_std = actor_gaussian(actor_flat, cfg, *dims, s)
    mu_old, log_std_old = actor_gaussian(old_flat, cfg, *dims, s)
    u = mu + np.exp(log_std) * xi
    return (u, np.tanh(u), tanh_normal_log_density(u, mu, log_std),
            tanh_normal_log_density(u, mu_old, log_std_old))
