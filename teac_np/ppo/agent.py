"""The PPO agent: a Gaussian policy with a state-independent log-std, a value network, and
the update (epochs of minibatch steps on one rollout) that chains their backward passes.

Every parameter lives in one flat array, ``[actor | log-std | critic]``, so one Adam and
one global-norm clip act on all of them together, as in CleanRL and SB3. The networks are
``core.nn.MLP`` with tanh, orthogonally initialised with gains √2 for hidden layers, 0.01
for the policy's head and 1 for the value head (the 37 details' MuJoCo set).
"""

from __future__ import annotations

import copy

import numpy as np

from teac_np.core import nn
from teac_np.core.distributions import gaussian_kl
from teac_np.core.optim import Adam
from teac_np.ppo import losses as L
from teac_np.ppo.normalize import ObsNormalizer
from teac_np.training.checkpoint import check_range

ROOT2 = float(np.sqrt(2.0))


class PolicyError(ValueError):
    """The policy cannot act: its outputs are not finite (huge or broken weights)."""


class PPOAgent:
    """Policy π_θ(·|s) = N(μ_θ(s), diag exp(2ℓ)) and value V_φ(s) over normalised states."""

    def __init__(self, obs_dim, act_dim, config, rng):
        self.obs_dim, self.act_dim, self.config = int(obs_dim), int(act_dim), config
        dtype = np.dtype(config.dtype)
        hidden = tuple(config.hidden)
        actor = nn.MLP((obs_dim, *hidden, act_dim), rng, activation="tanh", dtype=dtype)
        critic = nn.MLP((obs_dim, *hidden, 1), rng, activation="tanh", dtype=dtype)
        nn.orthogonal_init(actor, [ROOT2] * len(hidden) + [0.01], rng)
        nn.orthogonal_init(critic, [ROOT2] * len(hidden) + [1.0], rng)
        log_std = np.full(act_dim, config.log_std_init, dtype)
        self.flat = np.concatenate([actor.flat, log_std, critic.flat])
        self.actor, self.critic = actor, critic
        self._bind()
        self.opt = Adam(self.flat, config.lr, eps=config.adam_eps)
        self.obs_norm = ObsNormalizer(obs_dim, config.obs_clip, config.norm_obs)
        self.n_updates = 0

    def _bind(self):
        """Point the actor, the log-std and the critic at their parts of ``flat``."""
        na, nc = self.actor.flat.size, self.critic.flat.size
        self.slices = (slice(0, na), slice(na, na + self.act_dim),
                       slice(na + self.act_dim, na + self.act_dim + nc))
        self.actor._bind(self.flat[self.slices[0]])
        self.log_std = self.flat[self.slices[1]]
        self.critic._bind(self.flat[self.slices[2]])

    # --- acting ---------------------------------------------------------------------------

    def policy_value(self, obs_n):
        """μ (B, A) and V (B,) of normalised states (B, S), without caches."""
        return self.actor.predict(obs_n), self.critic.predict(obs_n)[:, 0]

    def value(self, obs_n):
        """V (B,) of normalised states."""
        return self.critic.predict(np.atleast_2d(obs_n))[:, 0]

    def sample(self, obs_n, rng):
        """One step's ``(u, log π(u), V)`` at a normalised state (S,): u = μ + σξ, unclipped."""
        mu, v = self.policy_value(np.asarray(obs_n)[None])
        u = mu[0] + np.exp(self.log_std) * rng.standard_normal(self.act_dim)
        return u, float(L.gaussian_log_prob(u[None], mu, self.log_std)[0]), float(v[0])

    def act(self, obs, deterministic=True, rng=None):
        """The action in [-1, 1]^A for a raw observation: clip(μ) (or clip(u)); the
        observation normaliser is applied and not updated."""
        obs_n = self.obs_norm(obs)
        with np.errstate(over="ignore", invalid="ignore"):
            mu = self.actor.predict(np.asarray(obs_n)[None])[0]
        if not np.all(np.isfinite(mu)):
            raise PolicyError("the policy's outputs are not finite (its weights are NaN, inf "
                              "or too large)")
        if not deterministic:
            mu = mu + np.exp(self.log_std) * rng.standard_normal(self.act_dim)
        return np.clip(mu, -1.0, 1.0)

    # --- the update -----------------------------------------------------------------------

    def loss_grad(self, batch):
        """Eq. 9's loss on one minibatch and its gradient (P,) laid out as ``flat``.

        ``batch``: obs (B, S), act (B, A) the stored unclipped samples, logp (B,) the
        rollout policy's log π, adv (B,), ret (B,), val (B,) the rollout's values.
        Returns ``(grad, info)``.
        """
        cfg = self.config
        mu, a_cache = self.actor.forward(batch["obs"])  # (B, A)
        v, c_cache = self.critic.forward(batch["obs"])
        v = v[:, 0]  # (B,)
        logp = L.gaussian_log_prob(batch["act"], mu, self.log_std)
        r = L.ratio(logp, batch["logp"])  # Eq. 6
        adv = L.normalize_advantages(batch["adv"]) if cfg.norm_adv else batch["adv"]
        pg_loss, d_r, clipped = L.clipped_surrogate(r, adv, cfg.clip_eps)  # Eq. 7
        v_loss, d_v = L.value_loss(v, batch["ret"], batch["val"], cfg.value_clip,
                                   cfg.value_clip_eps, cfg.value_half)
        entropy = L.gaussian_entropy(self.log_std)
        d_logp = d_r * r  # (B,): ∂r/∂log π = r
        d_mu, d_ls = L.gaussian_log_prob_grads(batch["act"], mu, self.log_std)
        grad = np.empty_like(self.flat)
        self.actor.param_grad(d_logp[:, None] * d_mu, a_cache, out=grad[self.slices[0]])
        grad[self.slices[1]] = d_logp @ d_ls - cfg.ent_coef  # ∂(−c_e H)/∂ℓ = −c_e
        self.critic.param_grad(cfg.vf_coef * d_v[:, None], c_cache, out=grad[self.slices[2]])
        loss = pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy
        info = {"loss": loss, "policy_loss": pg_loss, "value_loss": v_loss, "entropy": entropy,
                "clip_fraction": clipped, "approx_kl": L.approx_kl(logp, batch["logp"])}
        return grad, info

    def step(self, batch, lr):
        """One minibatch step: the gradient, its global-norm clip, Adam at ``lr``."""
        grad, info = self.loss_grad(batch)
        info["grad_norm"] = L.clip_grad_norm(grad, self.config.max_grad_norm)
        self.opt.lr = float(lr)
        self.opt.step(grad)
        self.n_updates += 1
        return info

    def update(self, data, rng, lr, orders=None):
        """``n_epochs`` passes over the rollout ``data`` (arrays of length T), each in a
        fresh random order (or the given ``orders``, one permutation per epoch).

        Returns the mean of the minibatches' diagnostics, and per epoch the exact
        KL(π_before ‖ π_after) averaged over the rollout's states (``epoch_kl``).
        """
        cfg = self.config
        T, size = data["obs"].shape[0], cfg.batch_size
        sums, n, epoch_kls = {}, 0, []
        for epoch in range(cfg.n_epochs):
            order = rng.permutation(T) if orders is None else orders[epoch]
            before = self.actor.predict(data["obs"]), self.log_std.copy()
            for start in range(0, T, size):
                rows = order[start:start + size]
                info = self.step({k: v[rows] for k, v in data.items()}, lr)
                for key, value in info.items():
                    sums[key] = sums.get(key, 0.0) + value
                n += 1
            epoch_kls.append(self.policy_kl(data["obs"], *before))
        out = {k: v / n for k, v in sums.items()}
        out["epoch_kl"] = float(np.mean(epoch_kls))
        out["epoch_kl_max"] = float(np.max(epoch_kls))
        return out

    def policy_kl(self, obs_n, mu_old, log_std_old):
        """Mean over states of the exact KL(π_old ‖ π_θ) between Gaussians."""
        mu = self.actor.predict(obs_n)
        ls = np.broadcast_to(self.log_std, mu.shape)
        return float(np.mean(gaussian_kl(mu_old, np.broadcast_to(log_std_old, mu.shape), mu, ls)))

    # --- checkpoints ----------------------------------------------------------------------

    def state(self):
        return {"ppo.params": self.flat.copy(), "ppo.opt.m": self.opt.m.copy(),
                "ppo.opt.v": self.opt.v.copy(), "ppo.opt.t": np.array(self.opt.t, np.int64),
                "ppo.n_updates": np.array(self.n_updates, np.int64),
                **self.obs_norm.rms.state("ppo.obs_rms")}

    def outputs_of(self, flat, obs_n, act):
        """``(log π(act|s), V(s), bound)`` under the parameters ``flat`` (laid out as
        ``self.flat``, e.g. a checkpoint's before it is loaded; this agent's own are
        untouched) at normalised states (B, S) and actions (B, A): log π and V (B,) as
        :meth:`sample` computes them, and ``bound`` the largest |V| these parameters give
        at any state: Σ|w| + |b| of the value head, whose inputs (tanh) lie in [−1, 1]."""
        actor, critic = copy.copy(self.actor), copy.copy(self.critic)
        actor._bind(flat[self.slices[0]])
        critic._bind(flat[self.slices[2]])
        mu, v = actor.predict(obs_n), critic.predict(obs_n)[:, 0]
        W, b, _ = critic.layers[-1]
        bound = float(np.abs(W).sum(dtype=np.float64) + np.abs(b).sum(dtype=np.float64))
        return L.gaussian_log_prob(act, mu, flat[self.slices[1]]), v, bound

    def load_state(self, arrays, path="checkpoint"):
        """Restore (shapes and finiteness checked by the caller); a value out of its range is
        a CheckpointError naming the key."""
        for key in ("ppo.opt.t", "ppo.n_updates"):
            check_range(arrays[key], key, path, 0, why="a step counter")
        check_range(arrays["ppo.opt.v"], "ppo.opt.v", path, 0, why="Adam's mean of squares")
        self.obs_norm.rms.load_state(arrays, "ppo.obs_rms", path)
        self.flat[...] = arrays["ppo.params"]
        self.opt.m[...] = arrays["ppo.opt.m"]
        self.opt.v[...] = arrays["ppo.opt.v"]
        self.opt.t = int(arrays["ppo.opt.t"])
        self.n_updates = int(arrays["ppo.n_updates"])
