"""The closed-form policy (Eq. 10), the actor loss as a KL to it (Eq. 11, 13) and the dual
function at it (Eq. 14-18), on one state where everything can be computed exactly.

Setting: a 1-D unsquashed Gaussian policy N(μ, e^{2ℓ}), a Gaussian old policy
N(M0, S0²) and a quadratic critic Q(a) = −K (a − A_STAR)². The target
π* ∝ π_old^{α/(α+β)} exp(Q/(α+β)) is then a Gaussian (a product of Gaussians). Noise ξ is
standardised to sample mean 0 and variance 1, so every sample average of a quadratic in
u = μ + σξ equals its expectation exactly: sample losses are the analytic ones.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.theory import tabular

M0, S0, K, A_STAR = -0.3, 0.7, 1.5, 0.9
TAU, ETA = 0.005, -1.0
OLD = (M0, float(np.log(S0)))  # the old policy's (mean, log-std)
GRID = np.linspace(-12.0, 12.0, 40_001)


def standard_xi(n, seed=0):
    xi = np.random.default_rng(seed).standard_normal((n, 1))
    return (xi - xi.mean()) / xi.std()


def q_of(a):
    return -K * (a - A_STAR) ** 2


def closed_form(alpha, beta):
    """Mean and variance of π* ∝ N(M0, S0²)^{α/c} exp(−K (a − A*)²/c), c = α + β."""
    precision = (alpha / S0**2 + 2.0 * K) / (alpha + beta)
    mean = (alpha * M0 / S0**2 + 2.0 * K * A_STAR) / (alpha / S0**2 + 2.0 * K)
    return mean, 1.0 / precision


def log_partition(alpha, beta):
    """log ∫ π_old(a)^{α/c} exp(Q(a)/c) da by the trapezoid rule (Eq. 18's integral)."""
    c = alpha + beta
    log_old = dist.gaussian_log_prob(GRID[:, None], np.array([M0]), np.array([np.log(S0)]))
    log_f = alpha / c * log_old + q_of(GRID) / c
    top = log_f.max()
    return float(top + np.log(np.trapezoid(np.exp(log_f - top), GRID)))


def actor_loss_and_grad(mu, log_std, xi, alpha, beta, squash=False, old=OLD,
                        old_term=True):
    """Eq. 45 for one state and its gradient w.r.t. (μ, ℓ) by the agent's chain (Eq. 13)."""
    n = xi.shape[0]
    mu_b, ls_b = np.full((n, 1), mu), np.full((n, 1), log_std)
    mu_old, ls_old = np.full((n, 1), old[0]), np.full((n, 1), old[1])
    u, a, logp = dist.sample(mu_b, ls_b, xi, squash)
    logp_old = dist.log_prob_from_u(u, mu_old, ls_old, squash)
    loss, g = losses.actor_loss(logp, logp_old, q_of(a[:, 0]), alpha, beta, old_term)
    d_a = (g["q"] * -2.0 * K * (a[:, 0] - A_STAR))[:, None]
    d_u_old = g["logp_old"][:, None] * dist.log_prob_from_u_grads(u, mu_old, ls_old, squash)[0]
    d_mu, d_ls = dist.sample_backward(d_a, g["logp"], d_u_old, mu_b, ls_b, xi, u, squash)
    return loss, float(d_mu.sum()), float(d_ls.sum())


@pytest.mark.parametrize(("alpha", "beta"), [(0.8, 0.5), (2.0, 0.1), (0.0, 0.5)])
def test_eq10_gradient_descent_on_eq11_reaches_the_closed_form(alpha, beta):
    xi = standard_xi(200)
    mu, log_std = -1.0, 0.0
    for _ in range(1500):
        _, d_mu, d_ls = actor_loss_and_grad(mu, log_std, xi, alpha, beta)
        mu, log_std = mu - 0.02 * d_mu, log_std - 0.02 * d_ls
    mean, var = closed_form(alpha, beta)
    assert abs(mu - mean) <= 0.01 * abs(mean)
    assert abs(np.exp(2 * log_std) - var) <= 0.01 * var
    assert mu == pytest.approx(mean, rel=1e-8) and np.exp(2 * log_std) == pytest.approx(var,
                                                                                     rel=1e-8)


def test_published_code_actor_loss_targets_exp_q_over_alpha_plus_beta():
    """Without −α log π_θ̂ the actor minimises E[(α+β) log π − Q]: its optimum is
    π ∝ exp(Q/(α+β)), SAC at temperature α+β, whatever the old policy is."""
    alpha, beta, xi = 0.8, 0.5, standard_xi(200)
    mu, log_std = -1.0, 0.0
    for _ in range(1500):
        _, d_mu, d_ls = actor_loss_and_grad(mu, log_std, xi, alpha, beta, old_term=False)
        mu, log_std = mu - 0.02 * d_mu, log_std - 0.02 * d_ls
    assert mu == pytest.approx(A_STAR, rel=1e-8)
    assert np.exp(2 * log_std) == pytest.approx((alpha + beta) / (2 * K), rel=1e-8)
    assert mu != pytest.approx(closed_form(alpha, beta)[0], rel=1e-2)


def test_eq3_eq10_closed_form_maximises_the_lagrangian_over_discrete_policies():
    rng = np.random.default_rng(1)
    q, pi_old = rng.standard_normal(5), rng.dirichlet(np.ones(5))
    alpha, beta = 0.7, 0.4

    def lagrangian(p):  # Eq. 3 at one state, normalisation and ν terms satisfied
        kl = np.sum(p * (np.log(p) - np.log(pi_old)), axis=-1)
        entropy = -np.sum(p * np.log(p), axis=-1)
        return p @ q + alpha * (TAU - kl) + beta * (entropy - ETA)

    best = tabular.improve(q[None], pi_old[None], alpha, beta)[0]
    others = rng.dirichlet(np.ones(5), size=2000)
    assert np.all(lagrangian(others) < lagrangian(best))
    nearby = best * np.exp(1e-3 * rng.standard_normal((200, 5)))
    assert np.all(lagrangian(nearby / nearby.sum(axis=1, keepdims=True)) <= lagrangian(best))


def test_eq4_closed_form_makes_the_lagrangian_stationary():
    """Eq. 4 with ν = 0: Q − (α+β) log π + α log π_old is the same (α+β+λ) for every a."""
    rng = np.random.default_rng(2)
    q, pi_old = rng.standard_normal(6), rng.dirichlet(np.ones(6))
    for alpha, beta in ((0.7, 0.4), (0.0, 1.0), (1.0, 0.0)):
        p = tabular.improve(q[None], pi_old[None], alpha, beta)[0]
        residual = q - (alpha + beta) * np.log(p) + alpha * np.log(pi_old)
        assert np.ptp(residual) < 1e-12
    np.testing.assert_allclose(tabular.improve(q[None], pi_old[None], 0.0, 0.5)[0],
                               np.exp(q / 0.5) / np.exp(q / 0.5).sum())  # α = 0: SAC


def test_eq11_actor_loss_is_the_scaled_kl_to_the_closed_form():
    """(α+β) KL(π_θ ‖ π*) = E[(α+β) log π_θ − α log π_old − Q] + (α+β) log Z."""
    alpha, beta = 0.8, 0.5
    mean, var = closed_form(alpha, beta)
    xi = standard_xi(1000, seed=3)
    for mu, log_std in ((0.0, 0.0), (1.2, -0.7), (-0.5, 0.4)):
        loss, _, _ = actor_loss_and_grad(mu, log_std, xi, alpha, beta)
        kl = float(dist.gaussian_kl(np.array([mu]), np.array([log_std]), np.array([mean]),
                                    np.array([0.5 * np.log(var)])))
        assert loss + (alpha + beta) * log_partition(alpha, beta) == pytest.approx(
            (alpha + beta) * kl, rel=1e-7)


def sample_closed_form(alpha, beta, xi):
    mean, var = closed_form(alpha, beta)
    n = xi.shape[0]
    u, a, logp = dist.sample(np.full((n, 1), mean), np.full((n, 1), 0.5 * np.log(var)), xi,
                             squash=False)
    logp_old = dist.log_prob_from_u(u, np.full((n, 1), M0), np.full((n, 1), np.log(S0)), False)
    return q_of(a[:, 0]), logp, logp_old


def test_eq14_eq15_dual_function_at_the_closed_form_is_the_log_partition_form():
    """At π = π*, α log π_old + Q − (α+β) log π* = (α+β) log Z for every sample (Eq. 36),
    so Eq. 15 equals Eq. 14/18: g = ατ − βη + (α+β) log Z, from any samples."""
    alpha, beta = 0.8, 0.5
    xi = np.random.default_rng(4).standard_normal((50, 1))  # not standardised: no need
    q, logp, logp_old = sample_closed_form(alpha, beta, xi)
    g, _ = losses.dual_function(alpha, beta, TAU, ETA, q, logp, logp_old)
    log_z = log_partition(alpha, beta)
    assert g == pytest.approx(alpha * TAU - beta * ETA + (alpha + beta) * log_z, rel=1e-9)


@pytest.mark.parametrize(("alpha", "beta"), [(0.8, 0.5), (0.3, 1.2)])
def test_eq16_eq17_dual_gradients_are_the_derivatives_of_eq18(alpha, beta):
    """Danskin: ∂g/∂α = τ − KL(π*‖π_old), ∂g/∂β = H(π*) − η, for g of Eq. 18."""

    def g(a, b):
        return a * TAU - b * ETA + (a + b) * log_partition(a, b)

    h = 1e-5
    numeric = ((g(alpha + h, beta) - g(alpha - h, beta)) / (2 * h),
               (g(alpha, beta + h) - g(alpha, beta - h)) / (2 * h))
    q, logp, logp_old = sample_closed_form(alpha, beta, standard_xi(1000, seed=5))
    _, analytic = losses.dual_function(alpha, beta, TAU, ETA, q, logp, logp_old)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6)
    assert losses.alpha_loss(alpha, logp, logp_old, TAU)[1] == pytest.approx(numeric[0],
                                                                              rel=1e-6)
    assert losses.beta_loss(beta, logp, ETA)[1] == pytest.approx(numeric[1], rel=1e-6)


