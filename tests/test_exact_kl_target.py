"""Eq. 41 with the KL term in closed form (``target_kl = "exact"``).

The paper's target carries α [log π_θ(a'|s') − log π_θ̂(a'|s')] at one sampled a'; its mean
over a' ~ π_θ(·|s') is KL(π_θ(·|s') ‖ π_θ̂(·|s')). These tests check that mean by Monte
Carlo, the exact target's partials, and that the agent's critic step uses the exact form.
The KL below is written out here, not taken from ``teac_np.core.distributions``.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_agent import N, fd_critic_check, make_agent, policy_sample, run_update, twin_min

from teac_np.checks.gradcheck import assert_grad
from teac_np.checks.loss_checks import check_critic_target_exact_kl
from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.training.config import make_config


def kl_written_out(mu_p, ls_p, mu_q, ls_q):
    """Σ_j [ℓ_q − ℓ_p + (σ_p² + (μ_p − μ_q)²) / (2σ_q²) − ½] per row."""
    var_p, var_q = np.exp(2 * ls_p), np.exp(2 * ls_q)
    return np.sum(ls_q - ls_p + (var_p + (mu_p - mu_q) ** 2) / (2 * var_q) - 0.5, axis=-1)


def test_eq41_exact_kl_target_is_the_monte_carlo_mean_of_the_sample_form():
    rng = np.random.default_rng(0)
    n, a_dim, m = 4, 3, 40_000
    mu, ls = rng.normal(0, 0.5, (n, a_dim)), rng.normal(-0.5, 0.3, (n, a_dim))
    mu_old, ls_old = mu + rng.normal(0, 0.3, (n, a_dim)), ls + rng.normal(0, 0.2, (n, a_dim))
    r, q, done = rng.standard_normal(n), rng.standard_normal(n), np.array([0.0, 0, 1, 0])
    alpha, beta, gamma = 0.7, 0.4, 0.99
    xi = rng.standard_normal((m, n, a_dim))
    u, _, logp = dist.sample(mu, ls, xi)  # (m, n)
    logp_old = dist.log_prob_from_u(u, mu_old, ls_old)
    y_sample, _ = losses.critic_target(r, done, q, logp, logp_old, alpha, beta, gamma)
    kl = kl_written_out(mu, ls, mu_old, ls_old)
    # Same a' for the entropy part in both forms: only the KL part differs.
    y_exact, _ = losses.critic_target_exact_kl(r, done, q, logp, kl, alpha, beta, gamma)
    diff = y_sample - y_exact  # (m, n): γ(1−d) α (log-ratio − KL), mean zero
    stderr = diff.std(axis=0) / np.sqrt(m)
    assert np.all(np.abs(diff.mean(axis=0)) < 4 * stderr + 1e-12), (diff.mean(0), stderr)
    assert np.all(diff.std(axis=0)[done == 0] > 0.01)  # the sample form does carry noise
    np.testing.assert_allclose(dist.gaussian_kl(mu, ls, mu_old, ls_old), kl, rtol=1e-12)


def test_eq41_exact_kl_target_partials_match_finite_differences():
    results = check_critic_target_exact_kl(np.random.default_rng(3))
    assert [r.name.rsplit(' ', 1)[-1] for r in results] == ['d_r', 'd_q_targ', 'd_logp', 'd_kl']
    for result in results:
        assert_grad(result)


def test_eq41_agent_critic_step_uses_the_closed_form_kl_when_asked():
    agent = make_agent(perturb_old=0.3, target_kl="exact")
    run = run_update(agent)
    snap, cfg = run.snap, agent.config
    s, a, r, s2, d = run.batch
    u2, a2, logp2 = policy_sample(snap.actor, s2, run.xi[N:])
    mu, ls, _ = snap.actor.forward(s2)
    mu_old, ls_old, _ = snap.old.forward(s2)
    kl = kl_written_out(mu, ls, mu_old, ls_old)
    bracket = twin_min(snap.target, s2, a2) - 0.4 * logp2
    y_exact = r + cfg.gamma * (1 - d) * (bracket - 0.7 * kl)
    assert_grad(fd_critic_check(run, y_exact))
    logp_old2 = dist.log_prob_from_u(u2, mu_old, ls_old)
    y_sample = r + cfg.gamma * (1 - d) * (bracket - 0.7 * (logp2 - logp_old2))
    assert fd_critic_check(run, y_sample).max_rel_error > 1e-3


@pytest.mark.parametrize(("overrides", "message"), [
    ({"target_kl": "closed"}, "target_kl must be one of"),
    ({"target_kl": "exact", "old_logp_source": "independent-sample"}, "needs old_logp_source"),
])
def test_target_kl_bad_values_are_refused_naming_the_field(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_config("teac", **overrides)
