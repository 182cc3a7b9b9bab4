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
# # 9. Two trust regions
#
# PPO and TEAC both keep a new policy near an old one, in two different ways:
#
# * **PPO** (Schulman et al., 2017; `derivations/ppo_clip.md`) looks at each sample's
#   probability ratio r = π_θ(a|s) / π_old(a|s) and *cuts the gradient* of a sample whose
#   ratio has left [1 − ε, 1 + ε] in the direction its advantage pushes (Eq. 7). The region
#   is per sample, and nothing pulls a policy back once it is outside.
# * **TEAC** bounds the expected KL(π_θ ‖ π_θ̂) ≤ τ through the dual variable α (Eq. 47-49):
#   the penalty α·KL pulls harder the further the policy goes, and α grows while the bound
#   is exceeded. The region is one number per batch of states.
#
# This notebook trains PPO on Hopper-v5 (with `teac_np.ppo.trainer.PPOTrainer`), collects a
# real rollout and runs its update epoch by epoch to show
#
# 1. the distribution of the ratio after each epoch, and how much of it is clipped;
# 2. the exact KL of one PPO epoch against TEAC's τ;
# 3. what each method does with a sample far outside its region.
#
# With `TEAC_NP_SMALL=1` PPO trains 2 rollouts of 1,024 steps before the rollout studied
# (a smoke test); without it 12 rollouts of 2,048 steps, a few minutes on one core.

# %%
import dataclasses
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, repo_root, savefig, setup_printing
from teac_np.analysis.runs import read_progress
from teac_np.core.distributions import gaussian_kl
from teac_np.ppo import losses as L
from teac_np.ppo.trainer import PPOTrainer, learning_rate
from teac_np.training.ppo_config import make_ppo_config

setup_printing()
N_STEPS, ROLLOUTS = (1024, 2) if SMALL else (2048, 12)
TAU = 0.005  # TEAC's KL bound (Table 1)
config = make_ppo_config(n_steps=N_STEPS, total_steps=(ROLLOUTS + 1) * N_STEPS, seed=0)
trainer = PPOTrainer(config, Path(tempfile.mkdtemp(prefix="teac_np_ppo_")) / "run")
for _ in range(ROLLOUTS):  # train: rollouts and their updates, no evaluation
    for _ in range(N_STEPS):
        trainer.env_step()
    trainer.update()
print(f"trained {trainer.t:,} steps; last update: clip fraction "
      f"{trainer.last_info['clip_fraction']:.3f}, epoch KL {trainer.last_info['epoch_kl']:.2e}")

# %% [markdown]
# ## One real rollout, its update epoch by epoch
#
# The next rollout is collected by the current policy; then the update's 10 epochs run one
# at a time (the same Adam, a fresh minibatch order each epoch, as `PPOAgent.update` runs
# them), and after each epoch the ratio of every sample of the rollout is recorded.

# %%
for _ in range(N_STEPS):
    trainer.env_step()
agent = trainer.agent
data = trainer.rollout.advantages(float(agent.value(trainer.obs_n)[0]), config.gamma,
                                  config.gae_lambda)
one_epoch = dataclasses.replace(config, n_epochs=1)
agent.config = one_epoch
mu0, ls0 = agent.actor.predict(data["obs"]), agent.log_std.copy()
ratios, epoch_kls, total_kls = [], [], []
lr = learning_rate(config, trainer.rollouts, trainer.t)  # the schedule's rate at this update
for _ in range(config.n_epochs):  # one epoch at a time
    info = agent.update(data, trainer.batch_rng, lr)
    mu = agent.actor.predict(data["obs"])
    logp = L.gaussian_log_prob(data["act"], mu, agent.log_std)
    ratios.append(L.ratio(logp, data["logp"]))
    epoch_kls.append(info["epoch_kl"])
    total_kls.append(float(np.mean(gaussian_kl(mu0, np.broadcast_to(ls0, mu.shape), mu,
                                               np.broadcast_to(agent.log_std, mu.shape)))))
agent.config = config
eps = config.clip_eps
for k in (0, 4, 9):
    outside = np.mean(np.abs(ratios[k] - 1) > eps)
    print(f"after epoch {k + 1:2d}: ratio in [{ratios[k].min():.3f}, {ratios[k].max():.3f}], "
          f"{outside:.1%} outside [1 − ε, 1 + ε]")

# %%
fig, ax = plt.subplots(figsize=(7, 3.8))
bins = np.linspace(0.4, 1.6, 61)
for k, color in ((0, "C0"), (4, "C1"), (9, "C3")):
    ax.hist(np.clip(ratios[k], 0.4, 1.6), bins=bins, histtype="step", color=color, lw=1.5,
            label=f"after epoch {k + 1}: {np.mean(np.abs(ratios[k] - 1) > eps):.1%} outside")
ax.axvspan(1 - eps, 1 + eps, color="0.9", zorder=-1, label="[1 − ε, 1 + ε]")
ax.set_xlabel("probability ratio r = π_θ / π_old over the rollout's samples (clipped to the axis)")
ax.set_ylabel("samples")
ax.legend(fontsize=8)
savefig(fig, "09_ratio_distribution.png")

