"""One TEAC update (Algorithm 1) in float64 against finite differences and its own order.

The agent uses Adam, so parameters after a step say little about the gradient: these
tests wrap ``critic_opt.step`` and ``actor_opt.step`` to capture the gradient handed to
Adam, and compare it with centred differences of the Eq. 42 / Eq. 45 losses written out
in ``helpers_agent.py`` (not through ``teac_np.core.losses``), from parameters saved before
the update.
"""

from __future__ import annotations

import numpy as np
from helpers_agent import (
    fd_actor_check,
    fd_critic_check,
    make_agent,
    make_batch,
    noise,
    run_update,
    target_y,
)

from teac_np.checks.gradcheck import assert_grad
from teac_np.core.optim import Adam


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
