"""The tanh-Gaussian policy: gradients, the actor with its log-std clamp, float32.

Derivations: ``derivations/tanh_gaussian.md``, ``softplus_identity.md``, ``gaussian_kl.md``.
Gradient checks are float64 centred differences with max relative error below 1e-6.
Then statistical checks (fixed seeds, tolerances from Monte Carlo standard errors) and
stability properties (hypothesis) for extreme u and log-std at both clamp ends.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.checks.gradcheck import assert_grad, check_grad, vjp_check
from teac_np.core import distributions as dist
from teac_np.core.workspace import Workspace

F64 = np.float64


def _policy_inputs(rng, batch=4, act_dim=3):
    mu = rng.uniform(-1.5, 1.5, (batch, act_dim))
    log_std = rng.uniform(-1.0, 0.5, (batch, act_dim))
    return mu, log_std, rng.standard_normal((batch, act_dim))


# --- the sample path and log π (Eq. 13) --------------------------------------------------


@pytest.mark.parametrize("squash", [True, False])
def test_eq13_sample_path_action_grad(squash):
    """d a/d μ and d a/d ℓ through u = μ + σξ, against differences and the closed form."""
    rng = np.random.default_rng(20)
    mu, log_std, xi = _policy_inputs(rng)
    g_a = rng.standard_normal(mu.shape)

    def f():
        return np.sum(dist.sample(mu, log_std, xi, squash)[1] * g_a)

    u, a, _ = dist.sample(mu, log_std, xi, squash)
    zero = np.zeros(mu.shape[0])
    d_mu, d_ls = dist.sample_backward(g_a, zero, None, mu, log_std, xi, u, squash)
    assert_grad(check_grad("a d_mu", f, mu, d_mu))
    assert_grad(check_grad("a d_log_std", f, log_std, d_ls))
    da_du = 1.0 - a * a if squash else 1.0
    np.testing.assert_allclose(d_mu, g_a * da_du, rtol=1e-12)
    np.testing.assert_allclose(d_ls, g_a * da_du * np.exp(log_std) * xi, rtol=1e-12)


@pytest.mark.parametrize("squash", [True, False])
def test_eq13_log_pi_total_derivative_reparameterised(squash):
    """d log π/dμ = 2 tanh u, d log π/dℓ = 2 tanh(u) σ ξ − 1 (squashed); 0 and −1 if not."""
    rng = np.random.default_rng(21)
    mu, log_std, xi = _policy_inputs(rng)
    g_l = rng.standard_normal(mu.shape[0])

    def f():
        return np.sum(dist.sample(mu, log_std, xi, squash)[2] * g_l)

    u, _, _ = dist.sample(mu, log_std, xi, squash)
    d_mu, d_ls = dist.sample_backward(None, g_l, None, mu, log_std, xi, u, squash)
    assert_grad(check_grad("log π d_mu (total)", f, mu, d_mu))
    assert_grad(check_grad("log π d_log_std (total)", f, log_std, d_ls))
    t = np.tanh(u) if squash else np.zeros_like(u)
    np.testing.assert_allclose(d_mu, g_l[:, None] * 2.0 * t, rtol=1e-10, atol=1e-14)
    expect_ls = g_l[:, None] * (2.0 * t * np.exp(log_std) * xi - 1.0)
    np.testing.assert_allclose(d_ls, expect_ls, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("squash", [True, False])
def test_eq45_log_prob_from_u_partials(squash):
    """Partials of log π_θ̂ evaluated at a given u: ∂/∂u, and ∂/∂μ, ∂/∂ℓ with u held fixed."""
    rng = np.random.default_rng(22)
    mu, log_std, _ = _policy_inputs(rng)
    u = rng.uniform(-2.5, 2.5, mu.shape)
    g = rng.standard_normal(mu.shape[0])

    def f():
        return np.sum(dist.log_prob_from_u(u, mu, log_std, squash) * g)

    d_u, d_mu, d_ls = (d * g[:, None] for d in dist.log_prob_from_u_grads(u, mu, log_std, squash))
    assert_grad(check_grad("old log π d_u", f, u, d_u))
    assert_grad(check_grad("log π d_mu (u fixed)", f, mu, d_mu))
    assert_grad(check_grad("log π d_log_std (u fixed)", f, log_std, d_ls))


def test_eq45_old_policy_term_through_u():
    """d/d(μ, ℓ) of log π_θ̂(a(μ, ℓ)), fed to sample_backward as the extra u-gradient."""
    rng = np.random.default_rng(23)
    mu, log_std, xi = _policy_inputs(rng)
    mu_old, ls_old, _ = _policy_inputs(rng)
    c = rng.standard_normal(mu.shape[0])

    def f():
        u = dist.sample(mu, log_std, xi)[0]
        return np.sum(dist.log_prob_from_u(u, mu_old, ls_old) * c)

    u = dist.sample(mu, log_std, xi)[0]
    d_u_old = c[:, None] * dist.log_prob_from_u_grads(u, mu_old, ls_old)[0]
    zero = np.zeros(mu.shape[0])
    d_mu, d_ls = dist.sample_backward(None, zero, d_u_old, mu, log_std, xi, u)
    assert_grad(check_grad("log π_old(a) d_mu", f, mu, d_mu))
    assert_grad(check_grad("log π_old(a) d_log_std", f, log_std, d_ls))


def test_log_prob_from_u_is_change_of_variables():
    """log π(a) = log N(atanh a; μ, σ²) − Σ log(1 − a²), evaluated from u without atanh."""
    rng = np.random.default_rng(24)
    mu, log_std, xi = _policy_inputs(rng, batch=50)
    u, a, logp = dist.sample(mu, log_std, xi)
    sigma, u_back = np.exp(log_std), np.arctanh(a)
    log_n = -0.5 * ((u_back - mu) / sigma) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    np.testing.assert_allclose(logp, np.sum(log_n - np.log(1.0 - a * a), axis=-1), rtol=1e-9)
    np.testing.assert_allclose(dist.log_prob_from_u(u, mu, log_std), logp, rtol=1e-15)


def test_tanh_log_det_grad():
    rng = np.random.default_rng(25)
    u = rng.uniform(-3.0, 3.0, (4, 3))
    g = rng.standard_normal(4)

    def f():
        return np.sum(dist.tanh_log_det(u) * g)

    assert_grad(check_grad("log|det| d_u", f, u, dist.tanh_log_det_grad(u) * g[:, None]))


@pytest.mark.parametrize("arg", ["mu_p", "log_std_p", "mu_q", "log_std_q"])
def test_eq2_gaussian_kl_grad(arg):
    rng = np.random.default_rng(26)
    names = ("mu_p", "log_std_p", "mu_q", "log_std_q")
    mu_p, ls_p, _ = _policy_inputs(rng)
    mu_q, ls_q, _ = _policy_inputs(rng)
    args = dict(zip(names, (mu_p, ls_p, mu_q, ls_q), strict=True))
    g = rng.standard_normal(mu_p.shape[0])

    def f():
        return np.sum(dist.gaussian_kl(*args.values()) * g)

    grads = dict(zip(names, dist.gaussian_kl_grads(*args.values()), strict=True))
    assert_grad(check_grad(f"KL d_{arg}", f, args[arg], grads[arg] * g[:, None]))


# --- the actor: heads, log-std clamp, full size -------------------------------------------


def _clamped_actor(rng, safe_input):
    """An actor (A = 3) whose log-std head is above the max (dim 0), below the min (dim 1)
    and inside the range (dim 2) on every row of the returned states."""
    actor = dist.GaussianActor(4, 3, (6, 5), rng, dtype=F64)
    actor.params["b2"][3] += 40.0
    actor.params["b2"][4] -= 40.0
    s = safe_input(actor.net, rng, (5, 4))
    raw = actor.net.forward(s)[0][:, 3:]
    assert np.all(raw[:, 0] > 2.0) and np.all(raw[:, 1] < -20.0)
    assert np.all((raw[:, 2] > -20.0) & (raw[:, 2] < 2.0))
    return actor, s


def test_actor_backward_log_std_clamp(safe_input):
    """A clamped log-std output gets zero gradient; an inside one gets the chain rule's."""
    rng = np.random.default_rng(27)
    actor, s = _clamped_actor(rng, safe_input)
    g_mu, g_ls = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    mu, log_std0, cache = actor.forward(s)
    assert np.all(log_std0[:, 0] == 2.0) and np.all(log_std0[:, 1] == -20.0)
    d_s, grads = _actor_grads(actor, g_mu, g_ls, cache)
    assert np.all(grads["b2"][3:5] == 0.0) and np.all(grads["W2"][:, 3:5] == 0.0)
    assert np.all(g_ls[:, :2].sum(axis=0) != 0.0)  # so the zeros above are the clamp's
    np.testing.assert_allclose(grads["b2"][5], g_ls[:, 2].sum(), rtol=1e-12)
    np.testing.assert_allclose(grads["b2"][:3], g_mu.sum(axis=0), rtol=1e-12)

    def f():  # minus the constant ⟨ℓ0, g_ls⟩ (|f| ~ 60), whose rounding would swamp h
        mu, log_std, _ = actor.forward(s)
        return np.sum(mu * g_mu) + np.sum((log_std - log_std0) * g_ls)

    assert_grad(check_grad("actor d_state", f, s, d_s))
    for name, p in actor.params.items():
        assert_grad(check_grad(f"actor d_{name}", f, p, grads[name]))


