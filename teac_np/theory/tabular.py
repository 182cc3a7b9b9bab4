"""Finite MDPs for the trust-entropy evaluation and improvement lemmas (Lemma 1, Lemma 2).

With finitely many states and actions every expectation of the paper is a sum, so the
backup of Eq. 6-7 can be iterated exactly, its fixed point solved as a linear system
(Eq. 20-21), and the improvement step of Eq. 12 computed in closed form. The tests use
these tools to check Lemma 1 and to find which reading of Lemma 2 is true
(``derivations/lemma2.md``).

Shapes: S states, A actions; P (S, A, S) with P[s, a, s'] = p(s'|s, a); R (S, A);
policies (S, A), rows summing to 1, strictly positive (log π_old must be finite).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teac_np.core import losses


@dataclass
class TabularMDP:
    """A finite MDP ⟨S, A, r, p, γ⟩."""

    P: np.ndarray  # (S, A, S)
    R: np.ndarray  # (S, A)
    gamma: float

    @property
    def n_states(self):
        return self.R.shape[0]

    @property
    def n_actions(self):
        return self.R.shape[1]


def random_mdp(rng, n_states, n_actions, gamma=0.9, reward_scale=1.0):
    """Transitions from a flat Dirichlet, rewards standard normal times ``reward_scale``."""
    P = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))  # (S, A, S)
    R = reward_scale * rng.standard_normal((n_states, n_actions))
    return TabularMDP(P, R, float(gamma))


def random_policy(rng, n_states, n_actions, scale=1.0):
    """A strictly positive policy: the softmax of normal logits times ``scale``."""
    return softmax(scale * rng.standard_normal((n_states, n_actions)))


def softmax(logits):
    """Row-wise softmax over actions, shifted for stability. (S, A) -> (S, A)."""
    z = logits - logits.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def state_value(Q, pi, pi_old, alpha, beta):
    """Eq. 7: V(s) = Σ_a π(a|s) [Q(s,a) − (α+β) log π(a|s) + α log π_old(a|s)].

    The bracket is ``losses.trust_entropy_value`` (the one-sample form the critic target
    uses), here averaged exactly over the finitely many actions. Returns (S,).
    """
    v_sa, _ = losses.trust_entropy_value(Q, np.log(pi), np.log(pi_old), alpha, beta)  # (S, A)
    return np.sum(pi * v_sa, axis=-1)


def backup(mdp, Q, pi, pi_old, alpha, beta):
    """Eq. 6: (T^π Q)(s, a) = r(s, a) + γ Σ_s' p(s'|s, a) V(s'), V from Eq. 7. (S, A)."""
    return mdp.R + mdp.gamma * mdp.P @ state_value(Q, pi, pi_old, alpha, beta)


def evaluate_iterative(mdp, pi, pi_old, alpha, beta, q0=None, tol=1e-12, max_iter=100_000):
    """Lemma 1: iterate Q^{k+1} = T^π Q^k from ``q0`` (zeros by default) to a fixed point.

    Stops when the sup-norm change falls below ``tol``. Returns ``(Q, n_iterations)``.
    """
    Q = np.zeros_like(mdp.R) if q0 is None else np.array(q0, dtype=float)
    for k in range(1, max_iter + 1):
        Q_next = backup(mdp, Q, pi, pi_old, alpha, beta)
        if np.max(np.abs(Q_next - Q)) < tol:
            return Q_next, k
        Q = Q_next
    raise RuntimeError(f"no convergence in {max_iter} backups")


def evaluate_linear(mdp, pi, pi_old, alpha, beta):
    """The fixed point of Eq. 6-7 as one linear solve (the reward r_π of Eq. 20-21).

    Q = R + γ P (Π Q + h), with (Π Q)(s) = Σ_a π(a|s) Q(s, a) and the per-state bonus
    h(s) = Σ_a π(a|s) (−(α+β) log π(a|s) + α log π_old(a|s)); so
    (I − γ P Π) Q = R + γ P h, a system of S·A equations.
    """
    S, A = mdp.R.shape
    h = state_value(np.zeros_like(mdp.R), pi, pi_old, alpha, beta)  # (S,)
    P_flat = mdp.P.reshape(S * A, S)  # (SA, S)
    Pi = np.zeros((S, S * A))  # (S, SA): row s holds π(·|s) in the columns of state s
    for s in range(S):
        Pi[s, s * A : (s + 1) * A] = pi[s]
    lhs = np.eye(S * A) - mdp.gamma * P_flat @ Pi
    rhs = mdp.R.reshape(-1) + mdp.gamma * P_flat @ h
    return np.linalg.solve(lhs, rhs).reshape(S, A)


def improve(Q, pi_hat, alpha, beta):
    """Eq. 12 (and Eq. 10 per state): π̃(a|s) ∝ π̂(a|s)^{α/(α+β)} exp(Q(s, a)/(α+β)).

    Computed as a softmax of (α log π̂ + Q)/(α+β). Needs α + β > 0.
    """
    c = alpha + beta
    if not c > 0:
        raise ValueError("the improvement step needs alpha + beta > 0")
    return softmax((alpha * np.log(pi_hat) + Q) / c)


def soft_optimal_q(mdp, beta, tol=1e-12, max_iter=100_000):
    """SAC's optimal soft Q with temperature β: Q = R + γ P β log Σ_a exp(Q/β). (S, A)."""
    Q = np.zeros_like(mdp.R)
    for _ in range(max_iter):
        m = Q.max(axis=-1)
        v = m + beta * np.log(np.sum(np.exp((Q - m[:, None]) / beta), axis=-1))  # (S,)
        Q_next = mdp.R + mdp.gamma * mdp.P @ v
        if np.max(np.abs(Q_next - Q)) < tol:
            return Q_next
        Q = Q_next
    raise RuntimeError(f"no convergence in {max_iter} soft backups")
