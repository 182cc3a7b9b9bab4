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
# # 3. The critic: the trust-entropy backup
#
# The critic learns the *trust entropy* Q-value of the current policy. This notebook
# teaches, term by term on a tiny batch and then exactly on a finite MDP:
#
# * the backup operator of **Eq. 6**, (T^π Q)(s, a) = r + γ E_{s'}[V(s')], with the
#   trust-entropy state value of **Eq. 7** (Eq. 5 with its constant dropped),
#   V(s) = E_{a~π}[Q(s, a) − (α+β) log π(a|s) + α log π_old(a|s)];
# * its sample form in Algorithm 1: the clipped double-Q target **Eq. 40**,
#   Q_tar = min(Q_φ̄1, Q_φ̄2)(s', a') with a' ~ π_θ(·|s'), and the regression target
#   **Eq. 41**, y = r + γ(1 − d)(Q_tar − (α+β) log π_θ(a'|s') + α log π_θ̂(a'|s'));
# * the squared Bellman error **Eq. 8 / 42** and its gradient **Eq. 9**, and the polyak
#   target update **Eq. 43**, φ̄ ← κφ + (1 − κ)φ̄;
# * **Lemma 1** (trust-entropy policy evaluation): iterating Q^{k+1} = T^π Q^k converges,
#   from any start, to the fixed point; on a tabular MDP the error shrinks at least by γ
#   per backup (the bonus terms act as an extra reward, Eq. 20-21).

# %%
import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.core import distributions as dist
from teac_np.core import losses, nn
from teac_np.core.optim import Adam, polyak_update
from teac_np.theory import tabular

N_MC = 20_000 if SMALL else 200_000  # Monte Carlo samples of the one-sample target
setup_printing()
rng = np.random.default_rng(0)


# %% [markdown]
# ## A tiny batch and the networks
#
# Four transitions (s, a, r, s', d), the third one terminal. The actor π_θ, an old actor
# π_θ̂ a little away from it, twin critics φ1, φ2, and target critics φ̄ that lag behind
# them (here: the critics plus noise). α = 1 and β = 0.2 are fixed for the notebook.

# %%
N, OBS, ACT = 4, 3, 2
alpha, beta, gamma, kappa = 1.0, 0.2, 0.99, 0.005
actor = dist.GaussianActor(OBS, ACT, (8, 8), rng, dtype=np.float64)
old_actor = actor.clone()
old_actor.flat[...] += 0.05 * rng.standard_normal(old_actor.flat.shape)
critic = nn.TwinQ(OBS, ACT, (8, 8), rng, dtype=np.float64)
target = critic.clone()
target.flat[...] += 0.1 * rng.standard_normal(target.flat.shape)
s = rng.standard_normal((N, OBS))
a = rng.uniform(-1, 1, (N, ACT))
r = np.array([1.0, -0.5, 2.0, 0.3])
s2 = rng.standard_normal((N, OBS))
d = np.array([0.0, 0.0, 1.0, 0.0])
print("rewards", r, "done", d)

# %% [markdown]
# ## Eq. 40: the clipped double-Q value of the next state
#
# a' ~ π_θ(·|s') with explicit noise ξ; both target critics score (s', a'); the smaller
# one is kept, against the overestimation of a single critic.

# %%
mu2, ls2, _ = actor.forward(s2)
xi = rng.standard_normal((N, ACT))
u2, a2, logp2 = dist.sample(mu2, ls2, xi)
q_targ, _ = target.forward(s2, a2)  # (2, N)
q_tar, _ = losses.min_double_q(q_targ)  # (N,)
print(f"{'i':>2} {'Q_φ̄1(s′,a′)':>12} {'Q_φ̄2(s′,a′)':>12} {'Q_tar':>9}")
for i in range(N):
    print(f"{i:>2} {q_targ[0, i]:>12.4f} {q_targ[1, i]:>12.4f} {q_tar[i]:>9.4f}")

# %% [markdown]
# ## Eq. 41, term by term
#
# log π_θ̂ is evaluated at the *same* a' (from u', no atanh). The terminal row keeps only
# its reward: (1 − d) = 0 (the paper's Eq. 41 omits this mask; every working
# implementation has it).

