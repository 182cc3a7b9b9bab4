"""Finite-difference checks of the TEAC losses and of the agent's gradient chains (float64).

Each ``check_*`` takes a ``numpy.random.Generator`` and returns a list of ``CheckResult``;
``LOSS_CHECKS`` is appended to the report of ``suite.run_all``. A loss partial is checked
through a random weighting ⟨g, f(x)⟩, so every element is tested. The chain checks run the
agent's own Eq. 45 actor gradient (Eq. 13 with the π_θ̂ term) and Eq. 42 critic gradient,
``TEACAgent.actor_loss_grad`` and ``critic_loss_grad``, on small networks element-wise and
on full-size (256x256) networks along one direction.
"""

from __future__ import annotations

import numpy as np

from teac_np.checks.gradcheck import check_grad, vjp_check
from teac_np.core import losses
from teac_np.core.agent import TEACAgent
from teac_np.training.config import make_config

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
    return [check_grad(f"Eq. 42 critic_loss{' with ½' if half else ''} d_q",
                       lambda half=half: losses.critic_loss(q, y, half)[0], q,
                       losses.critic_loss(q, y, half)[1]["q"]) for half in (False, True)]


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


# --- the agent's own chains -------------------------------------------------------------


def _agent(rng, obs_dim, act_dim, hidden, squash=True):
    """A float64 TEAC agent whose θ̂ differs from θ, so Eq. 45's π_θ̂ term has a gradient."""
    config = make_config(dtype="float64", hidden=hidden, squash=squash)
    agent = TEACAgent(obs_dim, act_dim, config, rng)
    agent.old_actor.flat[...] += 0.1 * rng.standard_normal(agent.old_actor.flat.shape)
    return agent


def check_actor_chain(rng):
    """The full Eq. 45 gradient (Eq. 13) w.r.t. every actor parameter, element-wise, as
    ``TEACAgent.actor_loss_grad`` computes it with small networks."""
    out = []
    for squash in (True, False):
        agent = _agent(rng, 3, 2, (6, 5), squash)
        s, xi = rng.standard_normal((5, 3)), rng.standard_normal((5, 2))
        grads = agent.actor.net.named(agent.actor_loss_grad(s, xi, 0.6, 0.3)[1].copy())
        tag = "tanh" if squash else "unsquashed"

        def f(agent=agent, s=s, xi=xi):
            return agent.actor_loss_grad(s, xi, 0.6, 0.3)[0]

        out += [check_grad(f"Eq. 45 actor [{tag}] d_{k}", f, p, grads[k], 1e-5)
                for k, p in agent.actor.params.items()]
    return out


def check_critic_chain(rng):
    """The Eq. 42 gradient w.r.t. every parameter of both critics, element-wise, as
    ``TEACAgent.critic_loss_grad`` computes it."""
    agent = _agent(rng, 3, 2, (6, 5))
    s, a, y = rng.standard_normal((5, 3)), rng.uniform(-1, 1, (5, 2)), rng.standard_normal(5)
    grads = agent.critic.net.named(agent.critic_loss_grad(s, a, y)[1].copy())
    return [check_grad(f"Eq. 42 critic d_{k}", lambda: agent.critic_loss_grad(s, a, y)[0], p,
                       grads[k], 1e-5) for k, p in agent.critic.params.items()]


def check_full_size_chains(rng):
    """Random-direction checks of both gradients with 256x256 networks (Hopper sizes)."""
    agent = _agent(rng, 11, 3, (256, 256))
    s, xi = rng.standard_normal((8, 11)), rng.standard_normal((8, 3))
    a, y = rng.uniform(-1, 1, (8, 3)), rng.standard_normal(8)
    g_actor = agent.actor_loss_grad(s, xi, 0.6, 0.3)[1].copy()
    g_critic = agent.critic_loss_grad(s, a, y)[1].copy()
    return [
        vjp_check("Eq. 45 actor 256x256 d_params",
                  lambda: agent.actor_loss_grad(s, xi, 0.6, 0.3)[0], agent.actor.flat, g_actor,
                  rng, 1e-5),
        vjp_check("Eq. 42 critic 256x256 d_params", lambda: agent.critic_loss_grad(s, a, y)[0],
                  agent.critic.flat, g_critic, rng, 1e-5),
    ]


LOSS_CHECKS = [check_min_double_q, check_critic_target, check_critic_target_exact_kl,
               check_critic_loss, check_actor_loss,
               check_dual_losses, check_dual_function, check_trust_entropy_value,
               check_actor_chain, check_critic_chain, check_full_size_chains]
