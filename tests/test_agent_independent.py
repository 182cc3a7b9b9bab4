"""The agent's acting, its exact-KL diagnostic and its projected Adam duals, checked against
``helpers_independent.py`` (the networks and densities written without ``teac_np.core``).

Each test here was written against a deliberate bug that the rest of the suite let
through (issue 10); the docstring names it.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_agent import ACT, OBS, TOL, H, N, capture, make_agent, make_batch, noise
from helpers_independent import actor_gaussian, actor_heads, kl_normal, policy_logps, twin_q

from teac_np.checks.gradcheck import assert_grad, check_grad


def _gaussian(agent, flat, s):
    return actor_gaussian(flat, agent.config, agent.obs_dim, agent.act_dim, s)


def test_eq13_deterministic_action_is_tanh_of_the_mean():
    """a = f_θ(ξ; s) at ξ = 0, tanh μ.

    Bug caught: ``act(deterministic=True)`` returning μ instead of tanh μ.
    """
    agent = make_agent()
    agent.actor.flat[...] *= 3.0  # means well outside [-1, 1], where tanh μ ≠ μ
    obs = np.random.default_rng(3).standard_normal((5, OBS))
    mu, _ = _gaussian(agent, agent.actor.flat, obs)
    assert np.max(np.abs(mu)) > 1.0
    for k in range(5):
        np.testing.assert_allclose(agent.act(obs[k], deterministic=True), np.tanh(mu[k]),
                                   rtol=1e-12, atol=1e-14)


def test_eq13_unsquashed_deterministic_action_is_the_mean():
    agent = make_agent(squash=False)
    obs = np.random.default_rng(4).standard_normal(OBS)
    mu, _ = _gaussian(agent, agent.actor.flat, obs[None, :])
    np.testing.assert_allclose(agent.act(obs, deterministic=True), mu[0], rtol=1e-12)


def test_eq13_stochastic_action_is_tanh_of_mu_plus_sigma_xi():
    """a = f_θ(ξ; s) = tanh(μ + σξ), ξ ~ N(0, I).

    Bug caught: ``act`` sampling tanh(μ + ξ) or tanh μ, ignoring σ.

    The log-std is clamped at −1.5 (σ ≈ 0.22, far from 1), so atanh of 4,000 actions must
    have mean μ and standard deviation σ in each dimension (standard errors 0.004, 0.003).
    """
    agent = make_agent(log_std_max=-1.5)
    obs = np.random.default_rng(5).standard_normal(OBS)
    mu, log_std = _gaussian(agent, agent.actor.flat, obs[None, :])
    np.testing.assert_array_equal(log_std, -1.5)
    u = np.arctanh(np.array([agent.act(obs) for _ in range(4000)]))  # (4000, A)
    assert u.shape == (4000, ACT)
    np.testing.assert_allclose(u.mean(axis=0), mu[0], atol=0.02)
    np.testing.assert_allclose(u.std(axis=0), np.exp(-1.5), rtol=0.05)


def test_eq47_kl_exact_is_kl_of_the_policy_from_the_old_policy():
    """Bug caught: ``kl_exact`` computed as KL(π_θ̂ ‖ π_θ) instead of KL(π_θ ‖ π_θ̂).

    Both policies are those of the update's loss, before the actor step and before θ̂ ← θ;
    the mean over the s rows of the closed-form KL of their Gaussians (tanh, a bijection,
    leaves the KL unchanged). The old actor differs in its log-std head, where the KL is
    not symmetric, so the reversed KL differs by far more than the tolerance.
    """
    agent = make_agent(perturb_old=0.3)
    theta, theta_hat = agent.actor.flat.copy(), agent.old_actor.flat.copy()
    batch = make_batch()
    info = agent.update(batch, xi=noise())
    s = batch[0]
    p, q = _gaussian(agent, theta, s), _gaussian(agent, theta_hat, s)
    forward, reverse = np.mean(kl_normal(*p, *q)), np.mean(kl_normal(*q, *p))
    assert abs(forward - reverse) > 1e-2 * forward
    assert info["kl_exact"] == pytest.approx(forward, rel=1e-10)


@pytest.mark.parametrize("param", ["direct", "log"])
def test_eq49_adam_duals_stay_nonnegative(param):
    """Bug caught: Adam on direct duals without the projection onto [0, ∞).

    Both constraints are slack (τ = 1, η = −50), so both gradients keep one sign and
    Adam moves each dual down by about its learning rate, 0.3, per update: from 0.7 and
    0.4, the unprojected values would be negative within three updates. Projected,
    they reach exactly 0 (complementary slackness); on the log scale they stay positive.
    """
    agent = make_agent(tau=1.0, eta=-50.0, lr_alpha=0.3, lr_beta=0.3, dual_optimizer="adam",
                       dual_param=param)
    for k in range(6):
        agent.update(make_batch(k), xi=noise(40 + k))
        assert agent.alpha >= 0.0 and agent.beta >= 0.0
        if param == "log":
            assert agent.alpha > 0.0 and agent.beta > 0.0
    if param == "direct":
        assert agent.alpha == 0.0 and agent.beta == 0.0


def test_eq49_adam_direct_dual_first_step_is_minus_lr_times_sign():
    """Adam's first step on α itself moves it by lr·sign(∂L/∂α) = lr·sign(τ − KL̂)."""
    agent = make_agent(perturb_old=0.5, lr_alpha=0.05, dual_optimizer="adam")
    info = agent.update(make_batch(), xi=noise())
    sign = np.sign(agent.config.tau - info["kl_estimate"])
    assert agent.alpha == pytest.approx(0.7 - 0.05 * sign, rel=1e-6)



