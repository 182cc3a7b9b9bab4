"""Finite-difference checks of the TEAC losses and of the agent's gradient chains (float64).

Each ``check_*`` takes a ``numpy.random.Generator`` and returns a list of ``CheckResult``;
``LOSS_CHECKS`` is appended to the report of ``gradcheck_suite.run_all``. A loss partial
is checked through a random weighting ⟨g, f(x)⟩, so every element is tested. The chain
functions below replicate, line for line, how ``TEACAgent.update`` builds the Eq. 45 actor
gradient (Eq. 13 with the π_θ̂ term) and the Eq. 42 critic gradient; the checks run them
on small networks element-wise and on full-size (256x256) networks along one direction.
"""

from __future__ import annotations

import numpy as np

from teac_np.checks.gradcheck import check_grad, vjp_check
from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.core.nn import TwinQ

F64 = np.float64


def _scalar_check(name, f_of, value, analytic, tol=1e-7):
    """Check d f_of(x)/dx for a scalar x (a dual variable) through a 1-element array."""
    x = np.array([float(value)])
    return check_grad(name, lambda: f_of(x[0]), x, np.array([analytic]), tol)


def _log_probs(rng, n):
    """Current and old log-probabilities of a batch, plausibly sized. (N,) each."""
    return rng.normal(-1.0, 1.0, n), rng.normal(-1.3, 1.0, n)


def check_min_double_q(rng):
    """Eq. 40 / 44: the subgradient of min(Q_1, Q_2) is routed to the smaller critic."""
    q = rng.standard_normal((2, 7))
    q[1] = q[0] + rng.choice([-1.0, 1.0], 7) * rng.uniform(0.2, 1.0, 7)  # no ties
    g = rng.standard_normal(7)
    route = losses.min_double_q(q)[1]["q"]
    return [check_grad("Eq. 40 min_double_q d_q", lambda: np.sum(losses.min_double_q(q)[0] * g),
                       q, route * g)]


def check_critic_target(rng):
    """Eq. 41: partials of y w.r.t. r, Q_tar, log π_θ(a'|s') and log π_θ̂(a'|s')."""
    n = 6
    logp, logp_old = _log_probs(rng, n)
    inputs = {"r": rng.standard_normal(n), "q_targ": rng.standard_normal(n),
              "logp": logp, "logp_old": logp_old}
    done = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    g = rng.standard_normal(n)

    def y():
        return losses.critic_target(inputs["r"], done, inputs["q_targ"], inputs["logp"],
                                    inputs["logp_old"], 0.7, 0.4, 0.99)

    grads = y()[1]
    return [check_grad(f"Eq. 41 critic_target d_{k}", lambda: np.sum(y()[0] * g), x,
                       grads[k] * g) for k, x in inputs.items()]


def check_critic_target_exact_kl(rng):
    """Eq. 41, KL term in closed form: partials of y w.r.t. r, Q_tar, log π_θ(a'|s') and KL."""
    n = 6
    inputs = {"r": rng.standard_normal(n), "q_targ": rng.standard_normal(n),
              "logp": _log_probs(rng, n)[0], "kl": rng.random(n)}
    done = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    g = rng.standard_normal(n)

    def y():
        return losses.critic_target_exact_kl(inputs["r"], done, inputs["q_targ"],
                                             inputs["logp"], inputs["kl"], 0.7, 0.4, 0.99)

    grads = y()[1]
    return [check_grad(f"Eq. 41 critic_target_exact_kl d_{k}", lambda: np.sum(y()[0] * g), x,
                       grads[k] * g) for k, x in inputs.items()]


def check_critic_loss(rng):
    """Eq. 42: d L / d Q_φj for both critics, the target y held fixed."""
    q, y = rng.standard_normal((2, 6)), rng.standard_normal(6)
    return [check_grad("Eq. 42 critic_loss d_q", lambda: losses.critic_loss(q, y)[0], q,
                       losses.critic_loss(q, y)[1]["q"])]


