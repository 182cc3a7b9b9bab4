"""One TEAC update (Algorithm 1) in float64 against finite differences and its own order.

The agent uses Adam, so parameters after a step say little about the gradient: these
tests wrap ``critic_opt.step`` and ``actor_opt.step`` to capture the gradient handed to
Adam, and compare it with centred differences of the Eq. 42 / Eq. 45 losses written out
here (not through ``teac_np.losses``), from parameters saved before the update.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from teac_np import distributions as dist
from teac_np.agent import TEACAgent
from teac_np.config import VARIANT_PRESETS, make_config
from teac_np.gradcheck import assert_grad, check_grad
from teac_np.optim import Adam

OBS, ACT, N = 3, 2, 8
# The losses are piecewise polynomials of the parameters, so a centred difference with
# h = 1e-4 has a negligible O(h²) error, while at h = 1e-6 round-off (ε·|L|/h ≈ 2e-10)
# swamps gradient elements of size 1e-7. Measured worst errors at h = 1e-4: about 3e-7.
H, TOL = 1e-4, 1e-5


def make_agent(variant="teac", perturb_old=0.1, seed=0, **overrides):
    """A float64 agent with (16, 16) networks and, by default, θ̂ ≠ θ."""
    overrides = {"alpha_init": 0.7, "beta_init": 0.4, **VARIANT_PRESETS[variant], **overrides}
    cfg = make_config(variant, dtype="float64", hidden=(16, 16), **overrides)
    rng = np.random.default_rng(seed)
    agent = TEACAgent(OBS, ACT, cfg, rng)
    agent.old_actor.flat[...] += perturb_old * rng.standard_normal(agent.old_actor.flat.shape)
    return agent


def make_batch(seed=1):
    rng = np.random.default_rng(seed)
    s, s2 = rng.standard_normal((N, OBS)), rng.standard_normal((N, OBS))
    a, r = rng.uniform(-0.9, 0.9, (N, ACT)), rng.standard_normal(N)
    d = np.zeros(N)
    d[[2, 5]] = 1.0
    return s, a, r, s2, d


def noise(seed=2):
    return np.random.default_rng(seed).standard_normal((2 * N, ACT))


def capture(agent):
    """Record (a copy of) the gradient each network optimiser receives."""
    seen = {}
    for name in ("critic", "actor"):
        opt = getattr(agent, f"{name}_opt")

        def step(grad, name=name, inner=opt.step):
            seen[name] = grad.copy()
            inner(grad)

        opt.step = step
    return seen


def snapshot(agent):
    return SimpleNamespace(actor=agent.actor.clone(), old=agent.old_actor.clone(),
                           critic=agent.critic.clone(), target=agent.critic_target.clone(),
                           alpha=agent.alpha, beta=agent.beta)


def run_update(agent, batch=None, xi=None, xi_old=None):
    batch = make_batch() if batch is None else batch
    xi = noise() if xi is None else xi
    snap, seen = snapshot(agent), capture(agent)
    info = agent.update(batch, xi=xi, xi_old=xi_old)
    return SimpleNamespace(snap=snap, seen=seen, info=info, batch=batch, xi=xi)


# --- the losses written out ----------------------------------------------------------


def policy_sample(actor, s, xi):
    mu, log_std, _ = actor.forward(s)
    return dist.sample(mu, log_std, xi)  # u, a, log π(a|s)


def old_logp_at(old, s, u):
    mu, log_std, _ = old.forward(s)
    return dist.log_prob_from_u(u, mu, log_std)


def twin_min(critic, s, a):
    q = critic.forward(s, a)[0]
    return np.minimum(q[0], q[1])


def target_y(snap, run, cfg, alpha, beta, target=None, independent_old=None):
    """Eq. 40-41: y = r + γ(1−d)(min Q̄(s',a') − (α+β) log π_θ(a'|s') + α log π_θ̂(a'|s'))."""
    s, a, r, s2, d = run.batch
    u2, a2, logp2 = policy_sample(snap.actor, s2, run.xi[N:])
    if independent_old is None:
        logp_old2 = old_logp_at(snap.old, s2, u2)
    else:
        logp_old2 = policy_sample(snap.old, s2, independent_old[N:])[2]
    q_targ = twin_min(snap.target if target is None else target, s2, a2)
    return r + cfg.gamma * (1 - d) * (q_targ - (alpha + beta) * logp2 + alpha * logp_old2)


def critic_objective(critic, s, a, y):
    """Eq. 42: Σ_j mean_i (Q_φj(s_i, a_i) − y_i)²."""
    q = critic.forward(s, a)[0]
    return float(np.sum(np.mean((q - y) ** 2, axis=1)))


def actor_objective(actor, old, critic, s, xi, alpha, beta, old_term=True):
    """Eq. 45: mean((α+β) log π_θ(ã|s) − α log π_θ̂(ã|s) − min Q(s, ã)), ã = f_θ(ξ; s)."""
    u, a_pi, logp = policy_sample(actor, s, xi)
    old_part = alpha * old_logp_at(old, s, u) if old_term else 0.0
    return float(np.mean((alpha + beta) * logp - old_part - twin_min(critic, s, a_pi)))


def fd_critic_check(run, y, critic=None, tol=TOL):
    c = (run.snap.critic if critic is None else critic).clone()
    s, a = run.batch[:2]
    return check_grad("critic gradient", lambda: critic_objective(c, s, a, y), c.flat,
                      run.seen["critic"], tol, H)


def fd_actor_check(run, critic, alpha, beta, old_term=True, tol=TOL):
    actor, s = run.snap.actor.clone(), run.batch[0]
    return check_grad("actor gradient", lambda: actor_objective(
        actor, run.snap.old, critic, s, run.xi[:N], alpha, beta, old_term), actor.flat,
        run.seen["actor"], tol, H)


# --- Eq. 40-46: the gradients and the order of Algorithm 1 -----------------------------


def test_eq42_whole_update_critic_gradient_matches_finite_differences():
    agent = make_agent()
    run = run_update(agent)
    assert_grad(fd_critic_check(run, target_y(run.snap, run, agent.config, 0.7, 0.4)))


def test_eq45_whole_update_actor_gradient_matches_finite_differences():
    agent = make_agent()
    run = run_update(agent)
    assert_grad(fd_actor_check(run, agent.critic, 0.7, 0.4))


def test_eq13_agent_gradient_includes_the_old_policy_path():
    """Eq. 13 as printed has no π_θ̂ term; the gradient of Eq. 45 has one (θ̂ ≠ θ here)."""
    agent = make_agent(perturb_old=0.3)
    run = run_update(agent)
    without = fd_actor_check(run, agent.critic, 0.7, 0.4, old_term=False)
    assert without.max_rel_error > 1e-2
    assert_grad(fd_actor_check(run, agent.critic, 0.7, 0.4))


def test_eq40_eq41_critic_target_uses_target_params_before_polyak():
    agent = make_agent(kappa=0.5)
    rng = np.random.default_rng(5)
    agent.critic_target.flat[...] += 0.2 * rng.standard_normal(agent.critic_target.flat.shape)
    run = run_update(agent)
    cfg = agent.config
    assert_grad(fd_critic_check(run, target_y(run.snap, run, cfg, 0.7, 0.4)))
    for wrong in (agent.critic_target, run.snap.critic):  # after polyak; the online critic
        y_wrong = target_y(run.snap, run, cfg, 0.7, 0.4, target=wrong)
        assert fd_critic_check(run, y_wrong).max_rel_error > 1e-3


def test_eq43_polyak_follows_the_critic_step():
    agent = make_agent(kappa=0.3)
    run = run_update(agent)
    expected = 0.3 * agent.critic.flat + 0.7 * run.snap.target.flat
    np.testing.assert_allclose(agent.critic_target.flat, expected, rtol=1e-12, atol=1e-14)
    assert not np.allclose(agent.critic.flat, run.snap.critic.flat)


def test_eq44_actor_loss_uses_the_critics_after_their_step():
    agent = make_agent(lr_critic=0.05)
    run = run_update(agent)
    assert_grad(fd_actor_check(run, agent.critic, 0.7, 0.4))
    assert fd_actor_check(run, run.snap.critic, 0.7, 0.4).max_rel_error > 1e-3


def test_eq46_actor_step_is_adam_on_the_eq13_gradient():
    agent = make_agent()
    run = run_update(agent)
    theta = run.snap.actor.flat.copy()
    Adam(theta, agent.config.lr_actor).step(run.seen["actor"])
    np.testing.assert_allclose(agent.actor.flat, theta, rtol=1e-12, atol=1e-15)


def test_eq46_old_actor_is_the_pre_step_actor():
    """Algorithm 1, line 13: θ̂ ← θ after the loss, before the step (Eq. 46)."""
    agent = make_agent()
    run = run_update(agent)
    np.testing.assert_array_equal(agent.old_actor.flat, run.snap.actor.flat)
    assert not np.array_equal(agent.actor.flat, run.snap.actor.flat)


def test_old_policy_refresh_every_k_updates():
    agent = make_agent(old_policy_refresh=3)
    before = []
    for k in range(7):
        before.append(agent.actor.flat.copy())
        agent.update(make_batch(10 + k), xi=noise(20 + k))
        np.testing.assert_array_equal(agent.old_actor.flat, before[3 * (k // 3)])


# --- Eq. 47-49: signs and domains of the dual steps ------------------------------------


@pytest.mark.parametrize(("perturb_old", "rises"), [(0.5, True), (0.0, False)])
def test_eq47_eq49_alpha_rises_iff_kl_estimate_exceeds_tau(perturb_old, rises):
    agent = make_agent(perturb_old=perturb_old)
    run = run_update(agent)
    kl = run.info["kl_estimate"]
    assert (kl > agent.config.tau) == rises
    assert (agent.alpha > 0.7) == rises
    assert agent.alpha == pytest.approx(0.7 + agent.config.lr_alpha * (kl - agent.config.tau))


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


def test_eq41_eq45_eq48_alpha_zero_is_sac():
    agent = make_agent("sac", beta_init=0.6)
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
    assert agent.beta == pytest.approx(beta - agent.config.lr_beta * (-eta - np.mean(logp)))
    assert agent.alpha == 0.0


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