# %%
mu_old2, ls_old2, _ = old_actor.forward(s2)
logp_old2 = dist.log_prob_from_u(u2, mu_old2, ls_old2)
y, _ = losses.critic_target(r, d, q_tar, logp2, logp_old2, alpha, beta, gamma)
cont = gamma * (1 - d)
terms = np.stack([r, cont, q_tar, -(alpha + beta) * logp2, alpha * logp_old2, y], axis=1)
print(f"{'i':>2} {'r':>7} {'γ(1−d)':>7} {'Q_tar':>8} {'−(α+β)logπ':>11} {'+α logπ̂':>9} "
      f"{'y':>8}")
for i, row in enumerate(terms):
    print(f"{i:>2} " + " ".join(f"{v:>{w}.4f}" for v, w in zip(row, (7, 7, 8, 11, 9, 8),
                                                                strict=True)))
by_hand = r + cont * (q_tar - (alpha + beta) * logp2 + alpha * logp_old2)
print("max |losses.critic_target − the sum by hand| =", np.max(np.abs(y - by_hand)))

# %% [markdown]
# The bonus −(α+β) log π + α log π̂ regroups as **−α (log π − log π̂) − β log π**: a
# one-sample −α·KL(π‖π̂) plus a one-sample β·H(π). The exact KL per state is known
# (notebook 2), so compare the sample with it. One sample of log π − log π̂ can be
# negative; only its mean over a' ~ π is the KL, which is never negative.

# %%
bonus = -(alpha + beta) * logp2 + alpha * logp_old2
kl_sample = logp2 - logp_old2
kl_exact = dist.gaussian_kl(mu2, ls2, mu_old2, ls_old2)
print("bonus                 :", bonus)
print("−α KL_sample − β logπ :", -alpha * kl_sample - beta * logp2)
print("KL sample (log π − log π̂):", kl_sample)
print("KL exact per state        :", kl_exact)

# %% [markdown]
# ## Eq. 42 and Eq. 9: the loss and its gradient
#
# L(φ) = Σⱼ (1/N) Σᵢ (Q_φj(sᵢ, aᵢ) − yᵢ)² with y held fixed; its gradient with respect to
# the critic outputs is 2(Q − y)/N (Eq. 8's ½ would remove the 2), chained through the
# twin network's backward pass into ∇_φ (Eq. 9).

# %%
q, q_cache = critic.forward(s, a)
loss_q, g_q = losses.critic_loss(q, y)
critic_grad = critic.param_grad(g_q["q"], q_cache)  # (P,), laid out as critic.flat
print("residuals Q_φj − y:\n", q - y)
print(f"critic loss {loss_q:.4f}; ‖∇_φ L‖ = "
      f"{np.linalg.norm(critic_grad):.4f}")

# %% [markdown]
# ## Critic steps with y fixed, then Eq. 43
#
# Adam on φ with the target y of this batch held fixed: the loss falls (the critic
# regresses onto y). Then the polyak update with the critics frozen: the distance
# ‖φ̄ − φ‖ shrinks by exactly (1 − κ) per call.

# %%
opt = Adam(critic.flat, lr=1e-3)
critic_losses = []
for _ in range(300):
    q, q_cache = critic.forward(s, a)
    loss_q, g_q = losses.critic_loss(q, y)
    critic_losses.append(loss_q)
    opt.step(critic.param_grad(g_q["q"], q_cache))
print(f"critic loss: step 0 {critic_losses[0]:.4f}, step 299 {critic_losses[-1]:.4f}")

distances = [np.linalg.norm(target.flat - critic.flat)]
for _ in range(1000):
    polyak_update(target.flat, critic.flat, kappa)
    distances.append(np.linalg.norm(target.flat - critic.flat))
distances = np.array(distances)
print("measured ratio per polyak call:", distances[1] / distances[0], "; 1 − κ =", 1 - kappa)

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
axes[0].semilogy(critic_losses)
axes[0].set_xlabel("Adam step on this batch (y fixed)")
axes[0].set_ylabel("Eq. 42 critic loss")
axes[0].set_title("regression onto the target y")
steps = np.arange(len(distances))
axes[1].semilogy(steps, distances, label="‖φ̄ − φ‖ measured")
axes[1].semilogy(steps, distances[0] * (1 - kappa) ** steps, "k--", lw=1, label="(1 − κ)^k")
axes[1].set_xlabel("polyak updates (critics frozen)")
axes[1].set_title("Eq. 43 with κ = 0.005")
axes[1].legend()
savefig(fig, "03_critic_steps.png")

# %% [markdown]
# ## Lemma 1 on a tabular MDP
#
# With finitely many states and actions the expectations of Eq. 6-7 are sums
# (`teac_np.theory.tabular`). Because the bonus h(s) = Σₐ π(a|s)(−(α+β) log π + α log π_old) does
# not depend on Q, T^π is policy evaluation with an extra reward (Eq. 20-21): a
# γ-contraction in the sup norm. Its fixed point is also one linear solve.