def check_actor_loss(rng):
    """Eq. 45: partials w.r.t. log π_θ(ã|s), log π_θ̂(ã|s) and Q(s, ã), with and without
    the π_θ̂ term (published code)."""
    out = []
    for old_term in (True, False):
        logp, logp_old = _log_probs(rng, 5)
        inputs = {"logp": logp, "logp_old": logp_old, "q": rng.standard_normal(5)}

        def loss(inputs=inputs, old_term=old_term):
            return losses.actor_loss(inputs["logp"], inputs["logp_old"], inputs["q"], 0.6, 0.3,
                                     old_term)

        grads, tag = loss()[1], "" if old_term else " (no old term)"
        out += [check_grad(f"Eq. 45 actor_loss{tag} d_{k}", lambda loss=loss: loss()[0], x,
                           grads[k]) for k, x in inputs.items()]
    return out


def check_dual_losses(rng):
    """Eq. 47 / 48: dL/dα and dL/dβ, the sample forms of Eq. 16 and 17."""
    logp, logp_old = _log_probs(rng, 8)
    tau, eta = 0.005, -3.0
    d_alpha = losses.alpha_loss(0.8, logp, logp_old, tau)[1]
    d_beta = losses.beta_loss(0.5, logp, eta)[1]
    return [
        _scalar_check("Eq. 47 alpha_loss d_alpha",
                      lambda a: losses.alpha_loss(a, logp, logp_old, tau)[0], 0.8, d_alpha),
        _scalar_check("Eq. 48 beta_loss d_beta",
                      lambda b: losses.beta_loss(b, logp, eta)[0], 0.5, d_beta),
    ]


def check_dual_function(rng):
    """Eq. 15 -> 16, 17: the returned (∂g/∂α, ∂g/∂β) against differences of g."""
    logp, logp_old = _log_probs(rng, 8)
    q = rng.standard_normal(8)
    duals = np.array([0.8, 0.5])

    def g():
        return losses.dual_function(duals[0], duals[1], 0.005, -3.0, q, logp, logp_old)[0]

    analytic = np.array(losses.dual_function(0.8, 0.5, 0.005, -3.0, q, logp, logp_old)[1])
    return [check_grad("Eq. 15 dual_function d_(alpha, beta)", g, duals, analytic, 1e-7)]


def check_trust_entropy_value(rng):
    """Eq. 7 (one-sample form): partials of V w.r.t. Q, log π and log π_old."""
    logp, logp_old = _log_probs(rng, 5)
    inputs = {"q": rng.standard_normal(5), "logp": logp, "logp_old": logp_old}
    g = rng.standard_normal(5)

    def v():
        return losses.trust_entropy_value(inputs["q"], inputs["logp"], inputs["logp_old"],
                                          0.7, 0.2)

    grads = v()[1]
    return [check_grad(f"Eq. 7 trust_entropy_value d_{k}", lambda: np.sum(v()[0] * g), x,
                       grads[k] * g) for k, x in inputs.items()]


# --- the agent's chains, replicated ------------------------------------------------------


def actor_loss_value(actor, old_actor, critic, s, xi, alpha, beta, old_term=True):
    """Eq. 44-45 as a function of the actor's parameters: ã = f_θ(ξ; s), θ̂ and φ fixed."""
    mu, log_std, _ = actor.forward(s)
    mu_old, log_std_old, _ = old_actor.forward(s)
    u, a, logp = dist.sample(mu, log_std, xi, actor.squash)
    logp_old = dist.log_prob_from_u(u, mu_old, log_std_old, actor.squash)
    q_min, _ = losses.min_double_q(critic.forward(s, a)[0])
    return losses.actor_loss(logp, logp_old, q_min, alpha, beta, old_term)[0]


def actor_loss_grad(actor, old_actor, critic, s, xi, alpha, beta, old_term=True):
    """Eq. 13 with the π_θ̂ term: d(Eq. 45)/dθ through ã into Q, log π_θ and log π_θ̂.

    Returns the gradient dict named as ``actor.params``.
    """
    squash = actor.squash
    mu, log_std, cache = actor.forward(s)
    mu_old, log_std_old, _ = old_actor.forward(s)
    u, a, logp = dist.sample(mu, log_std, xi, squash)
    logp_old = dist.log_prob_from_u(u, mu_old, log_std_old, squash)
    q, q_cache = critic.forward(s, a)
    q_min, g_min = losses.min_double_q(q)
    _, g = losses.actor_loss(logp, logp_old, q_min, alpha, beta, old_term)
    _, d_a, _ = critic.backward(g_min["q"] * g["q"], q_cache, need_param_grads=False)
    p_u_old = dist.log_prob_from_u_grads(u, mu_old, log_std_old, squash)[0]  # (N, A)
    d_u_old = g["logp_old"][:, None] * p_u_old
    d_mu, d_log_std = dist.sample_backward(d_a, g["logp"], d_u_old, mu, log_std, xi, u, squash)
    return actor.backward(d_mu, d_log_std, cache)[1]