def _actor_sample_objective(actor, s, xi, g_a, g_l):
    def f():
        mu, log_std, _ = actor.forward(s)
        _, a, logp = dist.sample(mu, log_std, xi)
        return np.sum(a * g_a) + np.sum(logp * g_l)

    mu, log_std, cache = actor.forward(s)
    u, _, _ = dist.sample(mu, log_std, xi)
    d_mu, d_ls = dist.sample_backward(g_a, g_l, None, mu, log_std, xi, u)
    return f, _actor_grads(actor, d_mu, d_ls, cache)


def _actor_grads(actor, d_mu, d_ls, cache):
    """d_s (through the trunk's input_grad, with the clamp mask) and the named d_params."""
    net_cache, inside = cache
    d_s = actor.net.input_grad(np.concatenate([d_mu, d_ls * inside], axis=-1), net_cache)
    return d_s, actor.net.named(actor.param_grad(d_mu, d_ls, cache))


def test_eq13_actor_backward_through_sample_and_clamp(safe_input):
    """⟨g_a, a⟩ + ⟨g_l, log π⟩ back to every actor parameter, log-std clamped at the max.

    (At the min, σ = e^-20 and u − μ is below μ's rounding error, so differences of log π
    there are noise; the clamp at the min is covered by the test above.)
    """
    rng = np.random.default_rng(28)
    actor = dist.GaussianActor(4, 3, (6, 5), rng, dtype=F64)
    actor.params["b2"][3] += 40.0
    s = safe_input(actor.net, rng, (5, 4))
    xi, g_a, g_l = rng.standard_normal((5, 3)), rng.standard_normal((5, 3)), rng.standard_normal(5)
    f, (d_s, grads) = _actor_sample_objective(actor, s, xi, g_a, g_l)
    assert np.all(actor.forward(s)[1][:, 0] == 2.0)
    assert_grad(check_grad("actor+sample d_state", f, s, d_s))
    for name, p in actor.params.items():
        assert_grad(check_grad(f"actor+sample d_{name}", f, p, grads[name]))


