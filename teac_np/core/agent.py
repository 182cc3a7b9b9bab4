"""The TEAC agent: Algorithm 1 of the paper (Appendix C), one gradient step at a time.

This is the only module that chains backward passes between networks. ``update`` follows
Algorithm 1 in its exact order; each step cites its equation. The actor and the old actor
run once on ``[s; s']`` stacked, since neither changes between the critic target (Eq. 41)
and the actor loss (Eq. 45); the equations then read the two halves by name, as a
:class:`PolicyHalf` at s and one at s'. Shapes: N batch, A action dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.core.distributions import GaussianActor
from teac_np.core.nn import TwinQ
from teac_np.core.optim import Adam, polyak_update
from teac_np.core.workspace import Workspace


@dataclass
class PolicyHalf:
    """π_θ and π_θ̂ on one half of the stacked batch [s; s']: the states s (Eq. 44-48) or
    the next states s' (Eq. 41). Arrays (N, A) unless noted; views, nothing is copied."""

    xi: np.ndarray
    """the noise ξ ~ N(0, I) of the reparameterised sample"""
    mu: np.ndarray
    """μ_θ, the mean of π_θ before the tanh"""
    log_std: np.ndarray
    """ℓ_θ = log σ_θ, clamped"""
    u: np.ndarray
    """the pre-tanh sample u = μ + σ ξ"""
    a: np.ndarray
    """the action tanh(u): ã at s, a' at s'"""
    logp: np.ndarray
    """log π_θ(a|·), (N,)"""
    mu_old: np.ndarray
    """μ_θ̂, the old policy's mean"""
    log_std_old: np.ndarray
    """ℓ_θ̂, the old policy's log-std"""
    logp_old: np.ndarray
    """log π_θ̂ at the same a (the paper), or at its own sample (published code), (N,)"""
    p_u_old: np.ndarray | None
    """∂ log π_θ̂(a|·) / ∂u when Eq. 45's π_θ̂ term takes gradient, else None"""
    cache: tuple | None
    """the actor's cache of these rows, for Eq. 13 (None at s': no gradient flows there)"""


def _rows(arrays, rows):
    """The rows ``rows`` (a slice) of every array of a dict (None stays None)."""
    return {k: None if v is None else v[rows] for k, v in arrays.items()}


class TEACAgent:
    """Actor π_θ, old actor π_θ̂, twin critics φ1, φ2, their targets φ̄, and the duals α, β."""

    def __init__(self, obs_dim, act_dim, config, rng):
        """``rng`` initialises the networks; ``self.rng`` (spawned from it) draws policy noise."""
        self.config = config
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        dtype = np.dtype(config.dtype)
        self.actor = GaussianActor(obs_dim, act_dim, config.hidden, rng, dtype=dtype,
                                   log_std_min=config.log_std_min,
                                   log_std_max=config.log_std_max, squash=config.squash)
        self.old_actor = self.actor.clone()
        self.critic = TwinQ(obs_dim, act_dim, config.hidden, rng, dtype)
        self.critic_target = self.critic.clone()
        self.actor_opt = Adam(self.actor.flat, config.lr_actor)
        self.critic_opt = Adam(self.critic.flat, config.lr_critic)
        self.alpha, self.beta = float(config.alpha_init), float(config.beta_init)
        self._dual_opts = {}
        if config.dual_optimizer == "adam":
            for name, lr in (("alpha", config.lr_alpha), ("beta", config.lr_beta)):
                self._dual_opts[name] = Adam(np.zeros(1), lr)
        self.eta_const = config.resolved_eta(act_dim)
        self.e0 = losses.base_entropy(act_dim)
        self.n_updates = 0
        self.rng = np.random.default_rng(rng.integers(2**63))
        self._actor_grad = np.empty_like(self.actor.flat)
        self._critic_grad = np.empty_like(self.critic.flat)
        # Reused arrays of each network call in update (nothing large is allocated per step).
        self._work = {name: Workspace() for name in
                      ("actor", "old_actor", "target", "critic", "critic_pi", "backward")}

    # --- acting ---------------------------------------------------------------------------

    def act(self, obs, deterministic=False):
        """One action in [-1, 1]^A (unsquashed: in R^A) for one observation (obs_dim,)."""
        s = np.asarray(obs, dtype=self.actor.flat.dtype)[None, :]
        mu, log_std = self.actor.predict(s)
        if deterministic:
            return (np.tanh(mu) if self.config.squash else mu)[0]
        xi = self.rng.standard_normal(mu.shape).astype(mu.dtype)
        return dist.sample_action(mu, log_std, xi, self.config.squash)[1][0]

    # --- one update (Algorithm 1, lines 8-16) ------------------------------------------

    def update(self, batch, xi=None, xi_old=None):
        """One gradient step on a minibatch ``(s, a, r, s2, d)``; returns diagnostics.

        ``xi`` (2N, A) and ``xi_old`` (2N, A, only for the independent-sample variant) fix
        the policy noise (tests); by default they are drawn from ``self.rng``. The phases
        below run in the order of Algorithm 1; each is a method so it can be timed alone.
        """
        s, a, r, s2, d = batch
        if xi is None:
            xi = self.rng.standard_normal((2 * s.shape[0], self.act_dim))
            xi = xi.astype(self.actor.flat.dtype)
        alpha, beta = self.alpha, self.beta  # the values of this step, before Eq. 49
        at_s, at_s2 = self._policies(s, s2, xi, xi_old)
        y = self._critic_target(r, s2, d, at_s2, alpha, beta)
        loss_q = self._critic_step(s, a, y)
        loss_pi, q_pi_min = self._actor_loss_grad(s, at_s, alpha, beta)
        self._actor_step()
        return {"critic_loss": loss_q, "actor_loss": loss_pi,
                **self._duals(at_s, q_pi_min, alpha, beta)}

    def _policies(self, s, s2, xi, xi_old):
        """π_θ and π_θ̂ on s and on s', sampled with noise ξ: ``(at_s, at_s2)``, two
        :class:`PolicyHalf`. One stacked call on [s; s'] serves both halves (neither policy
        changes between Eq. 41 and Eq. 45; performance.md, "One call on [s; s']")."""
        n, squash, eps = s.shape[0], self.config.squash, self.config.tanh_eps
        states = np.concatenate([s, s2], axis=0)  # (2N, obs_dim)
        mu, log_std, cache = self.actor.forward(states, self._work["actor"])  # (2N, A)
        mu_old, log_std_old = self.old_actor.predict(states, self._work["old_actor"])
        u, a, logp = dist.sample(mu, log_std, xi, squash, eps)  # ã (rows :N), a' (rows N:)
        logp_old, p_u_old = self._old_log_prob(u, mu_old, log_std_old, xi_old)
        both = {"xi": xi, "mu": mu, "log_std": log_std, "u": u, "a": a, "logp": logp,
                "mu_old": mu_old, "log_std_old": log_std_old, "logp_old": logp_old,
                "p_u_old": p_u_old}
        first, second = slice(0, n), slice(n, 2 * n)
        at_s = PolicyHalf(**_rows(both, first), cache=self.actor.cache_rows(cache, first))
        return at_s, PolicyHalf(**_rows(both, second), cache=None)

    def _critic_target(self, r, s2, d, at_s2, alpha, beta):
        """Eq. 40, 41: y with a' ~ π_θ(·|s') and log π_θ̂ at the same a'. (N,)"""
        q_targ = self.critic_target.predict(s2, at_s2.a, self._work["target"])  # (2, N)
        q_targ_min, _ = losses.min_double_q(q_targ)
        if self.config.target_kl == "exact":  # the KL term in closed form (same expectation)
            kl = dist.gaussian_kl(at_s2.mu, at_s2.log_std, at_s2.mu_old, at_s2.log_std_old)
            y, _ = losses.critic_target_exact_kl(r, d, q_targ_min, logp=at_s2.logp, kl=kl,
                                                 alpha=alpha, beta=beta, gamma=self.config.gamma)
            return y
        y, _ = losses.critic_target(r, d, q_targ_min, logp=at_s2.logp, logp_old=at_s2.logp_old,
                                    alpha=alpha, beta=beta, gamma=self.config.gamma)
        return y

    def _critic_step(self, s, a, y):
        """Eq. 42, 43: one Adam step of the critics on the replay actions, then polyak."""
        loss_q = self._critic_loss_grad(s, a, y)
        self.critic_opt.step(self._critic_grad)
        polyak_update(self.critic_target.flat, self.critic.flat, self.config.kappa)
        return loss_q

    def _critic_loss_grad(self, s, a, y):
        """Eq. 42 and its gradient in φ (Eq. 9, both critics), written into the critics'
        gradient buffer. Returns the loss."""
        q, cache = self.critic.forward(s, a, self._work["critic"])  # (2, N)
        loss_q, g_q = losses.critic_loss(q, y, half=self.config.critic_loss_half)
        self.critic.param_grad(g_q["q"], cache, out=self._critic_grad,
                               work=self._work["backward"])
        return loss_q

    def _actor_loss_grad(self, s, at_s, alpha, beta):
        """Eq. 44, 45 at ã = f_θ(ξ; s) with the updated critics; Eq. 13 into the gradient.

        The gradient flows through ã into Q, into log π_θ and into log π_θ̂; it is written
        into the actor's gradient buffer. Returns ``(loss, min Q(s, ã) (N,))``.
        """
        cfg, pi = self.config, at_s
        q_pi, cache = self.critic.forward(s, pi.a, self._work["critic_pi"])  # (2, N)
        q_pi_min, g_min = losses.min_double_q(q_pi)
        loss_pi, g_pi = losses.actor_loss(pi.logp, pi.logp_old, q_pi_min, alpha, beta,
                                          old_term=cfg.actor_old_term)
        d_a = self.critic.action_grad(g_min["q"] * g_pi["q"], cache, self._work["backward"])
        d_u_old = None if pi.p_u_old is None else g_pi["logp_old"][:, None] * pi.p_u_old
        d_mu, d_log_std = dist.sample_backward(d_a, g_pi["logp"], d_u_old, mu=pi.mu,
                                               log_std=pi.log_std, xi=pi.xi, u=pi.u,
                                               squash=cfg.squash, eps=cfg.tanh_eps)
        self.actor.param_grad(d_mu, d_log_std, pi.cache, out=self._actor_grad,
                              work=self._work["backward"])
        return loss_pi, q_pi_min

    def _actor_step(self):
        """Algorithm 1, line 13: θ̂ ← θ after the loss, before the step; then Eq. 46."""
        if self.n_updates % self.config.old_policy_refresh == 0:
            self.old_actor.net.copy_from(self.actor.net)
        self.actor_opt.step(self._actor_grad)

    def _duals(self, at_s, q_pi_min, alpha, beta):
        """Eq. 47-49 from the log-probabilities of this batch; the logged diagnostics."""
        cfg, pi = self.config, at_s
        entropy = -losses.mean(pi.logp)
        eta = self._eta(entropy, pi.mu_old, pi.log_std_old, pi.xi)
        _, grad_alpha = losses.alpha_loss(alpha, pi.logp, pi.logp_old, cfg.tau)
        _, grad_beta = losses.beta_loss(beta, pi.logp, eta)
        if cfg.learn_alpha:
            self.alpha = self._dual_update("alpha", alpha, grad_alpha, cfg.lr_alpha)
        if cfg.learn_beta:
            self.beta = self._dual_update("beta", beta, grad_beta, cfg.lr_beta)
        self.n_updates += 1
        g_value, _ = losses.dual_function(alpha, beta, tau=cfg.tau, eta=eta, q=q_pi_min,
                                          logp=pi.logp, logp_old=pi.logp_old)
        kl_exact = dist.gaussian_kl(pi.mu, pi.log_std, mu_q=pi.mu_old, log_std_q=pi.log_std_old)
        v, _ = losses.trust_entropy_value(q_pi_min, logp=pi.logp, logp_old=pi.logp_old,
                                          alpha=alpha, beta=beta)  # Eq. 7
        return {"alpha": alpha, "beta": beta, "kl_estimate": -grad_alpha + cfg.tau,
                "kl_exact": losses.mean(kl_exact), "entropy": entropy, "eta": eta,
                "q_mean": losses.mean(q_pi_min), "v_mean": losses.mean(v), "dual_g": g_value}

    # --- the two gradient chains alone (the finite-difference checks run these) ----------

    def actor_loss_grad(self, s, xi, alpha, beta):
        """Eq. 45 at the states s (N, obs_dim) with noise ξ (N, A), and its gradient (Eq. 13)
        by the phases ``update`` runs, the critics, θ̂ and the duals held: ``(loss, (P,))``.
        The gradient is the agent's own buffer, overwritten by the next call."""
        at_s, _ = self._policies(s, s, np.concatenate([xi, xi]), None)
        return self._actor_loss_grad(s, at_s, alpha, beta)[0], self._actor_grad

    def critic_loss_grad(self, s, a, y):
        """Eq. 42 and its gradient in φ as ``update`` computes them: ``(loss, (P,))``, the
        gradient the agent's own buffer."""
        return self._critic_loss_grad(s, a, y), self._critic_grad

    def _old_log_prob(self, u, mu_old, log_std_old, xi_old):
        """log π_θ̂ at the current actions (paper), or at its own sample (published code).

        Returns ``(logp_old (2N,), ∂logp_old/∂u (2N, A) or None)``.
        """
        squash, eps = self.config.squash, self.config.tanh_eps
        if self.config.old_logp_source == "same-action":
            logp_old = dist.log_prob_from_u(u, mu_old, log_std_old, squash, eps)
            p_u = None
            if self.config.actor_old_term:
                p_u = dist.log_prob_from_u_grads(u, mu_old, log_std_old, squash, eps)[0]
            return logp_old, p_u
        if xi_old is None:
            xi_old = self.rng.standard_normal(u.shape).astype(u.dtype)
        _, _, logp_old = dist.sample(mu_old, log_std_old, xi_old, squash, eps)
        return logp_old, None

    def _eta(self, entropy, mu_old, log_std_old, xi):
        """η of the entropy constraint: constant, MORE's rule (Eq. 38) or GAC's (Eq. 39)."""
        rule = self.config.eta_rule
        if rule == "constant":
            return self.eta_const
        if rule == "more":
            _, _, logp_old_own = dist.sample(mu_old, log_std_old, xi, self.config.squash,
                                             self.config.tanh_eps)
            return losses.eta_more(self.config.eta_gamma, -losses.mean(logp_old_own), self.e0)
        return losses.eta_gac(self.config.eta_gamma, entropy, self.e0)

    def _dual_update(self, name, value, grad, lr):
        """Eq. 49 with the configured parameterisation and optimiser."""
        param = self.config.resolved_beta_param() if name == "beta" else self.config.dual_param
        if name not in self._dual_opts:
            return losses.dual_step(value, grad, lr, param)
        opt = self._dual_opts[name]
        opt.params[0] = np.log(max(value, losses.TINY)) if param == "log" else value
        opt.step(np.array([grad]))
        new = float(opt.params[0])
        return float(np.exp(new)) if param == "log" else max(0.0, new)

    # --- state for checkpoints -----------------------------------------------------------

    def _named_optimizers(self):
        """(checkpoint prefix, Adam) for the actor, the critics and any dual optimisers."""
        return [("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt),
                *((f"{k}_opt", o) for k, o in self._dual_opts.items())]

    def state(self):
        """Every array and counter that defines the agent, as a flat dict of arrays."""
        out = {
            "actor": self.actor.flat, "old_actor": self.old_actor.flat,
            "critic": self.critic.flat, "critic_target": self.critic_target.flat,
            "duals": np.array([self.alpha, self.beta], dtype=np.float64),
            "n_updates": np.array(self.n_updates, dtype=np.int64),
        }
        for prefix, opt in self._named_optimizers():
            for key, value in opt.state().items():
                out[f"{prefix}.{key}"] = value
        for key, opt in self._dual_opts.items():
            out[f"{key}_opt.params"] = opt.params
        return out

    def load_state(self, state):
        """Restore from :meth:`state` (shapes are checked by the checkpoint loader, and an
        older checkpoint's layout is upgraded there: ``training.checkpoint.agent_state``)."""
        for name in ("actor", "old_actor", "critic", "critic_target"):
            getattr(self, name).flat[...] = state[name]
        self.alpha, self.beta = (float(v) for v in state["duals"])
        self.n_updates = int(state["n_updates"])
        for prefix, opt in self._named_optimizers():
            opt.load_state({k: state[f"{prefix}.{k}"] for k in ("m", "v", "t")})
        for key, opt in self._dual_opts.items():
            opt.params[...] = state[f"{key}_opt.params"]