def critic_loss_value(critic, s, a, y):
    """Eq. 42 as a function of the critics' parameters, y fixed."""
    return losses.critic_loss(critic.forward(s, a)[0], y)[0]


def critic_loss_grad(critic, s, a, y):
    """d(Eq. 42)/dφ for both critics (Eq. 9 times 2, summed over j). Dict as ``params``."""
    q, cache = critic.forward(s, a)
    _, g = losses.critic_loss(q, y)
    return critic.backward(g["q"], cache)[2]


def _actor_problem(rng, obs_dim, act_dim, hidden, n, squash=True):
    actor = dist.GaussianActor(obs_dim, act_dim, hidden, rng, dtype=F64, squash=squash)
    old_actor = actor.clone()
    old_actor.flat[...] += 0.1 * rng.standard_normal(old_actor.flat.shape)  # θ̂ ≠ θ
    critic = TwinQ(obs_dim, act_dim, hidden, rng, dtype=F64)
    return actor, old_actor, critic, rng.standard_normal((n, obs_dim)), rng.standard_normal(
        (n, act_dim))


def check_actor_chain(rng):
    """The full Eq. 45 gradient w.r.t. every actor parameter, element-wise (small nets)."""
    out = []
    for squash in (True, False):
        actor, old_actor, critic, s, xi = _actor_problem(rng, 3, 2, (6, 5), 5, squash)
        grads = actor_loss_grad(actor, old_actor, critic, s, xi, 0.6, 0.3)
        tag = "tanh" if squash else "unsquashed"

        def f(actor=actor, old_actor=old_actor, critic=critic, s=s, xi=xi):
            return actor_loss_value(actor, old_actor, critic, s, xi, 0.6, 0.3)

        out += [check_grad(f"Eq. 45 actor [{tag}] d_{k}", f, p, grads[k], 1e-5)
                for k, p in actor.params.items()]
    return out


def check_critic_chain(rng):
    """The Eq. 42 gradient w.r.t. every parameter of both critics, element-wise."""
    critic = TwinQ(3, 2, (6, 5), rng, dtype=F64)
    s, a, y = rng.standard_normal((5, 3)), rng.uniform(-1, 1, (5, 2)), rng.standard_normal(5)
    grads = critic_loss_grad(critic, s, a, y)
    return [check_grad(f"Eq. 42 critic d_{k}", lambda: critic_loss_value(critic, s, a, y), p,
                       grads[k], 1e-5) for k, p in critic.params.items()]


def check_full_size_chains(rng):
    """Random-direction checks of both gradients with 256x256 networks (Hopper sizes)."""
    actor, old_actor, critic, s, xi = _actor_problem(rng, 11, 3, (256, 256), 8)
    g_actor = actor.net.flatten_grads(actor_loss_grad(actor, old_actor, critic, s, xi, 0.6, 0.3))
    a, y = rng.uniform(-1, 1, (8, 3)), rng.standard_normal(8)
    g_critic = critic.net.flatten_grads(critic_loss_grad(critic, s, a, y))
    return [
        vjp_check("Eq. 45 actor 256x256 d_params",
                  lambda: actor_loss_value(actor, old_actor, critic, s, xi, 0.6, 0.3),
                  actor.flat, g_actor, rng, 1e-5),
        vjp_check("Eq. 42 critic 256x256 d_params", lambda: critic_loss_value(critic, s, a, y),
                  critic.flat, g_critic, rng, 1e-5),
    ]


LOSS_CHECKS = [check_min_double_q, check_critic_target, check_critic_target_exact_kl,
               check_critic_loss, check_actor_loss,
               check_dual_losses, check_dual_function, check_trust_entropy_value,
               check_actor_chain, check_critic_chain, check_full_size_chains]