# %% [markdown]
# Which of the samples outside the interval have lost their gradient? Only those whose
# advantage pushes further out: r > 1 + ε with A > 0, or r < 1 − ε with A < 0
# (`teac_np.ppo.losses.clipped_surrogate`). The others, outside on the side their advantage
# does *not* want, keep their full gradient: the surrogate is a pessimistic bound.

# %%
adv = L.normalize_advantages(data["adv"])
r = ratios[-1]
cut = ((adv > 0) & (r > 1 + eps)) | ((adv < 0) & (r < 1 - eps))
outside = np.abs(r - 1) > eps
print(f"after the last epoch: {outside.mean():.1%} of samples outside the interval; "
      f"{cut.mean():.1%} with their gradient cut; {(outside & ~cut).mean():.1%} outside "
      "with their gradient flowing")

# %% [markdown]
# ## The KL of one PPO epoch against τ
#
# PPO never computes a KL; the ratio clip bounds it only indirectly. With a
# state-independent σ the exact KL between the Gaussians before and after each epoch is
# cheap (`teac_np.core.distributions.gaussian_kl`, averaged over the rollout's states). The
# dashed line is TEAC's τ = 0.005; the dotted one, where a committed TEAC run on Hopper is
# found, is the median exact KL(π_θ ‖ π_θ̂) TEAC logged over its run (one gradient step).

# %%
teac_kl = None
try:
    csv_path = repo_root() / "results/figure1_hopper/variant=teac/seed=0"
    teac_kl = float(np.nanmedian(read_progress(csv_path)["kl_exact"]))
except (FileNotFoundError, KeyError, ValueError):
    print("no committed TEAC run found: its reference line is left out")
fig, ax = plt.subplots(figsize=(7, 3.8))
epochs = np.arange(1, config.n_epochs + 1)
ax.semilogy(epochs, epoch_kls, "o-", label="KL(π_before ‖ π_after) of each epoch")
ax.semilogy(epochs, total_kls, "s-", label="KL(π_rollout ‖ π_θ) after the epochs so far")
ax.axhline(TAU, ls="--", color="k", label="TEAC's τ = 0.005")
if teac_kl is not None:
    ax.axhline(teac_kl, ls=":", color="C3", label=f"TEAC's logged median KL ({teac_kl:.1e})")
ax.set_xlabel("epoch of the update")
ax.set_ylabel("exact KL, mean over the rollout's states")
ax.legend(fontsize=8)
savefig(fig, "09_epoch_kl_vs_tau.png")
print("KL after all epochs:", f"{total_kls[-1]:.2e}", "= τ ×", f"{total_kls[-1] / TAU:.2f}")

# %% [markdown]
# ## A sample far outside the region
#
# One state, a one-dimensional Gaussian policy N(μ, 1) whose old policy is N(0, 1), and one
# sample a = 1.5 with advantage A > 0 that asks μ to move towards it. As μ moves:
#
# * PPO's gradient on μ from this sample is A·r·(a − μ) while r ≤ 1 + ε, then **0**: the
#   sample stops pushing, but nothing pushes back (a sample with A < 0 would keep pulling).
# * TEAC's penalty α·KL(N(μ, 1) ‖ N(0, 1)) = α μ²/2 adds −α μ to the same gradient: a
#   restoring force growing with the distance, whatever the ratio of any sample; and α grows
#   (Eq. 47-49) while the KL exceeds τ, i.e. while |μ| > √(2τ).

# %%
a, A, alpha = 1.5, 1.0, 5.0
mus = np.linspace(0.0, 1.2, 241)
ratio_mu = np.exp(-0.5 * (a - mus) ** 2 + 0.5 * a**2)
ppo_grad = np.where(ratio_mu <= 1 + eps, A * ratio_mu * (a - mus), 0.0)
teac_grad = A * (a - mus) - alpha * mus
fig, ax = plt.subplots(figsize=(7, 3.8))
ax.plot(mus, ppo_grad, label="PPO: ∂/∂μ of min(rA, clip(r)A)")
ax.plot(mus, teac_grad, label=f"TEAC-like: ∂/∂μ of A log π(a) − α KL, α = {alpha:g}")
ax.axvline(mus[np.argmax(ratio_mu > 1 + eps)], color="C0", ls=":", lw=1,
           label="PPO: r = 1 + ε for this sample")
ax.axvline(np.sqrt(2 * TAU), color="C1", ls="--", lw=1, label="TEAC: KL = τ (|μ| = √(2τ))")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("mean μ of the new policy (old policy: μ = 0, σ = 1)")
ax.set_ylabel("gradient of the objective on μ")
ax.legend(fontsize=8)
savefig(fig, "09_far_sample.png")

# %% [markdown]
# ## What to try next
#
# * Run the update with `clip_eps = 0.1` or `0.3` (`make_ppo_config(clip_eps=...)`) and
#   watch the KL of the epochs follow it.
# * Raise the learning rate of the studied update: the ratio clip lets the KL grow with the
#   epochs, while a KL bound would not.
# * Compare with notebook 6's trust-region figure: TEAC's KL is measured between two policies
#   one gradient step apart, PPO's between policies one whole update apart.
