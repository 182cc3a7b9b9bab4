"""The tanh-squashed diagonal Gaussian policy, with explicit noise and hand-written gradients.

Notation (per state, ``A`` action dimensions, ``B`` states in a batch):

    u = μ + σ ξ,  ξ ~ N(0, I),  σ = exp(ℓ)         (pre-tanh sample, reparameterised)
    a = tanh(u)                                     (action in (-1, 1))
    log π(a|s) = log N(u; μ, σ²) − Σ log(1 − tanh² u)
    log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u))   (stable for any u)

An optional ε > 0 replaces the correction by Σ log(1 − tanh² u + ε), computed as written
(Stable-Baselines3's form, ε = 1e-6 there); ε = 0, the default, is the exact density.

``derivations/tanh_gaussian.md`` derives every gradient used here. With ``squash=False``
the tanh is dropped (a = u, no correction): the unsquashed Gaussian of the closed-form
experiments.
"""

from __future__ import annotations

import numpy as np

from teac_np.core.nn import MLP, Wrapper, cache_rows
from teac_np.core.workspace import FRESH, ones

LOG_2PI = float(np.log(2.0 * np.pi))
LOG_2 = float(np.log(2.0))


def _sum_last(x):
    """Σ_j x[..., j], over the last (action) axis: (..., A) -> (...). Computed as x @ 1
    (performance.md, "Sums by BLAS")."""
    return x @ ones(x.shape[-1], x.dtype)


def softplus(x):
    """log(1 + exp(x)) = max(x, 0) + log1p(exp(−|x|)), without overflow for any x."""
    return np.maximum(x, 0.0) + np.log1p(np.exp(-np.abs(x)))


def tanh_log_det(u, eps=0.0):
    """Σ_j log(1 − tanh² u_j) = Σ_j 2 (log 2 − u_j − softplus(−2 u_j)). u: (..., A) -> (...).

    With ``eps`` > 0: Σ_j log(1 − tanh² u_j + ε), from tanh as written.
    """
    if eps:
        t = np.tanh(u)
        return _sum_last(np.log(1.0 - t * t + eps))
    return 2.0 * _sum_last(LOG_2 - u - softplus(-2.0 * u))


def tanh_log_det_grad(u, eps=0.0):
    """d/du of :func:`tanh_log_det`: −2 tanh(u), or −2 t (1 − t²) / (1 − t² + ε) with t =
    tanh u when ``eps`` > 0. (..., A)."""
    t = np.tanh(u)
    if eps:
        one_minus = 1.0 - t * t
        return -2.0 * t * one_minus / (one_minus + eps)
    return -2.0 * t


def gaussian_log_prob(u, mu, log_std):
    """log N(u; μ, diag σ²) summed over the last axis. All (..., A) -> (...)."""
    z = (u - mu) * np.exp(-log_std)
    return _sum_last(-0.5 * z * z - log_std) - 0.5 * LOG_2PI * u.shape[-1]


def log_prob_from_u(u, mu, log_std, squash=True, eps=0.0):
    """log π(a|s) of the action a = tanh(u) under the Gaussian (μ, ℓ), computed from u.

    This is how the *old* policy's density is evaluated at the current policy's action
    (Eq. 45 needs log π_θ̂(ã|s)): no atanh of a, so no loss of precision near |a| = 1.
    """
    logp = gaussian_log_prob(u, mu, log_std)
    if squash:
        logp = logp - tanh_log_det(u, eps)
    return logp


def log_prob_from_u_grads(u, mu, log_std, squash=True, eps=0.0):
    """Partial derivatives of :func:`log_prob_from_u` with u, μ and ℓ independent.

    Returns ``(d_u, d_mu, d_log_std)``, each (..., A):
        ∂/∂u = −z/σ + 2 tanh u  (the last term only when squashed),  z = (u − μ)/σ
        ∂/∂μ =  z/σ
        ∂/∂ℓ =  z² − 1
    (with ε > 0 the tanh term of ∂/∂u is :func:`tanh_log_det_grad`'s, negated).
    """
    inv_std = np.exp(-log_std)
    z = (u - mu) * inv_std
    d_mu = z * inv_std
    d_u = -d_mu
    if squash:
        d_u = d_u - tanh_log_det_grad(u, eps)
    return d_u, d_mu, z * z - 1.0


def sample_action(mu, log_std, xi, squash=True):
    """The reparameterised sample u = μ + σξ and its action a, without log π: ``(u, a)``."""
    u = mu + np.exp(log_std) * xi
    return u, (np.tanh(u) if squash else u)


def sample(mu, log_std, xi, squash=True, eps=0.0):
    """Reparameterised sample with explicit noise ξ: returns ``(u, a, log π(a|s))``."""
    u, a = sample_action(mu, log_std, xi, squash)
    return u, a, log_prob_from_u(u, mu, log_std, squash, eps)