def test_actor_full_size_256x256_vjp(safe_input):
    rng = np.random.default_rng(29)
    actor = dist.GaussianActor(11, 3, (256, 256), rng, dtype=F64)
    s = safe_input(actor.net, rng, (8, 11), margin=1e-5)
    xi, g_a, g_l = rng.standard_normal((8, 3)), rng.standard_normal((8, 3)), rng.standard_normal(8)
    f, (_, grads) = _actor_sample_objective(actor, s, xi, g_a, g_l)
    flat_grad = actor.net.flat.copy()
    for name, view in actor.net.named(flat_grad).items():
        view[...] = grads[name]
    assert_grad(vjp_check("actor 256x256 d_params", f, actor.flat, flat_grad, rng))
    assert_grad(vjp_check("actor 256x256 d_params (2nd v)", f, actor.flat, flat_grad, rng))


def test_actor_cache_rows_equals_separate_forward():
    """The agent's pattern: forward on [s; s'], backward on the s rows only."""
    rng = np.random.default_rng(30)
    actor = dist.GaussianActor(5, 2, (16, 16), rng, dtype=F64)
    actor.params["b2"][2] += 3.0  # some rows clamp at the max: the mask is sliced too
    n = 6
    stacked = rng.standard_normal((2 * n, 5))
    _, _, cache = actor.forward(stacked)
    _, _, cache_sep = actor.forward(stacked[:n])
    g_mu, g_ls = rng.standard_normal((n, 2)), rng.standard_normal((n, 2))
    rows = actor.cache_rows(cache, slice(0, n))
    d_s_rows, grads_rows = _actor_grads(actor, g_mu, g_ls, rows)
    d_s_sep, grads_sep = _actor_grads(actor, g_mu, g_ls, cache_sep)
    np.testing.assert_allclose(d_s_rows, d_s_sep, rtol=1e-12, atol=1e-14)
    for name in actor.params:
        np.testing.assert_allclose(grads_rows[name], grads_sep[name], rtol=1e-12, atol=1e-14,
                                   err_msg=f"d_{name}")


