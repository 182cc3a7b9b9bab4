# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 4. The actor: from the closed form to a gradient step
#
# This notebook teaches, on a one-dimensional example where everything is exact:
#
# * the **closed-form policy of Eq. 10**, π(a) ∝ π_old(a)^{α/(α+β)} exp(Q(a)/(α+β)):
#   for a Gaussian π_old and a quadratic Q it is again a Gaussian;
# * the **actor loss of Eq. 11**, the KL from π_θ to that closed form, in the sample form
#   of **Eq. 45** with ã = f_θ(ξ) = μ + σξ and Q = min of the critics (**Eq. 44**; here one
#   known Q), and its **reparameterised gradient** (**Eq. 13**, chained as in the agent);
# * the **iterates of the actor step (Eq. 46)** converging to the Gaussian that
#   minimises Eq. 11 — which is Eq. 10 exactly, because the closed form is in the family;
# * what changes when θ̂ is refreshed every step (Algorithm 1, line 13) or the π_θ̂ term is
#   dropped (Eq. 13 as printed, and the published code): three different fixed points;
# * **Lemma 2** (policy improvement, Eq. 12) on a tabular MDP, in the readings where it
#   holds and the one where it does not.
#
# Derivations: `derivations/closed_form_policy.md`, `derivations/actor_gradient.md`.

# %%
import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.checks import gradcheck
from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.core.optim import Adam
from teac_np.theory import tabular

N_STEPS = 600 if SMALL else 2000  # actor steps per run
N_INSTANCES = 100 if SMALL else 500  # random MDPs for Lemma 2
setup_printing()
rng = np.random.default_rng(0)


# %% [markdown]
# ## The one-dimensional problem
#
# One state, one action dimension, no tanh. The critic is a known quadratic
# Q(a) = −c (a − a*)², the old policy is N(μ_old, σ_old²), and α, β are fixed.

# %%
alpha, beta = 1.0, 0.2
c, a_star = 1.0, 1.5
mu_old, log_std_old = 0.0, np.log(0.5)


def q_value(a):
    """The critic Q(a) = −c (a − a*)² and its derivative dQ/da."""
    return -c * (a - a_star) ** 2, -2.0 * c * (a - a_star)


# %% [markdown]
# ## Eq. 10 in closed form
#
# log π(a) = (α/(α+β)) log N(a; μ_old, σ_old²) + Q(a)/(α+β) + const is a quadratic in a.
# Completing the square: precision (α/σ_old² + 2c)/(α+β) and mean
# (α μ_old/σ_old² + 2c a*)/(α/σ_old² + 2c). Check it against Eq. 10 normalised on a grid.

# %%
w_old = alpha / np.exp(2 * log_std_old)  # α / σ_old²
mu_star = (w_old * mu_old + 2 * c * a_star) / (w_old + 2 * c)
log_std_star = 0.5 * np.log((alpha + beta) / (w_old + 2 * c))
grid = np.linspace(-2.0, 4.0, 3001)
log_old_grid = dist.gaussian_log_prob(grid[:, None], np.array([mu_old]), np.array([log_std_old]))
log_eq10 = (alpha / (alpha + beta)) * log_old_grid + q_value(grid)[0] / (alpha + beta)
eq10 = np.exp(log_eq10 - log_eq10.max())
eq10 /= np.trapezoid(eq10, grid)
closed = np.exp(dist.gaussian_log_prob(grid[:, None], np.array([mu_star]),
                                       np.array([log_std_star])))
print(f"closed form: μ* = {mu_star:.4f}, σ* = {np.exp(log_std_star):.4f}")
print(f"max |Eq. 10 on the grid − closed-form Gaussian| = {np.max(np.abs(eq10 - closed)):.1e}")

# %%
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(grid, np.exp(log_old_grid), label="π_old = N(0, 0.5²)")
soft_q = np.exp(q_value(grid)[0] / (alpha + beta))
ax.plot(grid, soft_q / np.trapezoid(soft_q, grid), label="exp(Q/(α+β)), normalised")
ax.plot(grid, eq10, "k", lw=2, label="Eq. 10: π_old^(α/(α+β)) exp(Q/(α+β))")
ax.axvline(a_star, color="gray", ls=":", lw=1)
ax.set_xlabel("a")
ax.set_title("Eq. 10 weighs the old policy against the critic")
ax.legend(fontsize=8)
savefig(fig, "04_closed_form.png")