# %%
mdp = tabular.random_mdp(rng, n_states=6, n_actions=3, gamma=0.9)
pi = tabular.random_policy(rng, 6, 3)
pi_old = tabular.random_policy(rng, 6, 3)
q_fixed = tabular.evaluate_linear(mdp, pi, pi_old, alpha, beta)
q_iter, n_backups = tabular.evaluate_iterative(mdp, pi, pi_old, alpha, beta)
print(f"iterated to tolerance 1e-12 in {n_backups} backups; "
      f"max |Q_iterated − Q_linear solve| = {np.max(np.abs(q_iter - q_fixed)):.1e}")
print("residual of the fixed point, max |T^π Q − Q| =",
      np.max(np.abs(tabular.backup(mdp, q_fixed, pi, pi_old, alpha, beta) - q_fixed)))

# %%
starts = {"Q⁰ = 0": np.zeros_like(mdp.R), "Q⁰ ~ 10·N(0, 1)": 10 * rng.standard_normal(mdp.R.shape),
          "Q⁰ = −50": np.full_like(mdp.R, -50.0)}
n_iter = 120
errors = {}
for label, q0 in starts.items():
    qk, errs = q0, []
    for _ in range(n_iter + 1):
        errs.append(np.max(np.abs(qk - q_fixed)))
        qk = tabular.backup(mdp, qk, pi, pi_old, alpha, beta)
    errors[label] = np.array(errs)
    ratios = errors[label][1:60] / errors[label][:59]
    print(f"{label:16s}: error {errs[0]:8.3f} → {errs[-1]:.1e}; largest ratio per backup "
          f"{ratios.max():.4f} (γ = {mdp.gamma})")

# %%
fig, ax = plt.subplots(figsize=(6, 4))
k = np.arange(n_iter + 1)
for label, errs in errors.items():
    line, = ax.semilogy(k, errs, label=label)
    ax.semilogy(k, errs[0] * mdp.gamma ** k, ls=":", color=line.get_color(), lw=1)
ax.set_xlabel("backups k")
ax.set_ylabel("‖Qᵏ − Q^π‖∞")
ax.set_title("Lemma 1: iterating the backup T^π (dotted: γᵏ bound)")
ax.legend()
savefig(fig, "03_lemma1_convergence.png")

# %% [markdown]
# ## The sample target is an unbiased one-sample backup
#
# Eq. 41 replaces the two expectations of Eq. 6-7 by one sample s' ~ p(·|s, a) and one
# a' ~ π(·|s'). Averaged over many samples, `losses.critic_target` recovers
# (T^π Q)(s, a) of the tabular backup (here at the fixed point, so it equals Q^π(s, a)) up
# to the Monte Carlo error: the printed ± is one standard error of the mean, and an unbiased
# estimate lands within two or three of them of the exact value.

# %%
s0, a0 = 2, 1
s_next = rng.choice(mdp.n_states, size=N_MC, p=mdp.P[s0, a0])
a_next = (rng.random(N_MC)[:, None] > np.cumsum(pi[s_next], axis=1)).sum(axis=1)
y_mc, _ = losses.critic_target(np.full(N_MC, mdp.R[s0, a0]), np.zeros(N_MC),
                               q_fixed[s_next, a_next], np.log(pi[s_next, a_next]),
                               np.log(pi_old[s_next, a_next]), alpha, beta, mdp.gamma)
exact = tabular.backup(mdp, q_fixed, pi, pi_old, alpha, beta)[s0, a0]
print(f"mean of {N_MC} one-sample targets: {y_mc.mean():.4f} ± {y_mc.std() / np.sqrt(N_MC):.4f}"
      f"; (T^π Q)({s0}, {a0}) = {exact:.4f}")

# %% [markdown]
# ## What to try next
#
# * Set α = 0 (SAC's soft backup with temperature β) and β = 0 (a pure trust-region
#   backup): how do the fixed points change, and does the contraction rate?
# * Evaluate π with π_old = π: the bonus becomes β·H(π) and the α term vanishes. Compare
#   with `tabular.soft_optimal_q` after notebook 4's improvement steps.
# * Drop the (1 − d) mask in the tiny batch and see which target changes.
# * Repeat the polyak experiment while the critic keeps moving (interleave Adam steps):
#   how far behind does φ̄ lag at κ = 0.005?