# --- the log-std clamp in the actor's backward pass ------------------------------------


def _clamp_between_rows(agent, s, s2):
    """A log_std_max in the widest gap between the raw log-stds of the s and s' rows."""
    raw = np.concatenate([_gaussian_raw(agent, s), _gaussian_raw(agent, s2)]).ravel()
    middle = np.sort(raw)[raw.size // 4 : 3 * raw.size // 4]
    widest = int(np.argmax(np.diff(middle)))
    return 0.5 * (middle[widest] + middle[widest + 1]), 0.5 * (middle[widest + 1] - middle[widest])


def _gaussian_raw(agent, s):
    return actor_heads(agent.actor.flat, agent.config, agent.obs_dim, agent.act_dim, s)[1]


def test_eq45_actor_gradient_masks_the_log_std_clamp_of_the_s_rows():
    """Bug caught: the actor's backward using the clamp mask of the s' rows.

    log_std_max is set between the raw log-stds so that the clamp is active at some
    (row, dimension) of the s rows and not of the s' rows, or the other way round. The
    gradient handed to Adam must match centred differences of Eq. 45 written with the
    independent networks and density, from the parameters before the update.
    """
    batch, xi = make_batch(), noise()
    s, s2 = batch[0], batch[3]
    limit, margin = _clamp_between_rows(make_agent(), s, s2)
    agent = make_agent(log_std_max=limit)
    raw_s, raw_s2 = _gaussian_raw(agent, s), _gaussian_raw(agent, s2)
    assert np.any((raw_s < limit) != (raw_s2 < limit)) and margin > 1e-3
    assert 0 < np.sum(raw_s > limit) < raw_s.size
    theta, theta_hat = agent.actor.flat.copy(), agent.old_actor.flat.copy()
    seen = capture(agent)
    agent.update(batch, xi=xi)
    critic = agent.critic.flat.copy()  # Eq. 44: the critics after their step
    alpha, beta = 0.7, 0.4

    def loss():
        _, a_pi, logp, logp_old = policy_logps(agent, theta, theta_hat, s, xi[:N])
        q = twin_q(critic, agent.config, OBS, ACT, s, a_pi)
        return np.mean((alpha + beta) * logp - alpha * logp_old - np.minimum(q[0], q[1]))

    assert_grad(check_grad("actor gradient", loss, theta, seen["actor"], TOL, H))


@pytest.mark.parametrize("variant, floor", [("teac", -5.0), ("paper", -20.0), ("sac", -20.0)])
def test_the_teac_default_floors_the_policys_log_std_at_minus_5(variant, floor):
    """The `teac` preset (teac-floor-sb3) clamps the log-std at −5, the floor that stops the
    per-state collapse (derivations/divergence.md); the paper as written and SAC keep the
    published code's −20.

    Bug caught: the agent building its actor with the class's −20 instead of the config's
    floor, or the preset not reaching the agent.

    The log-std head's bias is set to −12, between the two floors, so the teac actor must
    clamp every ℓ to −5 (and σ to e^−5 in the acting policy) while the others leave −12.
    """
    agent = make_agent(variant)
    bias = agent.actor.net.params[f"b{len(agent.actor.net.layers) - 1}"]
    bias[ACT:] = -12.0
    agent.actor.net.params[f"W{len(agent.actor.net.layers) - 1}"][:, ACT:] = 0.0
    obs = np.random.default_rng(6).standard_normal((5, OBS))
    _, log_std = agent.actor.predict(obs)
    np.testing.assert_array_equal(log_std, max(floor, -12.0))
    u = np.arctanh(np.array([agent.act(obs[0]) for _ in range(2000)]))
    mu0 = agent.actor.predict(obs[:1])[0][0]
    np.testing.assert_allclose((u - mu0).std(axis=0), np.exp(max(floor, -12.0)), rtol=0.1)
