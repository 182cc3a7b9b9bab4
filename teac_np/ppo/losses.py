"""PPO's equations, one pure function each, with their gradients (Schulman et al., 2017;
GAE: Schulman et al., 2016). Numbers are the PPO paper's: Eq. 6 the probability ratio,
Eq. 7 the clipped surrogate, Eq. 9 the combined loss (value loss and entropy bonus),
Eq. 11-12 GAE. Derivations: ``derivations/ppo_clip.md``, ``derivations/gae.md``,
``derivations/ppo_value_loss.md``.

Shapes: ``B`` minibatch, ``T`` rollout steps, ``A`` action dimensions. Losses are
minimised (the surrogate's sign is flipped).
"""

from __future__ import annotations

import numpy as np

LOG_2PI = float(np.log(2.0 * np.pi))
ADV_EPS = 1e-8


def gaussian_log_prob(u, mu, log_std):
    """log N(u; μ, diag σ²) summed over the action: (B, A) -> (B,). log_std (A,) or (B, A)."""
    z = (u - mu) * np.exp(-log_std)
    return np.sum(-0.5 * z * z - log_std, axis=-1) - 0.5 * LOG_2PI * u.shape[-1]


def gaussian_log_prob_grads(u, mu, log_std):
    """∂ log N / ∂μ = z/σ and ∂ log N / ∂ℓ = z² − 1, z = (u − μ)/σ: each (B, A)."""
    inv_std = np.exp(-log_std)
    z = (u - mu) * inv_std
    return z * inv_std, z * z - 1.0


def ratio(logp, old_logp):
    """Eq. 6: r = π_θ(a|s) / π_θold(a|s) = exp(log π_θ − log π_θold), (B,). Its gradient
    with respect to log π_θ is r itself."""
    return np.exp(logp - old_logp)


def normalize_advantages(adv):
    """(A − mean) / (std + 1e-8) over the minibatch, std with Bessel's correction (B,)."""
    return (adv - adv.mean()) / (adv.std(ddof=1) + ADV_EPS)


def clipped_surrogate(r, adv, eps):
    """Eq. 7 as a loss: L = −mean_b min(r_b A_b, clip(r_b, 1 − ε, 1 + ε) A_b).

    Returns ``(L, d_r, clipped)``: d_r (B,) the gradient with respect to r, and the
    fraction of samples with |r − 1| > ε. The clipped term is constant in r, so
    d_r = −A/B where the unclipped term is the minimum and 0 where the clipped one is
    strictly smaller: r > 1 + ε with A > 0, or r < 1 − ε with A < 0. On a sample's kink
    (r = 1 + ε with A > 0, r = 1 − ε with A < 0) both terms are equal and d_r = −A/B is
    taken, the one-sided derivative from inside the interval (PyTorch's min and clamp give
    the same; ppo_clip.md).
    """
    unclipped = r * adv
    clipped = np.clip(r, 1.0 - eps, 1.0 + eps) * adv
    loss = -float(np.mean(np.minimum(unclipped, clipped)))
    cut = ((adv > 0) & (r > 1.0 + eps)) | ((adv < 0) & (r < 1.0 - eps))
    d_r = np.where(cut, 0.0, -adv / r.shape[0])
    return loss, d_r, float(np.mean(np.abs(r - 1.0) > eps))


def value_loss(v, returns, old_v, mode="max", clip_eps=0.2, half=True):
    """The value loss of Eq. 9, L_V = c · mean(e²), c = ½ if ``half`` else 1, with the
    error e in one of three forms (``mode``):

    - ``none``: e = V − R;
    - ``prediction`` (SB3's clip_range_vf): e = V_c − R with V_c = V_old + clip(V − V_old, ±ε);
    - ``max`` (CleanRL): e² = max((V − R)², (V_c − R)²) per sample.

    Returns ``(L_V, d_v)``, d_v (B,) its gradient with respect to V. Through V_c the
    gradient passes only where |V − V_old| ≤ ε; under ``max`` it follows the larger error
    (on a tie, the unclipped one; ppo_value_loss.md).
    """
    c = 0.5 if half else 1.0
    n = v.shape[0]
    err = v - returns
    if mode == "none":
        return c * float(np.mean(err * err)), 2.0 * c * err / n
    delta = v - old_v
    inside = np.abs(delta) <= clip_eps
    err_c = old_v + np.clip(delta, -clip_eps, clip_eps) - returns
    if mode == "prediction":
        return c * float(np.mean(err_c * err_c)), np.where(inside, 2.0 * c * err_c / n, 0.0)
    use_c = err_c * err_c > err * err
    sq = np.where(use_c, err_c * err_c, err * err)
    d_v = np.where(use_c, np.where(inside, 2.0 * c * err_c / n, 0.0), 2.0 * c * err / n)
    return c * float(np.mean(sq)), d_v


def gaussian_entropy(log_std):
    """Entropy of N(μ, diag σ²): Σ_a (ℓ_a + ½ log 2πe). Its gradient in ℓ is 1 per dimension."""
    return float(np.sum(log_std) + 0.5 * (LOG_2PI + 1.0) * log_std.shape[-1])


def gae(rewards, values, next_values, terminated, ended, gamma, lam):
    """Eq. 11-12: generalised advantage estimates and the returns R = A + V.

    δ_t = r_t + γ (1 − terminated_t) V(s_{t+1}) − V(s_t) and
    A_t = δ_t + γλ (1 − ended_t) A_{t+1}, walking back from A_T = 0.

    rewards, values, next_values (T,): next_values[t] is V of the state after step t (at a
    time-limit truncation, of the last observation before the reset). ``terminated`` (T,)
    cuts the bootstrap (no value after a true end); ``ended`` = terminated or truncated
    cuts the sum (the next state belongs to another episode). A truncation therefore
    bootstraps from V(s') and a termination does not. Returns ``(adv, returns)``.
    """
    adv = np.zeros(len(rewards), np.float64)
    keep_v = 1.0 - np.asarray(terminated, np.float64)
    keep_a = 1.0 - np.asarray(ended, np.float64)
    last = 0.0
    for t in reversed(range(len(rewards))):
        delta = rewards[t] + gamma * keep_v[t] * next_values[t] - values[t]
        last = delta + gamma * lam * keep_a[t] * last
        adv[t] = last
    return adv, adv + values


def approx_kl(logp, old_logp):
    """The estimator mean((r − 1) − log r) of KL(π_old ‖ π_θ) that SB3 and CleanRL log
    (Schulman's "k3": unbiased and ≥ 0 per sample)."""
    log_r = logp - old_logp
    return float(np.mean(np.expm1(log_r) - log_r))


def explained_variance(values, returns):
    """1 − Var(R − V) / Var(R): 1 a perfect value function, 0 no better than a constant,
    NaN when the returns do not vary."""
    var = float(np.var(returns))
    return float("nan") if var == 0 else 1.0 - float(np.var(returns - values)) / var


def clip_grad_norm(grad, max_norm):
    """Scale ``grad`` in place to global norm at most ``max_norm`` (coefficient
    max_norm / (norm + 1e-6), as PyTorch's clip_grad_norm_); returns the norm before."""
    norm = float(np.sqrt(np.dot(grad, grad)))
    coef = max_norm / (norm + 1e-6)
    if coef < 1.0:
        grad *= coef
    return norm