def sample_backward(d_a, d_logp, d_u_extra, mu, log_std, xi, u, squash=True, eps=0.0):
    """Gradients of a sample ``(u, a, log π)`` with respect to μ and ℓ, through u = μ + σξ.

    Upstream gradients: d_a (..., A) on the action, d_logp (...) on log π, and d_u_extra
    (..., A) on u from any other path (e.g. log π_θ̂ evaluated at u), or ``None``.
    With the reparameterisation, the total derivatives are
        d log π / dμ = 2 tanh u,   d log π / dℓ = 2 tanh(u) σ ξ − 1   (squashed)
    which this function obtains by chaining the partials of :func:`log_prob_from_u_grads`.
    ``eps`` is the ε of the tanh correction (:func:`tanh_log_det`). Returns
    ``(d_mu, d_log_std)``.
    """
    std = np.exp(log_std)
    p_u, p_mu, p_ls = log_prob_from_u_grads(u, mu, log_std, squash, eps)
    if d_logp is None:  # no gradient on log π: only the action path
        d_logp = np.zeros(u.shape[:-1], dtype=u.dtype)
    g_logp = d_logp[..., None]
    d_u = g_logp * p_u
    if d_a is not None:
        d_u = d_u + (d_a * (1.0 - np.tanh(u) ** 2) if squash else d_a)
    if d_u_extra is not None:
        d_u = d_u + d_u_extra
    d_mu = d_u + g_logp * p_mu
    d_log_std = d_u * std * xi + g_logp * p_ls
    return d_mu, d_log_std


def gaussian_kl(mu_p, log_std_p, mu_q, log_std_q):
    """Exact KL(p ‖ q) of diagonal Gaussians, summed over the last axis.

    KL = Σ [ℓ_q − ℓ_p + (σ_p² + (μ_p − μ_q)²) / (2 σ_q²) − 1/2]. Because tanh is a
    bijection, this is also the KL between the two squashed policies.
    """
    var_ratio = np.exp(2.0 * (log_std_p - log_std_q))
    diff = (mu_p - mu_q) * np.exp(-log_std_q)
    return _sum_last(log_std_q - log_std_p + 0.5 * (var_ratio + diff * diff) - 0.5)


def gaussian_kl_grads(mu_p, log_std_p, mu_q, log_std_q):
    """Gradients of :func:`gaussian_kl`: ``(d_mu_p, d_log_std_p, d_mu_q, d_log_std_q)``."""
    inv_var_q = np.exp(-2.0 * log_std_q)
    var_ratio = np.exp(2.0 * (log_std_p - log_std_q))
    d_mu_p = (mu_p - mu_q) * inv_var_q
    d_ls_p = var_ratio - 1.0
    d_ls_q = 1.0 - var_ratio - (mu_p - mu_q) ** 2 * inv_var_q
    return d_mu_p, d_ls_p, -d_mu_p, d_ls_q


def gaussian_entropy(log_std):
    """Entropy of a diagonal Gaussian, Σ [ℓ + ½ log(2πe)]. (..., A) -> (...)."""
    return np.sum(log_std, axis=-1) + 0.5 * (LOG_2PI + 1.0) * log_std.shape[-1]


class GaussianActor(Wrapper):
    """π_θ(·|s): an MLP trunk with a mean head and a log-std head.

    The two heads are one final Linear of width 2A (mean first, then log-std); this is the
    same function, and the same PyTorch-style initialisation, as two separate heads.
    The log-std is clamped to [log_std_min, log_std_max] (default [−20, 2], as in the
    published code; the teac preset, teac-floor-sb3, raises the floor to −5). A clamp has zero
    derivative where it is active, so a head output outside the range receives no
    gradient: :meth:`param_grad` multiplies by that mask.
    """

    def __init__(
        self,
        obs_dim,
        act_dim,
        hidden,
        rng,
        dtype=np.float32,
        log_std_min=-20.0,
        log_std_max=2.0,
        squash=True,
    ):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.squash = bool(squash)
        self.net = MLP((self.obs_dim, *hidden, 2 * self.act_dim), rng, "relu", dtype=dtype)

    def forward(self, s, work=FRESH):
        """s: (B, obs_dim) -> μ: (B, A), ℓ: (B, A) (clamped), and the cache.

        ``work`` keeps the trunk's hidden activations (see :meth:`MLP.forward`).
        """
        out, net_cache = self.net.forward(s, work)  # (B, 2A)
        mu = out[:, : self.act_dim]
        raw = out[:, self.act_dim :]
        log_std = self._clamp(raw)
        inside = (raw > self.log_std_min) & (raw < self.log_std_max)
        return mu, log_std, (net_cache, inside)

    def predict(self, s, work=FRESH):
        """μ, ℓ of :meth:`forward` without a cache (the old policy, acting)."""
        out = self.net.predict(s, work)  # (B, 2A)
        mu = out[:, : self.act_dim]
        return mu, self._clamp(out[:, self.act_dim :])

    def _clamp(self, raw):
        """ℓ = min(max(raw, ℓ_min), ℓ_max), which is np.clip (performance.md, "Two ufuncs")."""
        return np.minimum(np.maximum(raw, self.log_std_min), self.log_std_max)

    def param_grad(self, d_mu, d_log_std, cache, out=None, work=FRESH):
        """d_mu, d_log_std: (B, A), the gradients of μ and ℓ. The parameters' gradient (P,),
        laid out as ``flat`` (written into ``out`` if given)."""
        net_cache, inside = cache
        d_out = np.concatenate([d_mu, d_log_std * inside], axis=-1)  # (B, 2A)
        return self.net.param_grad(d_out, net_cache, out, work)

    @staticmethod
    def cache_rows(cache, rows):
        """A cache of :meth:`forward` restricted to the batch rows ``rows`` (a slice): views."""
        net_cache, inside = cache
        return cache_rows(net_cache, rows), inside[rows]
