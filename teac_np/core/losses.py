"""The TEAC losses, one pure function per equation of the paper.

No state, no environment, no optimiser: each function takes arrays and scalars and returns
its value and the analytic gradients with respect to its array inputs (a dict named by
argument). The agent chains them; ``derivations/`` derives them; the tests check each one
by finite differences. Shapes: N batch, A action dimensions; q of the twin critics (2, N).
"""

from __future__ import annotations

import numpy as np

from teac_np.core.distributions import gaussian_entropy

TINY = float(np.finfo(np.float64).tiny)


def mean(x):
    """(1/n) Σ_i x_i over all n entries, as a float: np.mean's value (a sum, then one
    correctly rounded division); performance.md, "Scalar means"."""
    return float(x.sum() / x.size)


def min_double_q(q):
    """Eq. 40 / 44: Q = min(Q_1, Q_2), element-wise over the batch.

    q: (2, N). Returns ``(q_min (N,), {"q": (2, N)})``: the gradient of Σ q_min is routed to
    the smaller critic (to the first on a tie), as a subgradient of min.
    """
    first_smaller = q[0] <= q[1]
    route = np.empty(q.shape, q.dtype)
    route[0] = first_smaller  # 1 where Q_1 ≤ Q_2, else 0; the second row is its complement
    np.subtract(1.0, route[0], out=route[1])
    return np.where(first_smaller, q[0], q[1]), {"q": route}


def critic_target(r, done, q_targ, logp, logp_old, alpha, beta, gamma):
    """Eq. 41: y = r + γ (1 − d) (Q_tar − (α + β) log π_θ(a'|s') + α log π_θ̂(a'|s')).

    a' ~ π_θ(·|s') and log π_θ̂ is evaluated at that same a' (``derivations/published_code.md``,
    section 1). The paper omits the (1 − d) mask; a terminal state has no future. All arrays
    (N,).
    Returns ``(y, grads)`` with the partials of y (element-wise) w.r.t. each array input.
    """
    cont = gamma * (1.0 - done)
    y = r + cont * (q_targ - (alpha + beta) * logp + alpha * logp_old)
    grads = {"r": np.ones_like(y), "q_targ": cont, "logp": -(alpha + beta) * cont,
             "logp_old": alpha * cont}
    return y, grads


def critic_target_exact_kl(r, done, q_targ, logp, kl, alpha, beta, gamma):
    """Eq. 41 with its KL term in closed form: y = r + γ (1 − d) (Q_tar − β log π_θ(a'|s')
    − α KL(π_θ(·|s') ‖ π_θ̂(·|s'))).

    Eq. 41's bracket is Q_tar − β log π_θ(a'|s') − α [log π_θ(a'|s') − log π_θ̂(a'|s')], and
    the expectation of the bracketed log-ratio over a' ~ π_θ(·|s') is the KL at s'. This form
    puts that expectation in place of its one-sample estimate: the same target in
    expectation, without the log-ratio's sampling noise (``derivations/exact_kl_target.md``).
    All arrays (N,); ``kl`` is the exact KL per next state. Returns ``(y, grads)`` as
    :func:`critic_target`.
    """
    cont = gamma * (1.0 - done)
    y = r + cont * (q_targ - beta * logp - alpha * kl)
    grads = {"r": np.ones_like(y), "q_targ": cont, "logp": -beta * cont, "kl": -alpha * cont}
    return y, grads


def critic_loss(q, y, half=False):
    """Eq. 42: L(φ) = Σ_j (1/N) Σ_i (Q_φj(s_i, a_i) − y_i)², y held fixed.

    q: (2, N), y: (N,). Returns ``(loss, {"q": (2, N)})``; Eq. 9 is this gradient chained
    through ∇_φ Q_φ. ``half`` multiplies the loss by Eq. 8's ½, as Stable-Baselines3 does:
    the gradient halves, which moves an Adam step only through Adam's ε.
    """
    diff = q - y  # (2, N)
    n = q.shape[-1]
    if half:
        return float(0.5 * np.sum(diff * diff) / n), {"q": diff / n}
    return float(np.sum(diff * diff) / n), {"q": 2.0 * diff / n}