def test_actor_predict_and_workspace_match_forward():
    rng = np.random.default_rng(32)
    actor = dist.GaussianActor(5, 2, (16, 16), rng, dtype=F64)
    actor.params["b2"][2] += 3.0  # clamp some log-stds at the max
    s, g_mu, g_ls = (rng.standard_normal(shape) for shape in ((6, 5), (6, 2), (6, 2)))
    mu, log_std, cache = actor.forward(s)
    mu_p, log_std_p = actor.predict(s)
    np.testing.assert_allclose(mu_p, mu, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(log_std_p, log_std, rtol=1e-12, atol=1e-14)
    work = Workspace()
    for _ in range(2):
        mu_w, log_std_w, cache_w = actor.forward(s, work)
        np.testing.assert_array_equal(mu_w, mu)
        np.testing.assert_array_equal(log_std_w, log_std)
        out = np.empty_like(actor.flat)
        assert actor.param_grad(g_mu, g_ls, cache_w, out=out, work=work) is out
        np.testing.assert_array_equal(out, actor.param_grad(g_mu, g_ls, cache))


def test_float32_forward_matches_float64_actor():
    rng = np.random.default_rng(31)
    actor = dist.GaussianActor(11, 3, (256, 256), rng)
    s = rng.standard_normal((32, 11)).astype(np.float32)
    xi = rng.standard_normal((32, 3)).astype(np.float32)
    mu32, ls32, _ = actor.forward(s)
    mu64, ls64, _ = actor.astype(F64).forward(s.astype(F64))
    a32, a64 = dist.sample(mu32, ls32, xi)[1], dist.sample(mu64, ls64, xi.astype(F64))[1]
    assert actor.flat.dtype == np.float32
    for name, x32, x64 in (("mu", mu32, mu64), ("log_std", ls32, ls64), ("a", a32, a64)):
        assert x32.dtype == np.float32, name
        rel = np.max(np.abs(x32.astype(F64) - x64)) / np.max(np.abs(x64))
        assert rel < 1e-5, f"{name}: {rel:.2e}"


def test_actor_init_same_seed_same_weights():
    def build(seed):
        return dist.GaussianActor(5, 2, (16, 16), np.random.default_rng(seed)).flat

    np.testing.assert_array_equal(build(1), build(1))
    assert not np.allclose(build(1), build(2))
