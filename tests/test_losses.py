"""Each loss of teac_np.core.losses against its equation written out, and its gradient check.

The finite-difference checks themselves live in ``teac_np.checks.loss_checks`` (they also feed
the ``teac-np gradcheck`` report); each test here runs the one for its equation and adds
the value and sign properties that a gradient check cannot see.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.checks import loss_checks as lc
from teac_np.checks.gradcheck import assert_grad
from teac_np.checks.suite import run_all
from teac_np.core import distributions as dist
from teac_np.core import losses


def rng(seed=0):
    return np.random.default_rng(seed)


def run_check(check, seed=0):
    results = check(rng(seed))
    assert results
    for result in results:
        assert_grad(result)
    return results


def test_eq40_min_double_q_is_elementwise_min_with_routed_gradient():
    q = np.array([[1.0, -2.0, 3.0, 0.5], [2.0, -3.0, 3.0, 0.25]])
    q_min, grads = losses.min_double_q(q)
    np.testing.assert_array_equal(q_min, [1.0, -3.0, 3.0, 0.25])
    np.testing.assert_array_equal(grads["q"], [[1, 0, 1, 0], [0, 1, 0, 1]])  # tie: first
    run_check(lc.check_min_double_q)


def test_eq44_policy_action_q_uses_the_same_min():
    """Eq. 44 is Eq. 40 applied to the online critics at ã: the same routed subgradient."""
    q = rng(1).standard_normal((2, 50))
    q_min, grads = losses.min_double_q(q)
    np.testing.assert_array_equal(q_min, q.min(axis=0))
    np.testing.assert_array_equal(grads["q"].sum(axis=0), np.ones(50))


def test_eq41_critic_target_formula_and_terminal_mask():
    r, q_targ = np.array([1.0, 2.0, -1.0]), np.array([5.0, 4.0, 3.0])
    logp, logp_old, done = np.array([-1.0, 0.5, -2.0]), np.array([-1.5, 0.0, -1.0]), \
        np.array([0.0, 1.0, 0.0])
    alpha, beta, gamma = 0.7, 0.4, 0.9
    y, _ = losses.critic_target(r, done, q_targ, logp, logp_old, alpha, beta, gamma)
    soft = q_targ - (alpha + beta) * logp + alpha * logp_old
    np.testing.assert_allclose(y, [1.0 + 0.9 * soft[0], 2.0, -1.0 + 0.9 * soft[2]])
    run_check(lc.check_critic_target)


def test_eq42_critic_loss_sums_the_twin_mean_squared_errors():
    q, y = rng(2).standard_normal((2, 6)), rng(3).standard_normal(6)
    loss, _ = losses.critic_loss(q, y)
    assert loss == pytest.approx(np.mean((q[0] - y) ** 2) + np.mean((q[1] - y) ** 2))
    run_check(lc.check_critic_loss)
    run_check(lc.check_critic_chain)


def test_eq8_eq9_critic_gradient_is_twice_the_half_squared_error_residual():
    """Eq. 8 carries a ½, so its gradient (Eq. 9) is (Q − y)/N; Eq. 42 drops the ½."""
    q, y = rng(4).standard_normal((2, 5)), rng(5).standard_normal(5)
    loss, grads = losses.critic_loss(q, y)
    eq8 = np.sum(np.mean(0.5 * (q - y) ** 2, axis=1))
    eq9 = (q - y) / q.shape[1]
    assert loss == pytest.approx(2.0 * eq8)
    np.testing.assert_allclose(grads["q"], 2.0 * eq9)


def test_eq45_actor_loss_formula_with_and_without_the_old_term():
    g = rng(6)
    logp, logp_old, q = g.normal(-1, 1, 7), g.normal(-1, 1, 7), g.standard_normal(7)
    full, _ = losses.actor_loss(logp, logp_old, q, 0.6, 0.3)
    published, _ = losses.actor_loss(logp, logp_old, q, 0.6, 0.3, old_term=False)
    assert full == pytest.approx(np.mean(0.9 * logp - 0.6 * logp_old - q))
    assert published == pytest.approx(np.mean(0.9 * logp - q))
    run_check(lc.check_actor_loss)
    run_check(lc.check_actor_chain)


def test_eq47_alpha_loss_value_and_gradient():
    logp, logp_old = np.array([-1.0, -2.0, 0.5]), np.array([-1.2, -1.9, 0.1])
    loss, grad = losses.alpha_loss(0.8, logp, logp_old, 0.005)
    kl = np.mean(logp - logp_old)
    assert loss == pytest.approx(-0.8 * (kl - 0.005))
    assert grad == pytest.approx(0.005 - kl)
    run_check(lc.check_dual_losses)


def test_eq48_beta_loss_value_and_gradient():
    logp = np.array([-1.0, -2.0, 0.5])
    loss, grad = losses.beta_loss(0.5, logp, -3.0)
    assert loss == pytest.approx(-0.5 * (np.mean(logp) - 3.0))
    assert grad == pytest.approx(3.0 - np.mean(logp))


def test_eq15_dual_function_formula_and_gradient():
    g = rng(7)
    logp, logp_old, q = g.normal(-1, 1, 9), g.normal(-1, 1, 9), g.standard_normal(9)
    value, _ = losses.dual_function(0.8, 0.5, 0.005, -3.0, q, logp, logp_old)
    expected = 0.8 * 0.005 + 0.5 * 3.0 + np.mean(0.8 * logp_old + q - 1.3 * logp)
    assert value == pytest.approx(expected)
    run_check(lc.check_dual_function)


def test_eq16_alpha_loss_gradient_is_the_dual_gradient():
    g = rng(8)
    logp, logp_old, q = g.normal(-1, 1, 9), g.normal(-1, 1, 9), g.standard_normal(9)
    d_g = losses.dual_function(0.8, 0.5, 0.005, -3.0, q, logp, logp_old)[1]
    assert losses.alpha_loss(0.8, logp, logp_old, 0.005)[1] == pytest.approx(d_g[0])
    assert d_g[0] == pytest.approx(0.005 - np.mean(logp) + np.mean(logp_old))


def test_eq17_beta_loss_gradient_is_the_dual_gradient():
    g = rng(9)
    logp, logp_old, q = g.normal(-1, 1, 9), g.normal(-1, 1, 9), g.standard_normal(9)
    d_g = losses.dual_function(0.8, 0.5, 0.005, -3.0, q, logp, logp_old)[1]
    assert losses.beta_loss(0.5, logp, -3.0)[1] == pytest.approx(d_g[1])
    assert d_g[1] == pytest.approx(3.0 - np.mean(logp))


def test_eq49_direct_step_descends_and_projects_onto_nonnegative():
    assert losses.dual_step(1.0, 0.5, 0.1) == pytest.approx(0.95)
    assert losses.dual_step(1.0, -0.5, 0.1) == pytest.approx(1.05)
    value = 1.0
    for _ in range(200):  # a slack constraint (∂L/∂α > 0) with a huge learning rate
        value = losses.dual_step(value, 0.3, 50.0)
        assert value >= 0.0
    assert value == 0.0  # a multiplier of a slack constraint can reach 0 ...
    assert losses.dual_step(0.0, -0.2, 1.0) == pytest.approx(0.2)  # ... and leave it


def test_eq49_log_step_is_multiplicative_and_stays_positive():
    assert losses.dual_step(2.0, 0.5, 0.1, "log") == pytest.approx(2.0 * np.exp(-0.05))
    value = 1.0
    for _ in range(200):
        value = losses.dual_step(value, 0.3, 1.0, "log")
        assert value > 0.0
    with pytest.raises(ValueError):
        losses.dual_step(1.0, 0.1, 0.1, "softplus")


@pytest.mark.parametrize("kl", [0.02, 0.001])
def test_eq47_eq49_alpha_moves_towards_the_kl_bound(kl):
    logp = np.array([-1.0, -2.0])
    _, grad = losses.alpha_loss(1.0, logp, logp - kl, 0.005)
    assert (losses.dual_step(1.0, grad, 0.1) > 1.0) == (kl > 0.005)


@pytest.mark.parametrize("entropy", [-5.0, 0.0])
def test_eq48_eq49_beta_moves_towards_the_entropy_bound(entropy):
    _, grad = losses.beta_loss(1.0, np.full(4, -entropy), -3.0)
    assert (losses.dual_step(1.0, grad, 0.1) > 1.0) == (entropy < -3.0)


def test_eq7_trust_entropy_value_formula():
    q, logp, logp_old = np.array([1.0, 2.0]), np.array([-1.0, 0.5]), np.array([-2.0, 0.0])
    v, _ = losses.trust_entropy_value(q, logp, logp_old, 0.7, 0.2)
    np.testing.assert_allclose(v, q - 0.9 * logp + 0.7 * logp_old)
    run_check(lc.check_trust_entropy_value)


def test_eq7_one_sample_value_is_unbiased_for_a_gaussian_policy():
    """E_{a~π}[Q − (α+β) log π + α log π_old] = E Q + (α+β) H(π) − α (H(π) + KL(π‖π_old))."""
    mu, ls, mu_old, ls_old, alpha, beta = 0.3, -0.4, -0.2, 0.1, 0.7, 0.2
    xi = rng(10).standard_normal((200_000, 1))
    u, a, logp = dist.sample(np.full((1, 1), mu), np.full((1, 1), ls), xi, squash=False)
    logp_old = dist.log_prob_from_u(u, np.full((1, 1), mu_old), np.full((1, 1), ls_old), False)
    q = -((a[:, 0] - 0.5) ** 2)
    v, _ = losses.trust_entropy_value(q, logp, logp_old, alpha, beta)
    h = float(dist.gaussian_entropy(np.array([ls])))
    kl = float(dist.gaussian_kl(np.array([mu]), np.array([ls]), np.array([mu_old]),
                                np.array([ls_old])))
    expected = -(np.exp(2 * ls) + (mu - 0.5) ** 2) + (alpha + beta) * h - alpha * (h + kl)
    assert abs(v.mean() - expected) < 4 * v.std() / np.sqrt(v.size)


def test_eq38_eta_more_and_the_base_entropy():
    for act_dim in (1, 3, 6):
        e0 = losses.base_entropy(act_dim)
        assert e0 == pytest.approx(0.5 * act_dim * np.log(2 * np.pi * np.e * 0.01))
    samples = 0.1 * rng(11).standard_normal((100_000, 3))  # N(0, 0.01 I)
    logp = dist.gaussian_log_prob(samples, np.zeros(3), np.full(3, np.log(0.1)))
    assert -logp.mean() == pytest.approx(losses.base_entropy(3), abs=0.02)
    e0 = losses.base_entropy(3)
    assert losses.eta_more(0.9, 1.5, e0) == pytest.approx(0.9 * (1.5 - e0) + e0)
    assert losses.eta_more(1.0, 1.5, e0) == pytest.approx(1.5)  # γ = 1: keep E_old


def test_eq39_eta_gac_follows_the_entropy_and_is_floored_at_e0():
    e0 = losses.base_entropy(3)
    assert losses.eta_gac(0.9, 1.5, e0) == pytest.approx(0.9 * (1.5 - e0) + e0)
    assert losses.eta_gac(0.9, e0 - 4.0, e0) == pytest.approx(e0)
    etas = [losses.eta_gac(0.9, e, e0) for e in np.linspace(-10, 5, 31)]
    assert min(etas) >= e0 and np.all(np.diff(etas) >= 0)


def test_eq40_to_eq49_loss_checks_are_in_the_gradcheck_report():
    results = run_all(seed=0)
    names = {r.name for r in results}
    for check in lc.LOSS_CHECKS:
        for r in check(rng(0)):
            assert r.name in names
    assert all(r.passed for r in results if r.name.startswith("Eq."))
    run_check(lc.check_full_size_chains)


def test_eq39_gac_bound_from_the_same_estimate_binds_only_below_e0():
    """The agent feeds Eq. 39 the entropy estimate E it then compares with η (Eq. 17), so
    ∂L/∂β = E − η = (1 − γ)(E − E_0) > 0 above E_0: β can only fall there."""
    e0 = losses.base_entropy(3)
    for entropy in np.linspace(e0 - 3.0, e0 + 6.0, 19):
        logp = np.full(4, -entropy)
        _, grad = losses.beta_loss(1.0, logp, losses.eta_gac(0.99, entropy, e0))
        expected = 0.01 * (entropy - e0) if entropy > e0 else entropy - e0
        assert grad == pytest.approx(expected, abs=1e-12)


def test_eq49_log_dual_recovers_after_underflow_to_zero():
    """exp(log α − ω g) may underflow to 0.0; the next step must still be able to raise α."""
    value = 1.0
    for _ in range(40):
        value = losses.dual_step(value, 50.0, 1.0, param="log")
    assert value == 0.0
    value = losses.dual_step(value, -10.0, 1.0, param="log")
    assert value > 0.0
