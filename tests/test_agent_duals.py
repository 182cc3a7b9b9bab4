"""The duals (Eq. 47-49), the variants that fix them (SAC, trust region, published code), the
η rules (Eq. 38-39) and the logged trust-entropy value (Eq. 7), in one agent update each."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_agent import (
    ACT,
    TOL,
    H,
    N,
    fd_actor_check,
    fd_critic_check,
    make_agent,
    make_batch,
    noise,
    old_logp_at,
    policy_sample,
    run_update,
    target_y,
    twin_min,
)
from helpers_independent import policy_logps

from teac_np.checks.gradcheck import assert_grad, check_grad


@pytest.mark.parametrize(("perturb_old", "rises"), [(0.5, True), (0.0, False)])
def test_eq47_eq49_alpha_rises_iff_kl_estimate_exceeds_tau(perturb_old, rises):
    """α ← α + ω_α (KL̂ − τ), KL̂ = mean over the s rows of log π_θ(ã|s) − log π_θ̂(ã|s),
    computed here with the independent networks and density (not the agent's diagnostics).
    θ̂ = θ makes KL̂ exactly 0, and α must still fall by ω_α τ; ω_α is large enough that
    each step is far above the tolerance."""
    agent = make_agent(perturb_old=perturb_old, lr_alpha=0.5)
    theta, theta_hat = agent.actor.flat.copy(), agent.old_actor.flat.copy()
    batch, xi = make_batch(), noise()
    agent.update(batch, xi=xi)
    _, _, logp, logp_old = policy_logps(agent, theta, theta_hat, batch[0], xi[:N])
    kl, tau = float(np.mean(logp - logp_old)), agent.config.tau
    assert (kl > tau) == rises and (agent.alpha > 0.7) == rises
    assert agent.alpha == pytest.approx(0.7 + 0.5 * (kl - tau), rel=1e-10, abs=1e-12)
    assert abs(agent.alpha - 0.7) > 1e-3


@pytest.mark.parametrize(("eta", "rises"), [(5.0, True), (-50.0, False)])
def test_eq48_eq49_beta_rises_iff_entropy_estimate_is_below_eta(eta, rises):
    agent = make_agent(eta=eta)
    run = run_update(agent)
    entropy = run.info["entropy"]
    assert (entropy < eta) == rises and (agent.beta > 0.4) == rises
    assert agent.beta == pytest.approx(0.4 + agent.config.lr_beta * (eta - entropy))


def test_eq49_projected_duals_never_go_negative():
    agent = make_agent(tau=1.0, eta=-50.0, lr_alpha=30.0, lr_beta=30.0)
    for k in range(15):
        agent.update(make_batch(k), xi=noise(50 + k))
        assert agent.alpha >= 0.0 and agent.beta >= 0.0
    assert agent.alpha == 0.0 and agent.beta == 0.0  # slack constraints: multipliers at 0


def test_eq49_log_parameterised_duals_stay_positive():
    """Each step multiplies β by about e^{-2.5} here; positive, yet kept above underflow."""
    agent = make_agent(tau=1.0, eta=-50.0, lr_alpha=0.05, lr_beta=0.05, dual_param="log")
    for k in range(30):
        alpha, beta = agent.alpha, agent.beta
        agent.update(make_batch(k), xi=noise(50 + k))
        assert 0.0 < agent.alpha < alpha and 0.0 < agent.beta < beta


# --- special cases and variants ----------------------------------------------------------


def _sac_first_update(**overrides):
    """One update of the sac variant from β = 0.6: ``(agent, run, β's gradient)``, with the
    critic and actor gradients checked against SAC's losses (α ≡ 0)."""
    agent = make_agent("sac", beta_init=0.6, **overrides)
    run = run_update(agent)
    s, a, r, s2, d = run.batch
    gamma, beta, snap = agent.config.gamma, 0.6, run.snap
    _, a2, logp2 = policy_sample(snap.actor, s2, run.xi[N:])
    y_sac = r + gamma * (1 - d) * (twin_min(snap.target, s2, a2) - beta * logp2)
    assert_grad(fd_critic_check(run, y_sac))
    actor = snap.actor.clone()

    def sac_actor_loss():
        _, a_pi, logp = policy_sample(actor, s, run.xi[:N])
        return np.mean(beta * logp - twin_min(agent.critic, s, a_pi))

    assert_grad(check_grad("SAC actor", sac_actor_loss, actor.flat, run.seen["actor"], TOL, H))
    logp = policy_sample(snap.actor, s, run.xi[:N])[2]
    eta = -float(ACT)
    assert agent.alpha == 0.0
    return agent, -eta - np.mean(logp)


def test_eq41_eq45_eq48_alpha_zero_is_sac_with_log_beta_by_adam():
    """The sac preset: Haarnoja et al.'s temperature, log β stepped by Adam on Eq. 48's
    gradient. Adam's first step is lr · g / (|g| + ε) on log β."""
    agent, g = _sac_first_update()
    lr = agent.config.lr_beta
    assert agent.beta == pytest.approx(0.6 * np.exp(-lr * g / (abs(g) + 1e-8)), rel=1e-6)


def test_eq41_eq45_eq48_alpha_zero_with_eq48_direct_step():
    """sac-eq48: the same SAC losses, β stepped directly by Eq. 48 and 49's plain step."""
    agent, g = _sac_first_update(dual_param="direct", dual_optimizer="sgd")
    assert agent.beta == pytest.approx(0.6 - agent.config.lr_beta * g)


def test_eq41_eq45_beta_zero_is_trust_region():
    agent = make_agent("trust-region")
    run = run_update(agent)
    s = run.batch[0]
    assert_grad(fd_critic_check(run, target_y(run.snap, run, agent.config, 0.7, 0.0)))
    u, a_pi, logp = policy_sample(run.snap.actor, s, run.xi[:N])
    kl_part = 0.7 * (logp - old_logp_at(run.snap.old, s, u))  # no entropy term at all
    expected = np.mean(kl_part - twin_min(agent.critic, s, a_pi))
    assert run.info["actor_loss"] == pytest.approx(expected, rel=1e-12)
    assert agent.beta == 0.0


@pytest.mark.parametrize(("variant", "overrides", "fixed"), [
    ("sac", {}, ("alpha",)), ("trust-region", {}, ("beta",)),
    ("teac", {"learn_alpha": False, "learn_beta": False}, ("alpha", "beta"))])
def test_eq49_variants_keep_their_fixed_duals(variant, overrides, fixed):
    agent = make_agent(variant, **overrides)
    start = {name: getattr(agent, name) for name in fixed}
    for k in range(5):
        agent.update(make_batch(k), xi=noise(30 + k))
        assert {name: getattr(agent, name) for name in fixed} == start


def test_published_code_independent_old_sample_and_no_old_term():
    agent = make_agent("published-code")
    xi_old = noise(7)
    run = run_update(agent, xi_old=xi_old)
    s, snap = run.batch[0], run.snap
    logp = policy_sample(snap.actor, s, run.xi[:N])[2]
    logp_old_own = policy_sample(snap.old, s, xi_old[:N])[2]
    kl = float(np.mean(logp - logp_old_own))
    assert run.info["kl_estimate"] == pytest.approx(kl, rel=1e-12)
    y = target_y(snap, run, agent.config, 0.7, 0.4, independent_old=xi_old)
    assert_grad(fd_critic_check(run, y))
    assert_grad(fd_actor_check(run, agent.critic, 0.7, 0.4, old_term=False))
    # Adam's first step on log α moves it by lr_α against the sign of ∂L/∂α = τ − KL.
    step = agent.config.lr_alpha * np.sign(agent.config.tau - kl)
    assert np.log(agent.alpha) == pytest.approx(np.log(0.7) - step, rel=1e-6)


@pytest.mark.parametrize("rule", ["more", "gac"])
def test_eq38_eq39_eta_rules_in_the_agent(rule):
    agent = make_agent(eta_rule=rule, eta_gamma=0.9)
    run = run_update(agent)
    s, snap = run.batch[0], run.snap
    e0 = 0.5 * ACT * np.log(2 * np.pi * np.e * 0.01)  # entropy of N(0, 0.01 I)
    entropy = -np.mean(policy_sample(snap.actor, s, run.xi[:N])[2])
    if rule == "more":  # Eq. 38, E_old from the old policy's own sample
        entropy_old = -np.mean(policy_sample(snap.old, s, run.xi[:N])[2])
        eta = 0.9 * (entropy_old - e0) + e0
    else:  # Eq. 39
        eta = max(0.9 * (entropy - e0) + e0, e0)
    assert run.info["eta"] == pytest.approx(eta, rel=1e-12)
    assert agent.beta == pytest.approx(0.4 - agent.config.lr_beta * (entropy - eta))


def test_eq7_agent_logs_the_trust_entropy_value():
    """v_mean = mean(Q − (α+β) log π + α log π_θ̂) = q_mean + β·H − α·KL̂ with H = −mean log π
    and KL̂ = mean(log π − log π_θ̂), all at ã and with this step's α, β."""
    for variant in ("teac", "sac", "trust-region"):
        agent = make_agent(variant)
        info = agent.update(make_batch(), xi=noise())
        expected = (info["q_mean"] + info["beta"] * info["entropy"]
                    - info["alpha"] * info["kl_estimate"])
        assert info["v_mean"] == pytest.approx(expected, rel=1e-9, abs=1e-9), variant


def test_eq49_beta_param_log_steps_beta_as_log_and_alpha_as_dual_param_says():
    """beta_param = "log" with dual_param = "direct": β moves as with both duals in log form
    and α as with both direct (the first update uses the initial duals either way)."""
    def duals(**params):
        agent = make_agent(dual_optimizer="adam", **params)
        agent.update(make_batch(), xi=noise())
        return agent.alpha, agent.beta

    mixed = duals(dual_param="direct", beta_param="log")
    both_log, both_direct = duals(dual_param="log"), duals(dual_param="direct")
    assert mixed[1] == both_log[1] and mixed[1] != both_direct[1]
    assert mixed[0] == both_direct[0] and mixed[0] != both_log[0]


@pytest.mark.parametrize("learn_alpha", [False, True])
def test_eq41_eq45_teac_at_alpha_zero_is_sac_update_for_update(learn_alpha):
    """TEAC with α at 0 is SAC: Eq. 41's and 45's α terms vanish and nothing else differs,
    so the teac preset with α = 0 and the sac preset with teac's log-std floor make the same
    arrays, bit for bit, on SB3's numerics. With α learned and a bound the KL never reaches,
    Eq. 47's gradient τ − KL > 0 pushes α below 0 and Eq. 49's projection holds it there.
    (results/README.md's runs at τ = 0.05 from α = 0 part from sac-sb3-floor's only where a
    batch's KL passes τ and α leaves 0.)"""
    sb3 = {"alpha_init": 0.0, "critic_loss_half": True, "tanh_eps": 1e-6}
    teac = make_agent("teac", learn_alpha=learn_alpha, tau=1e3, **sb3)
    sac = make_agent("sac", log_std_min=-5.0, **sb3)
    for k in range(20):
        teac.update(make_batch(k), xi=noise(40 + k))
        sac.update(make_batch(k), xi=noise(40 + k))
    assert teac.alpha == 0.0 and teac.beta == sac.beta
    for name in ("critic", "critic_target", "actor", "old_actor"):
        ours, theirs = getattr(teac, name).flat, getattr(sac, name).flat
        worst = int(np.argmax(np.abs(ours - theirs)))
        assert np.array_equal(ours, theirs), (
            f"{name}: element {worst} differs by {abs(ours[worst] - theirs[worst]):.3e}")