# %% [markdown]
# ## Eq. 45 and its gradient, chained as in the agent
#
# L(θ) = mean((α+β) log π_θ(ã) − α log π_θ̂(ã) − Q(ã)) with ã = μ + σξ and θ = (μ, ℓ).
# `losses.actor_loss` returns the partial derivatives with respect to log π_θ, log π_θ̂
# and Q; the chain rule sends them through ã (into Q and log π_θ̂) and through μ and ℓ
# (`dist.sample_backward`). The noise ξ is standardised to mean 0 and variance 1: for a
# Gaussian and a quadratic Q the sample loss is then *exactly* the expected loss, so the
# iterates below are deterministic.

# %%
N = 256
xi = rng.standard_normal((N, 1))
xi = (xi - xi.mean()) / xi.std()  # (N, 1), exact first two moments


def actor_step_terms(theta, theta_old, old_term=True, noise=xi, alpha=alpha, beta=beta):
    """Eq. 45 and its gradient with respect to θ = (μ, ℓ), θ̂ = (μ̂, ℓ̂) held fixed."""
    n = len(noise)
    mu, ls = np.full((n, 1), theta[0]), np.full((n, 1), theta[1])
    mu_o, ls_o = np.full((n, 1), theta_old[0]), np.full((n, 1), theta_old[1])
    u, a, logp = dist.sample(mu, ls, noise, squash=False)
    logp_old = dist.log_prob_from_u(u, mu_o, ls_o, squash=False)
    q, dq_da = q_value(a)
    loss, g = losses.actor_loss(logp, logp_old, q[:, 0], alpha, beta, old_term)
    d_a = g["q"][:, None] * dq_da  # into ã through Q (Eq. 13, second term)
    d_u_old = g["logp_old"][:, None] * dist.log_prob_from_u_grads(u, mu_o, ls_o, False)[0]
    d_mu, d_ls = dist.sample_backward(d_a, g["logp"], d_u_old, mu, ls, noise, u, False)
    return loss, np.array([d_mu.sum(), d_ls.sum()])


theta_check = np.array([0.3, -0.4])
_, grad_check = actor_step_terms(theta_check, np.array([mu_old, log_std_old]))
row = gradcheck.check_grad("Eq. 45 d_theta (1-D)", lambda: actor_step_terms(
    theta_check, np.array([mu_old, log_std_old]))[0], theta_check, grad_check)
print(gradcheck.format_report([row]))

# %% [markdown]
# ## The iterates converge to Eq. 10
#
# Adam (the agent's optimiser) on θ with θ̂ held at the old policy: the minimiser of
# Eq. 11 over Gaussians is the closed form above, and the KL(π_θ ‖ π*) that Eq. 11
# measures (up to the constant log-normaliser) falls to zero.

# %%
def run_actor(mode, n_steps=N_STEPS, lr=0.02):
    """Iterates of θ under Eq. 46 with θ̂ fixed ("fixed"), refreshed ("refresh") or absent."""
    theta = np.array([mu_old, log_std_old])
    theta_old = theta.copy()
    opt = Adam(theta, lr=lr)
    path = [theta.copy()]
    for _ in range(n_steps):
        if mode == "refresh":
            theta_old = theta.copy()  # Algorithm 1, line 13: θ̂ ← θ before the step
        _, grad = actor_step_terms(theta, theta_old, old_term=(mode != "no old term"))
        opt.step(grad)
        path.append(theta.copy())
    return np.array(path)


path_fixed = run_actor("fixed")
kl_to_star = dist.gaussian_kl(path_fixed[:, :1], path_fixed[:, 1:],
                              np.array([mu_star]), np.array([log_std_star]))
