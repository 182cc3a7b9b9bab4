"""The trust-entropy backup on finite MDPs: Eq. 5-7, Lemma 1 and the readings of Lemma 2.

Notation: Q^{π;ρ} is the fixed point of Eq. 6-7 for policy π with old (reference) policy
ρ in the α log ρ term. ``derivations/lemma2.md`` explains the three readings tested here.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.theory import tabular as tab


def instance(rng, n_states=None, n_actions=None):
    """A random MDP, two random policies and duals; sizes drawn when not given."""
    S = int(rng.integers(2, 6)) if n_states is None else n_states
    A = int(rng.integers(2, 5)) if n_actions is None else n_actions
    mdp = tab.random_mdp(rng, S, A, gamma=float(rng.uniform(0.5, 0.95)))
    pi, pi_hat = tab.random_policy(rng, S, A, 2.0), tab.random_policy(rng, S, A, 2.0)
    return mdp, pi, pi_hat, float(rng.uniform(0.0, 2.0)), float(rng.uniform(0.0, 2.0))


def test_eq7_state_value_written_out():
    rng = np.random.default_rng(0)
    mdp, pi, pi_old, alpha, beta = instance(rng, 3, 4)
    Q = rng.standard_normal((3, 4))
    expected = [sum(pi[s, a] * (Q[s, a] - (alpha + beta) * np.log(pi[s, a])
                                + alpha * np.log(pi_old[s, a])) for a in range(4))
                for s in range(3)]
    np.testing.assert_allclose(tab.state_value(Q, pi, pi_old, alpha, beta), expected)


def test_eq6_backup_matches_the_definition_with_explicit_sums():
    rng = np.random.default_rng(1)
    mdp, pi, pi_old, alpha, beta = instance(rng, 3, 2)
    Q = rng.standard_normal((3, 2))
    TQ = tab.backup(mdp, Q, pi, pi_old, alpha, beta)
    c = alpha + beta
    for s in range(3):
        for a in range(2):
            future = sum(mdp.P[s, a, s2] * pi[s2, a2] * (
                Q[s2, a2] - c * np.log(pi[s2, a2]) + alpha * np.log(pi_old[s2, a2]))
                for s2 in range(3) for a2 in range(2))
            assert TQ[s, a] == pytest.approx(mdp.R[s, a] + mdp.gamma * future)


def test_eq6_backup_is_a_gamma_contraction_in_sup_norm():
    rng = np.random.default_rng(2)
    for _ in range(50):
        mdp, pi, pi_old, alpha, beta = instance(rng)
        Q1, Q2 = (5 * rng.standard_normal(mdp.R.shape) for _ in range(2))
        gap = np.max(np.abs(tab.backup(mdp, Q1, pi, pi_old, alpha, beta)
                            - tab.backup(mdp, Q2, pi, pi_old, alpha, beta)))
        assert gap <= mdp.gamma * np.max(np.abs(Q1 - Q2)) + 1e-12


def test_eq6_lemma1_iteration_converges_to_the_linear_solution():
    rng = np.random.default_rng(3)
    for _ in range(30):
        mdp, pi, pi_old, alpha, beta = instance(rng)
        q0 = 10 * rng.standard_normal(mdp.R.shape)
        Q_iter, n_iter = tab.evaluate_iterative(mdp, pi, pi_old, alpha, beta, q0=q0)
        Q_lin = tab.evaluate_linear(mdp, pi, pi_old, alpha, beta)
        np.testing.assert_allclose(Q_iter, Q_lin, rtol=0, atol=1e-9)
        assert n_iter > 1


def test_eq5_value_satisfies_the_trust_entropy_bellman_equation():
    """V(s) = E_{a~π}[r + γ E_{s'} V(s') − (α+β) log π(a|s) + α log π_old(a|s)]."""
    rng = np.random.default_rng(4)
    mdp, pi, pi_old, alpha, beta = instance(rng, 4, 3)
    Q = tab.evaluate_linear(mdp, pi, pi_old, alpha, beta)
    V = tab.state_value(Q, pi, pi_old, alpha, beta)
    c = alpha + beta
    rhs = np.sum(pi * (mdp.R + mdp.gamma * mdp.P @ V - c * np.log(pi)
                       + alpha * np.log(pi_old)), axis=1)
    np.testing.assert_allclose(V, rhs, rtol=1e-12, atol=1e-12)


def test_eq6_special_cases_plain_and_soft_evaluation():
    rng = np.random.default_rng(5)
    mdp, pi, pi_old, _, _ = instance(rng, 4, 3)
    S, A = mdp.R.shape
    P_pi = np.einsum("sat,tb->satb", mdp.P, pi).reshape(S * A, S * A)
    plain = np.linalg.solve(np.eye(S * A) - mdp.gamma * P_pi, mdp.R.reshape(-1))
    np.testing.assert_allclose(tab.evaluate_linear(mdp, pi, pi_old, 0.0, 0.0).reshape(-1),
                               plain)  # α = β = 0: Q^π
    # With π_old = π the KL term cancels: the soft (SAC) Q with temperature β, for any α.
    soft = tab.evaluate_linear(mdp, pi, pi_old, 0.0, 0.3)  # α = 0: π_old plays no part
    np.testing.assert_allclose(tab.evaluate_linear(mdp, pi, pi, 1.7, 0.3), soft, atol=1e-10)
    assert not np.allclose(tab.evaluate_linear(mdp, pi, pi_old, 1.7, 0.3), soft)


def test_eq12_improvement_maximises_the_per_state_objective():
    rng = np.random.default_rng(6)
    mdp, pi, pi_hat, alpha, beta = instance(rng, 3, 4)
    Q = tab.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
    best = tab.state_value(Q, tab.improve(Q, pi_hat, alpha, beta), pi_hat, alpha, beta)
    for _ in range(500):
        other = tab.random_policy(rng, 3, 4, 3.0)
        assert np.all(tab.state_value(Q, other, pi_hat, alpha, beta) <= best + 1e-12)


def test_eq11_per_state_objective_is_log_partition_minus_kl():
    """Σ_a p (Q − c log p + α log π̂) = c log Z(s) − c KL(p ‖ π̃): so any p closer to π̃ in
    KL (e.g. the Eq. 11 projection of π̃ onto a policy class holding π) improves on π."""
    rng = np.random.default_rng(10)
    mdp, pi, pi_hat, alpha, beta = instance(rng, 3, 4)
    c = alpha + beta
    Q = tab.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
    pi_new = tab.improve(Q, pi_hat, alpha, beta)
    log_z = np.log(np.sum(pi_hat ** (alpha / c) * np.exp(Q / c), axis=1))
    for _ in range(20):
        p = tab.random_policy(rng, 3, 4, 2.0)
        kl = np.sum(p * (np.log(p) - np.log(pi_new)), axis=1)
        np.testing.assert_allclose(tab.state_value(Q, p, pi_hat, alpha, beta),
                                   c * log_z - c * kl, rtol=1e-10, atol=1e-12)


def test_eq12_lemma2_holds_with_a_fixed_reference_policy():
    """Q^{π̃;π̂} ≥ Q^{π;π̂} everywhere, π̃ ∝ π̂^{α/(α+β)} exp(Q^{π;π̂}/(α+β))."""
    rng = np.random.default_rng(7)
    for _ in range(300):
        mdp, pi, pi_hat, alpha, beta = instance(rng)
        Q = tab.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
        pi_new = tab.improve(Q, pi_hat, alpha, beta)
        Q_new = tab.evaluate_linear(mdp, pi_new, pi_hat, alpha, beta)
        assert np.min(Q_new - Q) >= -1e-9


def test_eq31_lemma2_fails_when_the_new_policy_is_evaluated_against_pi():
    """Eq. 31 evaluates π̃ with π as its old policy: Q^{π̃;π} ≥ Q^{π;π̂} is false."""
    # One state, two actions, no reward: π nearly deterministic, π̂ uniform, Q^π flat, so
    # π̃ = π̂ and Q^{π̃;π} pays α KL(π̂‖π) ≈ 1.61 α per step instead of α KL(π‖π̂) ≈ 0.64 α.
    mdp = tab.TabularMDP(np.ones((1, 2, 1)), np.zeros((1, 2)), 0.5)
    pi, pi_hat, alpha, beta = np.array([[0.99, 0.01]]), np.array([[0.5, 0.5]]), 1.0, 0.1
    Q = tab.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
    pi_new = tab.improve(Q, pi_hat, alpha, beta)
    np.testing.assert_allclose(pi_new, pi_hat)
    assert np.all(tab.evaluate_linear(mdp, pi_new, pi, alpha, beta) < Q - 0.9)
    assert np.all(tab.evaluate_linear(mdp, pi_new, pi_hat, alpha, beta) > Q + 0.6)
    # Not a corner case: it fails on a sizeable share of random instances too.
    rng, failures = np.random.default_rng(8), 0
    for _ in range(200):
        mdp, pi, pi_hat, alpha, beta = instance(rng)
        Q = tab.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
        pi_new = tab.improve(Q, pi_hat, alpha, beta)
        failures += np.min(tab.evaluate_linear(mdp, pi_new, pi, alpha, beta) - Q) < -1e-6
    assert failures >= 10


def test_eq12_lemma2_with_theta_hat_equal_theta_is_monotone_soft_policy_iteration():
    """Algorithm 1's reading π̂ = π: Q^{π;π} is SAC's soft Q at temperature β, each step
    raises it, Q^{π̃;π̃} ≥ Q^{π̃;π} (the gap is α times a discounted KL), and the iteration
    converges to SAC's optimal soft Q whatever α is."""
    rng = np.random.default_rng(9)
    mdp, pi, _, _, _ = instance(rng, 5, 3)
    alpha, beta = 1.5, 0.3
    Q = tab.evaluate_linear(mdp, pi, pi, alpha, beta)
    for _ in range(150):
        pi_new = tab.improve(Q, pi, alpha, beta)
        Q_mixed = tab.evaluate_linear(mdp, pi_new, pi, alpha, beta)
        Q_new = tab.evaluate_linear(mdp, pi_new, pi_new, alpha, beta)
        assert np.min(Q_mixed - Q) >= -1e-9 and np.min(Q_new - Q_mixed) >= -1e-9
        pi, Q = pi_new, Q_new
    np.testing.assert_allclose(Q, tab.soft_optimal_q(mdp, beta), atol=1e-8)