@pytest.mark.parametrize("squash", [False, True])
def test_eq13_trust_region_gradient_is_the_kl_gradient_and_vanishes_at_theta_hat(squash):
    """With α = 1, β = 0 and Q ≡ 0 the chain differentiates mean(log π_θ − log π_θ̂)(ã):
    for standardised ξ that is the exact KL(π_θ‖π_θ̂) (the tanh corrections cancel, same u),
    so its gradient is the KL gradient, zero at θ = θ̂ although each sample's is not."""
    xi = standard_xi(500, seed=6)
    old = (0.2, -0.3)

    def kl_chain(mu, log_std):
        n = xi.shape[0]
        mu_b, ls_b = np.full((n, 1), mu), np.full((n, 1), log_std)
        mu_o, ls_o = np.full((n, 1), old[0]), np.full((n, 1), old[1])
        u, _, _ = dist.sample(mu_b, ls_b, xi, squash)
        p_u_old = dist.log_prob_from_u_grads(u, mu_o, ls_o, squash)[0]
        d_mu, d_ls = dist.sample_backward(None, np.full(n, 1.0 / n), -p_u_old / n, mu_b, ls_b,
                                          xi, u, squash)
        return d_mu[:, 0], d_ls[:, 0]

    d_mu, d_ls = kl_chain(0.7, 0.1)
    exact = dist.gaussian_kl_grads(np.array([0.7]), np.array([0.1]), np.array([old[0]]),
                                   np.array([old[1]]))
    assert d_mu.sum() == pytest.approx(exact[0][0], rel=1e-9)
    assert d_ls.sum() == pytest.approx(exact[1][0], rel=1e-9)
    d_mu, d_ls = kl_chain(*old)
    assert abs(d_mu.sum()) < 1e-12 and abs(d_ls.sum()) < 1e-12
    assert np.std(d_mu * xi.shape[0]) > 0.5 and np.std(d_ls * xi.shape[0]) > 0.5