for k in (0, 10, 50, 200, len(path_fixed) - 1):
    print(f"step {k:4d}: μ = {path_fixed[k, 0]:.5f}, σ = {np.exp(path_fixed[k, 1]):.5f}, "
          f"KL(π_k ‖ π*) = {kl_to_star[k]:.2e}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
for k in (0, 10, 30, 100, len(path_fixed) - 1):
    dens = np.exp(dist.gaussian_log_prob(grid[:, None], path_fixed[k, :1], path_fixed[k, 1:]))
    axes[0].plot(grid, dens, lw=1, label=f"π_θ after {k} steps")
axes[0].plot(grid, closed, "k--", lw=2, label="Eq. 10 closed form")
axes[0].set_xlabel("a")
axes[0].set_title("actor iterates (θ̂ fixed at π_old)")
axes[0].legend(fontsize=8)
axes[1].semilogy(np.maximum(kl_to_star, 1e-18))
axes[1].set_xlabel("actor step k")
axes[1].set_ylabel("KL(π_k ‖ π*)")
axes[1].set_title("Eq. 11 driven to its minimum")
savefig(fig, "04_actor_iterates.png")

# %% [markdown]
# ## Three old policies, three fixed points
#
# * **θ̂ fixed** (the trust-region problem of Eq. 2): the iterates reach Eq. 10.
# * **θ̂ ← θ before every step** (Algorithm 1): a fixed point satisfies
#   π ∝ π^{α/(α+β)} exp(Q/(α+β)), i.e. **π ∝ exp(Q/β)** — SAC's target at temperature β.
#   Each step is a proximal step towards it; α only sets the step's stiffness.
# * **no π_θ̂ term** (Eq. 13 as printed; the published code's actor): the loss is
#   (α+β) log π − Q, so **π ∝ exp(Q/(α+β))** — SAC's target at temperature α + β.
#
# For the quadratic Q the last two are N(a*, β/2c) and N(a*, (α+β)/2c).

# %%
targets = {"fixed": (mu_star, np.exp(log_std_star)),
           "refresh": (a_star, np.sqrt(beta / (2 * c))),
           "no old term": (a_star, np.sqrt((alpha + beta) / (2 * c)))}
paths = {"fixed": path_fixed, "refresh": run_actor("refresh"),
         "no old term": run_actor("no old term")}
print(f"{'θ̂':>12} {'μ final':>9} {'μ predicted':>12} {'σ final':>9} {'σ predicted':>12}")
for mode, path in paths.items():
    m_pred, s_pred = targets[mode]
    print(f"{mode:>12} {path[-1, 0]:>9.5f} {m_pred:>12.5f} {np.exp(path[-1, 1]):>9.5f} "
          f"{s_pred:>12.5f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
for mode, path in paths.items():
    m_pred, s_pred = targets[mode]
    line, = axes[0].plot(path[:, 0], label=mode)
    axes[0].axhline(m_pred, color=line.get_color(), ls="--", lw=1)
    axes[1].plot(np.exp(path[:, 1]), color=line.get_color(), label=mode)
    axes[1].axhline(s_pred, color=line.get_color(), ls="--", lw=1)
axes[0].set_ylabel("μ_k")
axes[1].set_ylabel("σ_k")
for ax in axes:
    ax.set_xlabel("actor step k")
    ax.legend(title="θ̂", fontsize=8)
fig.suptitle("actor iterates (solid) and their predicted fixed points (dashed)")
savefig(fig, "04_three_fixed_points.png")

# %% [markdown]
# ## At θ̂ = θ the π_θ̂ term is zero-mean noise
#
# With θ̂ = θ, the gradient of −α log π_θ̂(ã) through ã cancels α of the (α+β) on
# log π_θ in expectation. What is left of α is α times the score ∇_θ log π_θ(u) at fixed
# u — here (ξ/σ, ξ² − 1) per sample — which has mean zero but not zero spread. Compare, on
# fresh *unstandardised* noise (batches of 100), the Eq. 45 gradient at θ̂ = θ with
#
# * SAC's gradient at temperature β (loss β log π − Q): equal in mean;
# * the gradient without the π_θ̂ term ((α+β) log π − Q): off by α ∂H/∂θ = (0, α), the
#   extra push on ℓ of the higher temperature α + β.

# %%
theta_now = np.array([0.8, -0.7])
sigma_now = np.exp(theta_now[1])
vs_sac_beta, vs_no_old = [], []
for _ in range(2000):
    noise = rng.standard_normal((100, 1))
    _, g_teac = actor_step_terms(theta_now, theta_now, True, noise)
    _, g_sac_beta = actor_step_terms(theta_now, theta_now, False, noise, alpha=0.0)
    _, g_no_old = actor_step_terms(theta_now, theta_now, False, noise)
    vs_sac_beta.append(g_teac - g_sac_beta)
    vs_no_old.append(g_teac - g_no_old)
vs_sac_beta, vs_no_old = np.array(vs_sac_beta), np.array(vs_no_old)
m, sd = vs_sac_beta.mean(axis=0), vs_sac_beta.std(axis=0)
sd_pred = alpha * np.array([1 / sigma_now, np.sqrt(2)]) / np.sqrt(100)
print(f"Eq. 45 − SAC(β) gradient, (∂/∂μ, ∂/∂ℓ): mean ({m[0]:+.4f}, {m[1]:+.4f}), "
      f"std ({sd[0]:.4f}, {sd[1]:.4f})")
print(f"  predicted: mean (0, 0), std α(1/σ, √2)/√100 = ({sd_pred[0]:.4f}, {sd_pred[1]:.4f})")
m = vs_no_old.mean(axis=0)
print(f"Eq. 45 − no-old-term gradient: mean ({m[0]:+.4f}, {m[1]:+.4f}); predicted (0, +α)")

# %% [markdown]
# ## Lemma 2 on a tabular MDP
#
# Eq. 12 defines π̃ ∝ π̂^{α/(α+β)} exp(Q^π/(α+β)) and claims Q^π̃ ≥ Q^π. Which old policy
# enters each Q matters (`teac_np.theory.tabular`; write Q^{π;ρ} for the fixed point of Eq. 6-7
# with ρ in the α log ρ term):
#
# * **A, fixed reference**: Q^{π̃;π̂} ≥ Q^{π;π̂}. True: π̃ maximises the per-state objective
#   of Eq. 7 for the reward r + α log π̂, soft policy improvement at temperature α+β.
# * **B, the proof's Eq. 31**: π̃ evaluated against π, Q^{π̃;π} ≥ Q^{π;π̂}. Not true in
#   general.
# * **C, Algorithm 1** (π̂ = π at every step): Q^{π;π} is SAC's soft Q at temperature β,
#   and iterating converges to SAC's optimum at temperature β, at a rate α/(α+β) per step.

# %%
worst_a, fails_b = np.inf, 0
for _ in range(N_INSTANCES):
    mdp = tabular.random_mdp(rng, 4, 3, gamma=0.9)
    pi, pi_hat = tabular.random_policy(rng, 4, 3, 2.0), tabular.random_policy(rng, 4, 3, 2.0)
    q_pi = tabular.evaluate_linear(mdp, pi, pi_hat, alpha, beta)
    pi_new = tabular.improve(q_pi, pi_hat, alpha, beta)
    worst_a = min(worst_a, np.min(tabular.evaluate_linear(mdp, pi_new, pi_hat, alpha, beta)
                                  - q_pi))
    fails_b += np.min(tabular.evaluate_linear(mdp, pi_new, pi, alpha, beta) - q_pi) < -1e-9
print(f"reading A: smallest Q^(π̃;π̂) − Q^(π;π̂) over {N_INSTANCES} MDPs = {worst_a:.4f} (≥ 0)")
print(f"reading B: Q^(π̃;π) < Q^(π;π̂) somewhere in {fails_b} of {N_INSTANCES} MDPs")

# %%
mdp = tabular.random_mdp(rng, 6, 3, gamma=0.9)
pi_start = tabular.random_policy(rng, 6, 3)
pi_hat = tabular.random_policy(rng, 6, 3)
q_soft = tabular.soft_optimal_q(mdp, beta)
pi_soft = tabular.softmax(q_soft / beta)
n_rounds = 40
pi_a, pi_c = pi_start.copy(), pi_start.copy()
value_a, error_c = [], []
for _ in range(n_rounds + 1):
    q_a = tabular.evaluate_linear(mdp, pi_a, pi_hat, alpha, beta)
    value_a.append(tabular.state_value(q_a, pi_a, pi_hat, alpha, beta).mean())
    pi_a = tabular.improve(q_a, pi_hat, alpha, beta)
    error_c.append(np.max(np.abs(pi_c - pi_soft)))
    q_c = tabular.evaluate_linear(mdp, pi_c, pi_c, alpha, beta)
    pi_c = tabular.improve(q_c, pi_c, alpha, beta)
error_c = np.array(error_c)
print("reading A, mean V per round:", np.round(value_a[:6], 5), "...")
print("reading C, measured ratio of policy errors over the last 10 rounds:",
      f"{(error_c[-1] / error_c[-11]) ** 0.1:.4f}; α/(α+β) = {alpha / (alpha + beta):.4f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
axes[0].plot(value_a, "o-", ms=3)
axes[0].set_xlabel("improvement round")
axes[0].set_ylabel("mean_s V^(π_k;π̂)(s)")
axes[0].set_title("A: fixed π̂ — monotone, converged in a few rounds")
k = np.arange(n_rounds + 1)
axes[1].semilogy(k, error_c, label="‖π_k − π*_β‖∞")
axes[1].semilogy(k, error_c[0] * (alpha / (alpha + beta)) ** k, "k--", lw=1,
                 label="(α/(α+β))^k")
axes[1].set_xlabel("improvement round")
axes[1].set_title("C: π̂ = π_k — converges to SAC's optimum at β")
axes[1].legend()
savefig(fig, "04_lemma2.png")

# %% [markdown]
# ## What to try next
#
# * Replace the standardised ξ by fresh noise every step: the iterates now jitter around
#   the fixed points. How does the jitter scale with the batch size N?
# * Make α large (say 20) with θ̂ refreshed every step: the fixed point does not move
#   (π ∝ exp(Q/β)), but how many steps does it take to get there?
# * Put the tanh back (`squash=True` in `actor_step_terms`) and a* = 0.9: is the minimiser
#   of Eq. 11 still the closed form of Eq. 10? (The closed form is no longer in the family.)
# * Compare reading C with `tabular.soft_optimal_q(mdp, alpha + beta)`: which temperature
#   does the published code's actor (no π_θ̂ term) chase?