def actor_loss(logp, logp_old, q, alpha, beta, old_term=True):
    """Eq. 45: L(θ) = (1/N) Σ_i ((α+β) log π_θ(ã_i|s_i) − α log π_θ̂(ã_i|s_i) − Q(s_i, ã_i)).

    ã = f_θ(ξ; s) is the reparameterised action (Eq. 11's sample form); its gradient Eq. 13
    is obtained by chaining the returned partials through ã (agent.py). With
    ``old_term=False`` the π_θ̂ term is dropped, as in the published code. All arrays (N,).
    """
    n = logp.shape[0]
    a_old = alpha if old_term else 0.0
    loss = mean((alpha + beta) * logp - a_old * logp_old - q)
    grads = {"logp": np.full_like(logp, (alpha + beta) / n),
             "logp_old": np.full_like(logp_old, -a_old / n), "q": np.full_like(q, -1.0 / n)}
    return loss, grads


def alpha_loss(alpha, logp, logp_old, tau):
    """Eq. 47: L(α) = −(1/N) Σ_i α (log π_θ(a|s_i) − log π_θ̂(a|s_i) − τ).

    Returns ``(loss, dL/dα)``; dL/dα = τ − mean(log π_θ − log π_θ̂) is the sample form of
    Eq. 16, the gradient of the dual function g. The log-probabilities are held fixed.
    """
    kl_estimate = mean(logp - logp_old)
    return -alpha * (kl_estimate - tau), tau - kl_estimate


def beta_loss(beta, logp, eta):
    """Eq. 48: L(β) = −(1/N) Σ_i β (log π_θ(a|s_i) + η).

    Returns ``(loss, dL/dβ)``; dL/dβ = −η − mean log π_θ is the sample form of Eq. 17.
    """
    mean_logp = mean(logp)
    return -beta * (mean_logp + eta), -eta - mean_logp


def dual_step(value, grad, lr, param="direct"):
    """Eq. 49: one gradient step on a dual variable, kept a valid Lagrange multiplier.

    ``direct``: α ← max(0, α − ω ∂L/∂α) (projected gradient: a multiplier of an inequality
    constraint stays ≥ 0, and can reach 0 when its constraint is slack).
    ``log``: the published code's loss −log α·(…) has the same number ∂L/∂α as its gradient
    with respect to log α, so log α ← log α − ω ∂L/∂α and α = exp(log α) > 0 never reaches 0.
    """
    if param == "direct":
        return max(0.0, value - lr * grad)
    if param == "log":
        # floor at the smallest positive float: exp may underflow to 0.0, log(0) would stick
        return float(np.exp(np.log(max(value, TINY)) - lr * grad))
    raise ValueError(f"unknown dual parameterisation {param!r}")


def trust_entropy_value(q, logp, logp_old, alpha, beta):
    """Eq. 7 (one-sample form): V(s) = Q(s,a) − (α+β) log π(a|s) + α log π_old(a|s), a ~ π.

    All arrays (N,); returns V (N,) and its partials w.r.t. each array input.
    """
    v = q - (alpha + beta) * logp + alpha * logp_old
    return v, {"q": np.ones_like(v), "logp": np.full_like(v, -(alpha + beta)),
               "logp_old": np.full_like(v, alpha)}


def dual_function(alpha, beta, tau, eta, q, logp, logp_old):
    """Eq. 15: g(α, β) = ατ − βη + E[α log π_old(a|s) + Q(s,a) − (α+β) log π(a|s)].

    A logged diagnostic. Returns ``(g, (∂g/∂α, ∂g/∂β))``: the gradients are Eq. 16 and 17,
    ∂g/∂α = τ − E[log π − log π_old], ∂g/∂β = −η − E[log π].
    """
    g = alpha * tau - beta * eta + mean(alpha * logp_old + q - (alpha + beta) * logp)
    return g, (tau - mean(logp - logp_old), -eta - mean(logp))


def base_entropy(act_dim):
    """E_0 of Eq. 38 / 39: the entropy of the base policy N(0, 0.01 I) in dim(A) dimensions."""
    return float(gaussian_entropy(np.full(act_dim, 0.5 * np.log(0.01))))


def eta_more(gamma, entropy_old, e0):
    """Eq. 38 (MORE): η = γ (E_old − E_0) + E_0."""
    return gamma * (entropy_old - e0) + e0


def eta_gac(gamma, entropy, e0):
    """Eq. 39 (GAC): η = max(γ (E − E_0) + E_0, E_0)."""
    return max(gamma * (entropy - e0) + e0, e0)
