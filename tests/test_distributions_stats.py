"""Statistical and stability tests of the tanh-Gaussian policy (teac_np.core.distributions):
Monte Carlo against numerical integrals, and hypothesis property tests for NaN/inf."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from teac_np.core import distributions as dist

F64 = np.float64


def _policy_inputs(rng, batch=4, act_dim=3):
    mu = rng.uniform(-1.5, 1.5, (batch, act_dim))
    log_std = rng.uniform(-1.0, 0.5, (batch, act_dim))
    return mu, log_std, rng.standard_normal((batch, act_dim))


# --- statistics (fixed seeds; tolerances are 4 Monte Carlo standard errors) --------------

N_MC = 200_000


def _squashed_density_grid(mu, log_std, n=400_001):
    """p(a) = N(atanh a; μ, σ²) / (1 − a²) on a fine grid of (−1, 1), written independently
    of the code under test (change of variables, |du/da| = 1/(1 − a²))."""
    a = np.linspace(-1.0, 1.0, n)[1:-1]
    sigma = np.exp(log_std)
    gauss = np.exp(-0.5 * ((np.arctanh(a) - mu) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
    return a, gauss / (1.0 - a * a)


def _grid_entropy(mu, log_std, n):
    a, p = _squashed_density_grid(mu, log_std, n)
    p_log_p = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    return -np.trapezoid(p_log_p, a)


def test_eq2_squashed_entropy_mc_matches_numerical_integral():
    """−mean log π over 200k samples = −∫ p log p da of the density of a = tanh(u) (1-D)."""
    mu, log_std = np.array([0.4]), np.array([-0.3])
    h_grid = _grid_entropy(mu[0], log_std[0], 400_001)
    grid_err = abs(h_grid - _grid_entropy(mu[0], log_std[0], 200_001))
    xi = np.random.default_rng(40).standard_normal((N_MC, 1))
    logp = dist.sample(mu, log_std, xi)[2]
    h_mc, se = -np.mean(logp), np.std(logp) / np.sqrt(N_MC)
    assert grid_err < 1e-6 and se < 5e-3
    assert abs(h_mc - h_grid) < 4 * se + grid_err, (h_mc, h_grid, se)
    # the tanh correction matters: the Gaussian's entropy is far outside that band
    assert abs(dist.gaussian_entropy(log_std) - h_grid) > 50 * se


def test_squashed_density_integrates_to_one():
    mu, log_std = np.array([0.4]), np.array([-0.3])
    a = np.linspace(-1.0, 1.0, 400_001)[1:-1]
    logp = dist.log_prob_from_u(np.arctanh(a)[:, None], mu, log_std)
    assert abs(np.trapezoid(np.exp(logp), a) - 1.0) < 1e-6
    no_correction = dist.gaussian_log_prob(np.arctanh(a)[:, None], mu, log_std)
    assert abs(np.trapezoid(np.exp(no_correction), a) - 1.0) > 0.1
    np.testing.assert_allclose(np.exp(logp), _squashed_density_grid(0.4, -0.3)[1], rtol=1e-9)


def test_eq2_gaussian_kl_of_itself_is_zero_with_zero_gradient():
    mu, log_std, _ = _policy_inputs(np.random.default_rng(41), batch=16)
    np.testing.assert_allclose(dist.gaussian_kl(mu, log_std, mu, log_std), 0.0, atol=1e-15)
    for g in dist.gaussian_kl_grads(mu, log_std, mu, log_std):
        np.testing.assert_allclose(g, 0.0, atol=1e-15)
    assert np.all(dist.gaussian_kl(mu, log_std, mu + 0.1, log_std) > 0)


def test_eq2_gaussian_kl_closed_form_by_hand():
    # KL(N(0, 1) ‖ N(1, 2²)) = log 2 + (1 + 1) / 8 − 1/2
    kl = dist.gaussian_kl(np.zeros(1), np.zeros(1), np.ones(1), np.log([2.0]))
    np.testing.assert_allclose(kl, np.log(2.0) - 0.25, rtol=1e-14)


@pytest.mark.parametrize("squash", [True, False])
def test_eq2_gaussian_kl_matches_monte_carlo(squash):
    """E_p[log p − log q] from samples; squashed, the tanh terms cancel (a bijection)."""
    rng = np.random.default_rng(42)
    mu_p, ls_p = np.array([0.3, -0.5, 1.0]), np.array([-0.4, 0.1, -1.0])
    mu_q, ls_q = np.array([0.1, -0.2, 0.7]), np.array([-0.2, 0.0, -0.8])
    u, _, logp = dist.sample(mu_p, ls_p, rng.standard_normal((N_MC, 3)), squash)
    diff = logp - dist.log_prob_from_u(u, mu_q, ls_q, squash)
    kl, se = dist.gaussian_kl(mu_p, ls_p, mu_q, ls_q), np.std(diff) / np.sqrt(N_MC)
    assert kl > 20 * se  # a non-trivial KL
    assert abs(np.mean(diff) - kl) < 4 * se, (np.mean(diff), kl, se)


def test_eq2_gaussian_entropy_matches_mean_neg_log_prob():
    rng = np.random.default_rng(43)
    mu, log_std = np.array([0.5, -1.0]), np.array([0.3, -1.5])
    u = mu + np.exp(log_std) * rng.standard_normal((N_MC, 2))
    neg_logp = -dist.gaussian_log_prob(u, mu, log_std)
    se = np.std(neg_logp) / np.sqrt(N_MC)
    assert abs(np.mean(neg_logp) - dist.gaussian_entropy(log_std)) < 4 * se
    np.testing.assert_allclose(dist.gaussian_entropy(np.zeros(1)),
                               0.5 * np.log(2 * np.pi * np.e), rtol=1e-15)


# --- stability (hypothesis): |u| up to 50, log-std at both clamp ends and between --------

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)
SHAPE = (4, 3)
U = hnp.arrays(F64, SHAPE, elements=st.floats(-50.0, 50.0))
LOG_STD = hnp.arrays(F64, SHAPE, elements=st.one_of(st.sampled_from([-20.0, 2.0]),
                                                    st.floats(-20.0, 2.0)))
XI = hnp.arrays(F64, SHAPE, elements=st.floats(-4.0, 4.0))
DTYPES = pytest.mark.parametrize("dtype", [np.float64, np.float32])


def _all_finite(*arrays):
    return all(np.all(np.isfinite(x)) for x in arrays)


@DTYPES
@SETTINGS
@given(u=U, mu=U, log_std=LOG_STD)
def test_log_prob_and_partials_finite(dtype, u, mu, log_std):
    u, mu, log_std = (x.astype(dtype) for x in (u, mu, log_std))
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        logp = dist.log_prob_from_u(u, mu, log_std)
        grads = dist.log_prob_from_u_grads(u, mu, log_std)
    assert _all_finite(logp, *grads)


@DTYPES
@SETTINGS
@given(u=U, log_std=LOG_STD, xi=XI, mu_old=U, ls_old=LOG_STD)
def test_sample_and_sample_backward_finite(dtype, u, log_std, xi, mu_old, ls_old):
    u, log_std, xi, mu_old, ls_old = (x.astype(dtype) for x in (u, log_std, xi, mu_old, ls_old))
    mu = u - np.exp(log_std) * xi  # so that the sample's u is (about) the drawn one
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        u_s, a, logp = dist.sample(mu, log_std, xi)
        d_u_old = dist.log_prob_from_u_grads(u_s, mu_old, ls_old)[0]
        d_mu, d_ls = dist.sample_backward(np.ones_like(a), np.ones_like(logp), d_u_old,
                                          mu, log_std, xi, u_s)
    assert _all_finite(u_s, a, logp, d_mu, d_ls)
    assert np.all(np.abs(a) <= 1.0)


@SETTINGS
@given(u=hnp.arrays(F64, SHAPE, elements=st.floats(-5.0, 5.0)))
def test_tanh_log_det_equals_naive_where_finite(u):
    naive = np.sum(np.log(1.0 - np.tanh(u) ** 2), axis=-1)
    np.testing.assert_allclose(dist.tanh_log_det(u), naive, rtol=0, atol=1e-10)


def test_tanh_log_det_finite_where_naive_is_not():
    u = np.array([[20.0], [-30.0], [50.0], [-400.0]])
    with np.errstate(divide="ignore"):
        naive = np.log(1.0 - np.tanh(u[:, 0]) ** 2)
    assert np.all(np.isneginf(naive))  # 1 − tanh² u rounds to 0
    np.testing.assert_allclose(dist.tanh_log_det(u), 2.0 * (np.log(2.0) - np.abs(u[:, 0])),
                               rtol=1e-14)

