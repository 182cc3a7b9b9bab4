"""The registered gradient checks: each builds a small float64 problem and checks it.

Used by the report (``teac-np gradcheck``) and by the tests, so both check the same things.
Every function takes a ``numpy.random.Generator`` and returns a list of ``CheckResult``.
Inputs are non-zero and non-symmetric; ReLU pre-activations are kept away from 0.
"""

from __future__ import annotations

import numpy as np

from teac_np.checks.gradcheck import check_grad, vjp_check
from teac_np.checks.loss_checks import LOSS_CHECKS
from teac_np.checks.ppo_checks import PPO_CHECKS
from teac_np.core import distributions as dist
from teac_np.core import layers, nn

F64 = np.float64


def _away_from_zero(rng, shape, margin=0.1):
    x = rng.uniform(margin, 1.5, size=shape)
    return x * rng.choice([-1.0, 1.0], size=shape)


def check_linear(rng):
    x, W, b = rng.standard_normal((4, 3)), rng.standard_normal((3, 5)), rng.standard_normal(5)
    g = rng.standard_normal((4, 5))

    def f():
        return np.sum(layers.linear_forward(x, W, b)[0] * g)

    d_x, d_W, d_b = layers.linear_backward(g, layers.linear_forward(x, W, b)[1])
    return [check_grad("linear d_x", f, x, d_x), check_grad("linear d_W", f, W, d_W),
            check_grad("linear d_b", f, b, d_b)]


def check_activations(rng):
    out = []
    for name in ("relu", "tanh"):
        fwd, bwd = layers.ACTIVATIONS[name]
        x = _away_from_zero(rng, (4, 5))
        g = rng.standard_normal((4, 5))
        d_x = bwd(g, fwd(x)[1])

        def f(fwd=fwd, x=x, g=g):
            return np.sum(fwd(x)[0] * g)

        out.append(check_grad(f"{name} d_x", f, x, d_x))
    return out


def _relu_safe_mlp(sizes, rng, ensemble=None, activation="relu"):
    """A float64 MLP whose hidden pre-activations on ``x`` are at least 0.05 from zero."""
    net = nn.MLP(sizes, rng, activation=activation, ensemble=ensemble, dtype=F64)
    for i in range(net.n_layers):
        net.params[f"b{i}"][...] += 0.3 * rng.choice([-1.0, 1.0], size=net.params[f"b{i}"].shape)
    return net


def _safe_input(net, rng, batch, in_dim):
    for _ in range(500):
        x = rng.standard_normal((batch, in_dim))
        h, ok = x, True
        for i in range(net.n_layers - 1):
            h = h @ net.params[f"W{i}"] + net.params[f"b{i}"]
            ok &= bool(np.all(np.abs(h) > 0.02))
            h = np.maximum(h, 0)
        if ok:
            return x
    raise RuntimeError("could not find an input away from the ReLU kinks")


def check_mlp(rng):
    out = []
    for act in ("relu", "tanh"):
        net = _relu_safe_mlp((4, 6, 5, 3), rng, activation=act)
        x = _safe_input(net, rng, 5, 4)
        g = rng.standard_normal((5, 3))
        _, cache = net.forward(x)
        d_x, grads = net.input_grad(g, cache), net.named(net.param_grad(g, cache))

        def f(net=net, x=x, g=g):
            return np.sum(net.forward(x)[0] * g)

        out.append(check_grad(f"mlp[{act}] d_input", f, x, d_x))
        for name, p in net.params.items():
            out.append(check_grad(f"mlp[{act}] d_{name}", f, p, grads[name]))
    return out


def check_twin_q(rng):
    q = nn.TwinQ(5, 3, (7, 6), rng, dtype=F64)
    for i in range(q.net.n_layers):
        q.params[f"b{i}"][...] += 0.3 * rng.choice([-1.0, 1.0], size=q.params[f"b{i}"].shape)
    x = _safe_input(q.net, rng, 4, 8)
    s, a = x[:, :5].copy(), x[:, 5:].copy()
    g = rng.standard_normal((2, 4))
    _, cache = q.forward(s, a)
    d_a, grads = q.action_grad(g, cache), q.net.named(q.param_grad(g, cache))

    def f():
        return np.sum(q.forward(s, a)[0] * g)

    out = [check_grad("twin Q d_action", f, a, d_a)]
    out += [check_grad(f"twin Q d_{n}", f, p, grads[n]) for n, p in q.params.items()]
    return out


def _actor_inputs(rng, batch=4, act_dim=3):
    mu = rng.uniform(-1.5, 1.5, (batch, act_dim))
    log_std = rng.uniform(-1.0, 0.5, (batch, act_dim))
    xi = rng.standard_normal((batch, act_dim))
    return mu, log_std, xi


def check_sample_path(rng):
    """Gradient of ⟨g_a, a⟩ + ⟨g_l, log π⟩ w.r.t. μ and ℓ through u = μ + σξ: squashed,
    unsquashed, and squashed with the ε of Stable-Baselines3's tanh correction."""
    out = []
    for squash, eps in ((True, 0.0), (False, 0.0), (True, 0.05)):
        mu, log_std, xi = _actor_inputs(rng)
        g_a, g_l = rng.standard_normal(mu.shape), rng.standard_normal(mu.shape[0])

        def f(mu=mu, log_std=log_std, xi=xi, g_a=g_a, g_l=g_l, squash=squash, eps=eps):
            _, a, logp = dist.sample(mu, log_std, xi, squash, eps)
            return np.sum(a * g_a) + np.sum(logp * g_l)

        u, _, _ = dist.sample(mu, log_std, xi, squash, eps)
        d_mu, d_ls = dist.sample_backward(g_a, g_l, None, mu, log_std, xi, u, squash, eps)
        tag = ("tanh-Gaussian" if squash else "Gaussian") + (f" (ε = {eps})" if eps else "")
        out += [check_grad(f"{tag} sample d_mu", f, mu, d_mu),
                check_grad(f"{tag} sample d_log_std", f, log_std, d_ls)]
    return out


def check_log_prob(rng):
    """log π from u: partial derivatives w.r.t. u, μ and ℓ (the old-policy density)."""
    mu, log_std, _ = _actor_inputs(rng)
    u = rng.uniform(-2.0, 2.0, mu.shape)
    g = rng.standard_normal(mu.shape[0])

    out = []
    for eps in (0.0, 0.05):  # the exact correction, and one with ε (tanh_eps)
        def f(eps=eps):
            return np.sum(dist.log_prob_from_u(u, mu, log_std, eps=eps) * g)

        grads = dist.log_prob_from_u_grads(u, mu, log_std, eps=eps)
        d_u, d_mu, d_ls = (d * g[:, None] for d in grads)
        tag = f" (ε = {eps})" if eps else ""
        out += [check_grad(f"old-policy log π d_u{tag}", f, u, d_u),
                check_grad(f"log π d_mu (u fixed){tag}", f, mu, d_mu),
                check_grad(f"log π d_log_std (u fixed){tag}", f, log_std, d_ls)]
    return out


def check_kl(rng):
    mu_p, ls_p, _ = _actor_inputs(rng)
    mu_q, ls_q, _ = _actor_inputs(rng)
    g = rng.standard_normal(mu_p.shape[0])

    def f():
        return np.sum(dist.gaussian_kl(mu_p, ls_p, mu_q, ls_q) * g)

    grads = [d * g[:, None] for d in dist.gaussian_kl_grads(mu_p, ls_p, mu_q, ls_q)]
    names = ("mu_p", "log_std_p", "mu_q", "log_std_q")
    arrays = (mu_p, ls_p, mu_q, ls_q)
    return [check_grad(f"Gaussian KL d_{n}", f, x, d) for n, x, d in zip(names, arrays, grads,
                                                                         strict=True)]


def check_actor_full_size(rng):
    """Random-direction check of a full-size (256x256) actor's parameter gradient."""
    actor = dist.GaussianActor(11, 3, (256, 256), rng, dtype=F64)
    s = rng.standard_normal((8, 11))
    xi = rng.standard_normal((8, 3))
    g_a = rng.standard_normal((8, 3))

    def f():
        mu, ls, _ = actor.forward(s)
        _, a, logp = dist.sample(mu, ls, xi)
        return np.sum(a * g_a) + np.sum(logp)

    mu, ls, cache = actor.forward(s)
    u, _, _ = dist.sample(mu, ls, xi)
    d_mu, d_ls = dist.sample_backward(g_a, np.ones(8), None, mu, ls, xi, u)
    return [vjp_check("actor 256x256 d_params", f, actor.flat,
                      actor.param_grad(d_mu, d_ls, cache), rng)]


FOUNDATION_CHECKS = [check_linear, check_activations, check_mlp, check_twin_q,
                     check_sample_path, check_log_prob, check_kl, check_actor_full_size]


def run_all(seed=0):
    """Every registered check, in order."""
    checks = FOUNDATION_CHECKS + LOSS_CHECKS + PPO_CHECKS
    results = []
    for check in checks:
        results += check(np.random.default_rng(seed))
    return results
