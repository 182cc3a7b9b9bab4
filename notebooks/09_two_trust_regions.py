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
#   ratio has left [1 − ε, 1 + ε] in the direction its advantage pushes (PPO's Eq. 7). The
#   region is per sample, and nothing pulls a policy back once it is outside.
# * **TEAC** bounds the expected KL(π_θ ‖ π_θ̂) ≤ τ through the dual variable α (TEAC's
#   Eq. 45 and 47-49): the penalty α·KL in the actor's loss pulls harder the further the
#   policy goes, and α grows while the bound is exceeded. The region is one number per
#   batch of states, and π_θ̂ is the policy of one gradient step ago.
#
# Both agents run here, on Hopper-v5, with the project's own code: PPO
# (`teac_np.ppo.trainer.PPOTrainer`) and TEAC (`teac_np.training.loop.Trainer`, the `teac`
# preset). Every number below is measured in this notebook; none is read from a log. We
# look at
#
# 1. the distribution of PPO's ratio after each epoch of one real update, and how much of
#    it is clipped;
# 2. the exact KL that PPO's epochs and TEAC's gradient steps move the policy, against τ;
# 3. what each method's real gradient does with a sample far outside its region, and how
#    α (Eq. 49) responds.
#
# With `TEAC_NP_SMALL=1` both runs are smoke tests (PPO trains 2 rollouts of 1,024 steps,
# TEAC 2,500 steps); without it PPO trains 12 rollouts of 2,048 steps and TEAC 15,000
# steps.

# %%
import dataclasses
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from threadpoolctl import threadpool_limits

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.core import losses as TL
from teac_np.core.agent import TEACAgent
from teac_np.core.distributions import gaussian_kl
from teac_np.ppo import losses as L
from teac_np.ppo.trainer import PPOTrainer, learning_rate
from teac_np.training.config import make_config
from teac_np.training.loop import Trainer
from teac_np.training.ppo_config import make_ppo_config

setup_printing()
threadpool_limits(limits=1, user_api="blas")  # small matrices: one BLAS thread is fastest
N_STEPS, ROLLOUTS = (1024, 2) if SMALL else (2048, 12)
# total_steps sets only the learning-rate schedule (linear to 0): that of a 1M-step run, the
# length of the committed PPO runs, so the rollouts here train at nearly the full rate
config = make_ppo_config(n_steps=N_STEPS, total_steps=1_000_000, seed=0)
trainer = PPOTrainer(config, Path(tempfile.mkdtemp(prefix="teac_np_ppo_")) / "run")
for _ in range(ROLLOUTS):  # train: rollouts and their updates, no evaluation
    for _ in range(N_STEPS):
        trainer.env_step()
    trainer.update()
print(f"PPO: trained {trainer.t:,} steps; last update: clip fraction "
      f"{trainer.last_info['clip_fraction']:.3f}, epoch KL {trainer.last_info['epoch_kl']:.2e}")

# %% [markdown]
# ## One real rollout, its update epoch by epoch
#
# The next rollout is collected by the current policy; then the update's epochs run one at
# a time (the same Adam, a fresh minibatch order each epoch, as `PPOAgent.update` runs
# them). After each epoch we record the ratio of every sample of the rollout, and the exact
# KL between the Gaussians before and after the epoch in *both* directions (why both: see
# the KL section below).

# %%
for _ in range(N_STEPS):
    trainer.env_step()
agent = trainer.agent
data = trainer.rollout.advantages(float(agent.value(trainer.obs_n)[0]), config.gamma,
                                  config.gae_lambda)


def ppo_policy(agent, obs):
    """PPO's Gaussian at each state: μ (T, A) and its log-std broadcast to (T, A)."""
    mu = agent.actor.predict(obs)
    return mu, np.broadcast_to(agent.log_std, mu.shape).copy()


def mean_kl(p, q):
    """KL(p ‖ q) of two policies given as (μ, log σ) arrays, mean over the states."""
    return float(np.mean(gaussian_kl(*p, *q)))


one_epoch = dataclasses.replace(config, n_epochs=1)
agent.config = one_epoch
start = ppo_policy(agent, data["obs"])  # π_rollout: the policy that collected the data
lr = learning_rate(config, trainer.rollouts, trainer.t)  # the schedule's rate at this update
ratios, epoch_kl, epoch_kl_rev, total_kl, total_kl_rev = [], [], [], [], []
for _ in range(config.n_epochs):  # one epoch at a time
    before = ppo_policy(agent, data["obs"])
    info = agent.update(data, trainer.batch_rng, lr)
    after = ppo_policy(agent, data["obs"])
    ratios.append(L.ratio(L.gaussian_log_prob(data["act"], *after), data["logp"]))
    epoch_kl.append(mean_kl(after, before))  # new ‖ old, the direction of TEAC's τ
    epoch_kl_rev.append(info["epoch_kl"])  # old ‖ new, the direction PPO logs
    total_kl.append(mean_kl(after, start))
    total_kl_rev.append(mean_kl(start, after))
agent.config = config
eps = config.clip_eps
steps_per_epoch = config.n_minibatches
print(f"one update = {config.n_epochs} epochs of {steps_per_epoch} Adam steps "
      f"(minibatches of {config.batch_size}) on a rollout of {N_STEPS:,} states, "
      f"learning rate {lr:.2e}")
for k in (0, 4, 9):
    outside = np.mean(np.abs(ratios[k] - 1) > eps)
    print(f"after epoch {k + 1:2d}: ratio in [{ratios[k].min():.3f}, {ratios[k].max():.3f}], "
          f"{outside:.1%} outside [1 − ε, 1 + ε] (ε = {eps})")

# %% [markdown]
# The histogram shows the ratios of all the rollout's samples after the first, fifth and
# last epoch. Before the first step every ratio is exactly 1; one epoch of small Adam steps
# already widens the distribution and puts a few samples outside the grey band (the
# fraction is in the legend), and the later epochs widen its tails further. The band does
# not stop a ratio from leaving it: it only decides which samples still push.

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
# ## TEAC on Hopper
#
# Then TEAC with the `teac` preset (Adam on α, log β, the log-std floored at −5), at the
# paper's sizes (two layers of 256, batches of 100), but with a shorter phase of uniform
# random actions than the preset's 10,000 steps, so that it learns within a notebook. After
# training we run as many more updates as one PPO update has Adam steps, and record
#
# * for each update, the exact KL(π_θ ‖ π_θ̂) on its batch of 100 states, which the agent
#   reports as `kl_exact`: θ̂ is the policy of the update before, so this is the KL of *one
#   gradient step*, the quantity τ bounds;
# * after each update, the policy's μ and log σ on 2,048 fixed states of the replay
#   buffer, so that the KL across any number of steps can be computed afterwards.

# %%
TEAC_STEPS, TEAC_RANDOM = (2_500, 1_000) if SMALL else (15_000, 5_000)
tcfg = make_config("teac", total_steps=TEAC_STEPS, start_steps=TEAC_RANDOM,
                   update_after=TEAC_RANDOM, eval_every=10 * TEAC_STEPS, seed=0)
teac_run = Trainer(tcfg, Path(tempfile.mkdtemp(prefix="teac_np_teac_")) / "run")
teac_run.run(progress=False)
teac = teac_run.agent
tau = tcfg.tau
print(f"TEAC: trained {teac_run.t:,} steps, {teac.n_updates:,} updates; "
      f"α = {teac.alpha:.3f}, β = {teac.beta:.3f}, τ = {tau}")

rng = np.random.default_rng(0)
fixed_idx = rng.choice(teac_run.buffer.size, 2048, replace=False)
fixed_states = teac_run.buffer.obs[fixed_idx]  # real Hopper states the agent visited
N_UPDATES = config.n_epochs * config.n_minibatches  # the Adam steps of one PPO update
step_kl, policies = [], [teac.actor.predict(fixed_states)]
for _ in range(N_UPDATES):
    info = teac.update(teac_run.buffer.sample(tcfg.batch_size, teac_run.batch_rng))
    step_kl.append(info["kl_exact"])
    policies.append(tuple(x.copy() for x in teac.actor.predict(fixed_states)))
step_kl = np.array(step_kl)
print(f"{N_UPDATES} more updates: KL(π_θ ‖ π_θ̂) of one step, on its batch: median "
      f"{np.median(step_kl):.2e} = τ × {np.median(step_kl) / tau:.2f}; 10-90% "
      f"[{np.quantile(step_kl, 0.1):.2e}, {np.quantile(step_kl, 0.9):.2e}]; "
      f"above τ in {np.mean(step_kl > tau):.0%} of the updates; α after them {teac.alpha:.3f}")

# %% [markdown]
# ## The KL of a step, an epoch and an update, against τ
#
# PPO never computes a KL; its ratio clip bounds it only indirectly. Both policies are
# Gaussians before any squashing (TEAC's tanh is a bijection, so its KL is the same after
# it), so the exact KL is cheap (`teac_np.core.distributions.gaussian_kl`).
#
# **Direction.** τ bounds KL(π_θ ‖ π_θ̂), the *new* policy first. The KL that PPO logs per
# epoch (`epoch_kl`, `PPOAgent.policy_kl`) is KL(π_before ‖ π_after), the *old* one first.
# The KL is not symmetric, so we measured both directions for both methods. For a small
# change the two agree to second order (both are ½ δᵀFδ with F the Fisher information);
# they part only when the policies are far apart. The printout says how far apart they are
# here.
#
# **What is one step.** TEAC's τ is a bound on each gradient step; one PPO epoch is
# `n_minibatches` Adam steps, and one PPO update `n_epochs` times as many. The figure puts
# both methods on one axis: the number of Adam steps between the two policies compared.
# For TEAC the KL across k steps is measured between every pair of policies k updates apart
# on the 2,048 fixed states (its median and 10-90% band); for PPO on the rollout's states,
# one point per epoch (an epoch's steps apart) and the KL from the rollout's policy after
# each epoch. The two methods' states are not the same (each its own run's), nor are their
# policies (PPO's σ is one vector for all states, TEAC's a network output): the comparison
# is of how far each method moves its own policy, in the one unit, KL, that does not depend
# on the scale of the actions.


# %%
def lag_kls(policies, lag):
    """KL(π_{t+lag} ‖ π_t) and KL(π_t ‖ π_{t+lag}) for every t: two arrays."""
    pairs = range(len(policies) - lag)
    new_old = [mean_kl(policies[t + lag], policies[t]) for t in pairs]
    return np.array(new_old), np.array([mean_kl(policies[t], policies[t + lag]) for t in pairs])


lags = np.unique(np.geomspace(1, N_UPDATES, 14).astype(int))
teac_lag = {int(k): lag_kls(policies, int(k)) for k in lags}
epochs = np.arange(1, config.n_epochs + 1)
rel = np.abs(np.array(epoch_kl) / np.array(epoch_kl_rev) - 1)
print("KL(new ‖ old) against KL(old ‖ new):")
print(f"  PPO, one epoch: at most {rel.max():.1%} apart over the {config.n_epochs} epochs; "
      f"the whole update: {total_kl[-1]:.2e} against {total_kl_rev[-1]:.2e}")
for k in (1, steps_per_epoch, N_UPDATES):
    fwd, rev = lag_kls(policies, k)
    print(f"  TEAC, {k:3d} step{'s' if k > 1 else ' '} apart: medians {np.median(fwd):.2e} "
          f"against {np.median(rev):.2e}")
print("KL(new ‖ old), the direction of τ:")
print(f"  one step:         TEAC {np.median(teac_lag[1][0]):.2e} on the fixed states, "
      f"{np.median(step_kl):.2e} on its batches; PPO not measured")
print(f"  one PPO epoch:    TEAC {np.median(lag_kls(policies, steps_per_epoch)[0]):.2e}; "
      f"PPO {np.median(epoch_kl):.2e} (median over the epochs)")
print(f"  one PPO update:   TEAC {np.median(teac_lag[N_UPDATES][0]):.2e}; "
      f"PPO {total_kl[-1]:.2e} = τ × {total_kl[-1] / tau:.2f}")
growth = np.log(np.median(lag_kls(policies, 8)[0]) / np.median(teac_lag[1][0])) / np.log(8)
print(f"TEAC's KL from 1 to 8 steps apart grows as k^{growth:.2f} (k^1: a random walk of "
      "independent steps; k^2: steps all in one direction)")
print(f"mean σ of the policies: PPO {np.exp(agent.log_std).mean():.3f} (one σ per action "
      f"dimension), TEAC {np.exp(policies[-1][1]).mean():.3f} (over the fixed states)")

# %%
fig, ax = plt.subplots(figsize=(10.5, 4.2))
med = np.array([np.median(teac_lag[k][0]) for k in lags])
lo, hi = (np.array([np.quantile(teac_lag[k][0], q) for k in lags]) for q in (0.1, 0.9))
ax.fill_between(lags, lo, hi, color="C3", alpha=0.15, lw=0)
ax.loglog(lags, med, "-", color="C3", label="TEAC: KL(π_t+k ‖ π_t), median, 10-90%")
ax.loglog(lags, [np.median(teac_lag[k][1]) for k in lags], ":", color="C3",
          label="TEAC: KL(π_t ‖ π_t+k), median")
ax.plot([1], [np.median(step_kl)], "v", color="C3", ms=8,
        label="TEAC: KL(π_θ ‖ π_θ̂) on its batches (what τ bounds), median")
ax.plot(np.full(config.n_epochs, steps_per_epoch), epoch_kl, "o", color="C0", mfc="none",
        label="PPO: KL(π_after ‖ π_before) of each epoch")
ax.plot(np.full(config.n_epochs, steps_per_epoch), epoch_kl_rev, "+", color="C0",
        label="PPO: KL(π_before ‖ π_after) of each epoch (logged)")
ax.loglog(steps_per_epoch * epochs, total_kl, "s-", color="C0", ms=4,
          label="PPO: KL(π_θ ‖ π_rollout) after each epoch")
ax.loglog(steps_per_epoch * epochs, total_kl_rev, "s:", color="C0", ms=3,
          label="PPO: KL(π_rollout ‖ π_θ) after each epoch")
ax.axhline(tau, ls="--", color="k", label=f"TEAC's τ = {tau}")
ax.set_xlabel("Adam steps between the two policies compared")
ax.set_ylabel("exact KL, mean over states")
ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
savefig(fig, "09_epoch_kl_vs_tau.png")

# %% [markdown]
# What the figure and the printout say:
#
# * **The direction matters little here.** The two directions agree to about a percent or
#   better for a PPO epoch and for one TEAC step, where the KL is small; they part only for
#   TEAC across many steps, where the policies are far apart. Plotting PPO's logged
#   KL(old ‖ new) against τ, a bound on KL(new ‖ old), would have changed nothing visible.
# * **TEAC's one-step KL is of the order of τ** (the median as a multiple of τ is printed
#   above): the dual variable keeps each step near its bound, not strictly under it.
# * **Nothing bounds TEAC's KL across many steps.** It grows faster than the number of
#   steps (the printed exponent lies between a random walk's 1 and a straight line's 2:
#   consecutive steps tend to go the same way), and across one PPO update's worth of steps
#   it is many times τ.
# * **PPO's epochs each move the policy by a fraction of τ, and its whole update ends at a
#   small multiple of τ**, far below TEAC's KL across the same number of steps. The ratios
#   of every epoch are taken against one π_old, the rollout's, so the clip works against
#   the distance from that one policy however many epochs run; TEAC's θ̂ is refreshed at
#   every step, so its bound never looks further back than one step. The ratio clip's
#   indirect bound over a whole update is of the same order as TEAC's bound over one step.
#
# ## A sample far outside the region: PPO
#
# Take one real sample of the rollout, with advantage about +1 (after normalisation), and
# one with advantage about −1. We set the stored log π_old of each so that its ratio r takes
# any value we like (as if the policy had moved that far on it), and ask
# `PPOAgent.loss_grad`, the gradient of the real update, for the gradient from that one
# sample. Every non-zero gradient from one sample points along ∇_θ log π_θ(a|s), so we plot
# its component along that direction: positive means the step raises π_θ(a|s) (and r),
# negative that it lowers it.

# %%
probe = dataclasses.replace(config, norm_adv=False)  # one sample: its advantage as given
agent.config = probe
logp_now = L.gaussian_log_prob(data["act"], *ppo_policy(agent, data["obs"]))


def ppo_sample_grad(i, ratio, advantage):
    """The gradient of PPO's loss (Eq. 9) from sample i alone, over the policy's parameters
    (the mean network and the log-std), with its ratio set to ``ratio``."""
    batch = {key: value[i:i + 1].copy() for key, value in data.items()}
    batch["adv"] = np.array([advantage])
    batch["logp"] = logp_now[i:i + 1] - np.log(ratio)  # r = exp(log π_θ − log π_old)
    grad, _ = agent.loss_grad(batch)
    return np.concatenate([grad[agent.slices[0]], grad[agent.slices[1]]])


ratio_grid = np.geomspace(0.3, 3.0, 121)
ppo_push = {}
for sign in (+1, -1):
    i = int(np.argmin(np.abs(adv - sign)))
    g_logp = -ppo_sample_grad(i, 1.0, 1.0)  # at r = 1, A = 1 the gradient is −∇ log π
    u = g_logp / np.linalg.norm(g_logp)
    ppo_push[sign] = (adv[i], [-ppo_sample_grad(i, r_, adv[i]) @ u for r_ in ratio_grid])
    far_grad = ppo_sample_grad(i, 2.0, adv[i])
    print(f"sample {i} (A = {adv[i]:+.2f}) at r = 2.0, far above 1 + ε: "
          f"{np.count_nonzero(far_grad)} non-zero entries of {far_grad.size} in its gradient, "
          f"largest |entry| {np.abs(far_grad).max():.3g}")
agent.config = config
print(f"(the entropy coefficient is {config.ent_coef}: the policy's gradient is the surrogate's)")

# %% [markdown]
# The sample with A > 0 at r = 2 contributes a gradient that is *exactly* zero, every entry:
# the clipped term min(rA, clip(r)A) is flat in r there. It stops pushing, and nothing pulls
# back; if the other samples move the policy further on it, the clip does not object. The
# sample with A < 0 at the same r keeps a gradient that lowers π_θ(a|s), pulling r back
# towards 1, only because its advantage happens to point that way; likewise the sample with
# A > 0 below 1 − ε keeps pushing its ratio up (the pessimistic side of the minimum).
#
# ## A policy far outside the region: TEAC
#
# TEAC's region is a KL over states, so "far outside" means a policy whose KL to π_θ̂ is many
# times τ. We copy the trained agent (`TEACAgent.load_state(teac.state())`), set θ̂ = θ, and
# move θ away from θ̂ along d, the direction the actor's loss without its KL term wants
# (the critic's Q and β's entropy term: the loss of Eq. 45 at α = 0), on 1,024 replay
# states. At each distance we ask `TEACAgent.actor_loss_grad`, the real gradient of Eq. 45
# (through the critic, log π_θ and log π_θ̂, Eq. 13), for its component along d, at several
# values of α: the force that moves θ further out (positive) or back (negative).

# %%
far = TEACAgent(teac.obs_dim, teac.act_dim, tcfg, np.random.default_rng(0))
far.load_state(teac.state())  # a copy: networks, duals and optimiser states
far.old_actor.net.copy_from(far.actor.net)  # θ̂ = θ: the KL starts at 0
theta_hat = far.actor.flat.copy()
far_idx = fixed_idx[:1024]
s_far = np.concatenate([teac_run.buffer.obs[far_idx]] * 2)  # each state twice, with ξ and −ξ
xi = rng.standard_normal((len(far_idx), teac.act_dim)).astype(s_far.dtype)
xi = np.concatenate([xi, -xi])  # antithetic noise: less sampling noise in the KL term's force


def actor_grad(alpha):
    """Eq. 45's gradient over the actor's parameters at α, β held at the agent's value."""
    return far.actor_loss_grad(s_far, xi, alpha, far.beta)[1].copy()


def kl_at(t):
    """Mean KL(π_θ ‖ π_θ̂) on the states with θ = θ̂ + t d."""
    far.actor.flat[...] = theta_hat + t * d
    return mean_kl(far.actor.predict(s_far), far.old_actor.predict(s_far))


d = -actor_grad(0.0)
d /= np.linalg.norm(d)
t_max = 1e-3
while kl_at(t_max) < 100 * tau:  # the distance where the KL reaches 100 τ
    t_max *= 1.5
ALPHAS = (0.0, 0.1, round(teac.alpha, 2), 3.0)
distances = t_max * np.geomspace(0.02, 1.0, 30)  # the KL from about τ/25 to ≥ 100 τ
far_kl, force = [], {a: [] for a in ALPHAS}
for t in distances:
    far_kl.append(kl_at(t))
    for a in ALPHAS:
        force[a].append(-actor_grad(a) @ d)
far_kl = np.array(far_kl)
force = {a: np.array(f) for a, f in force.items()}
k = int(np.argmin(np.abs(far_kl - 20 * tau)))
h = 1e-3 * t_max
slope = (kl_at(distances[k] + h) - kl_at(distances[k] - h)) / (2 * h)  # ∂KL/∂t, exact KL
print(f"at KL = τ × {far_kl[k] / tau:.1f}: the KL term's force per unit α "
      f"{(force[3.0][k] - force[0.0][k]) / 3:.3f} (from α = 3), "
      f"{(force[0.1][k] - force[0.0][k]) / 0.1:.3f} (from α = 0.1); −∂KL/∂t of the exact KL "
      f"{-slope:.3f}")
for a in ALPHAS[1:]:
    net = force[a]
    out = far_kl[np.argmax(net < 0)] / tau if np.any(net < 0) else float("nan")
    print(f"α = {a:5}: the net force turns back towards θ̂ from KL = τ × {out:.1f}")

# %% [markdown]
# The force of the KL term is α times a number fixed by the distance: Eq. 45 is linear in
# α, so the force per unit α is the same whichever α it is measured at, and it matches the
# slope of the exact KL (the sample form of Eq. 45 estimates that slope from two
# antithetic noise draws per state). It grows with the distance, and it acts whatever any
# sample's ratio is. At α = 0 (SAC) nothing pulls back, and the push of the critic moves θ
# on; the larger α, the nearer to θ̂ the distance where the pull overcomes the push (the
# printed KL at which each α's net force changes sign).

# %%
fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
for sign, color in ((+1, "C0"), (-1, "C1")):
    a_i, push = ppo_push[sign]
    ax0.plot(ratio_grid, push, color=color, label=f"sample with A = {a_i:+.2f}")
ax0.axvspan(1 - eps, 1 + eps, color="0.9", zorder=-1, label="[1 − ε, 1 + ε]")
ax0.axhline(0, color="k", lw=0.5)
ax0.set_xlabel("ratio r of the sample")
ax0.set_ylabel("−∇L · ∇log π / |∇log π|  (> 0: raises π(a|s))")
ax0.set_title("PPO: one sample's gradient (PPOAgent.loss_grad)", fontsize=9)
ax0.legend(fontsize=8)
for a, color in zip(ALPHAS, ("k", "C2", "C3", "C4"), strict=True):
    ax1.semilogx(far_kl / tau, force[a], color=color, label=f"α = {a:g}" + (
        " (the trained agent's)" if a == ALPHAS[2] else " (no KL term)" if a == 0 else ""))
ax1.axvline(1, color="k", ls="--", lw=1, label="KL = τ")
ax1.axhline(0, color="k", lw=0.5)
ax1.set_xlabel("KL(π_θ ‖ π_θ̂) / τ, mean over 1,024 replay states")
ax1.set_ylabel("−∇L · d  (> 0: moves θ further out)")
ax1.set_title("TEAC: the actor's gradient along d (TEACAgent.actor_loss_grad)", fontsize=9)
ax1.legend(fontsize=8)
savefig(fig, "09_far_sample.png")

# %% [markdown]
# ## How α responds (Eq. 47-49)
#
# The force above is proportional to α; α itself is moved by Eq. 49 with the gradient of
# Eq. 47, ∂L/∂α = τ − KL̂, which is negative while the batch's KL exceeds τ, so α rises. We
# run one real `TEACAgent.update` on a copy of the agent whose policy is pushed to about
# 20 τ from θ̂, on a batch of real transitions of those states, and then hold that batch's
# KL and apply the dual rule alone for many updates: the `teac` preset's Adam on α (the
# agent's own `_dual_update`, its Adam state continued) and the paper's plain projected step
# α ← max(0, α − ω_α ∂L/∂α) (`teac_np.core.losses.dual_step`).

# %%
kl_at(distances[k])  # θ = θ̂ + t d with the KL near 20 τ
buf = teac_run.buffer
rows = far_idx[:tcfg.batch_size]
batch = (buf.obs[rows], buf.act[rows], buf.rew[rows], buf.next_obs[rows], buf.done[rows])
alpha_before = far.alpha
info = far.update(batch)
grad_alpha = tau - info["kl_estimate"]  # Eq. 47's ∂L/∂α of this batch
print(f"one update on the far batch: KL(π_θ ‖ π_θ̂) = τ × {info['kl_exact'] / tau:.1f} "
      f"(exact), τ × {info['kl_estimate'] / tau:.1f} (Eq. 47's sample estimate); "
      f"α {alpha_before:.5f} → {far.alpha:.5f}")
N_DUAL = 5_000
adam_alpha, plain_alpha = [far.alpha], [far.alpha]
for _ in range(N_DUAL):
    adam_alpha.append(far._dual_update("alpha", adam_alpha[-1], grad_alpha, tcfg.lr_alpha))
    plain_alpha.append(TL.dual_step(plain_alpha[-1], grad_alpha, tcfg.lr_alpha, "direct"))
print(f"KL held there for {N_DUAL:,} updates (ω_α = {tcfg.lr_alpha}): α → {adam_alpha[-1]:.3f} "
      f"with Adam (the teac preset), → {plain_alpha[-1]:.4f} with the plain step (the paper)")
print(f"mean change per update: Adam {(adam_alpha[-1] - adam_alpha[0]) / N_DUAL:.2e}; plain "
      f"{(plain_alpha[-1] - plain_alpha[0]) / N_DUAL:.2e} = ω_α (KL̂ − τ) = "
      f"{-tcfg.lr_alpha * grad_alpha:.2e}")

fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(adam_alpha, label="Adam on α (the teac preset)")
ax.plot(plain_alpha, label="plain projected step, Eq. 49 (the paper)")
ax.set_xlabel(f"updates with the KL held at τ × {info['kl_estimate'] / tau:.0f}")
ax.set_ylabel("α")
ax.legend(fontsize=8)
savefig(fig, "09_alpha_response.png")

# %% [markdown]
# α is a slow, integrating controller. Adam moves it by about ω_α per update whatever the
# size of the excess; the plain step by ω_α (KL̂ − τ), smaller still. Either way α changes by
# a small fraction of itself over hundreds of updates, while the actor takes a step every
# update. The immediate restoring force is the α·KL term of the actor's loss at the current
# α; the dual step only tunes its strength, over many updates, until the KL averages τ.
#
# So the two regions differ in kind: PPO's clip removes a sample's push once its ratio is
# outside, and never pulls back by itself; TEAC's penalty pulls back with a force that grows
# with the distance and with α, but it bounds one step at a time, not the distance that many
# steps add up to.
#
# ## What to try next
#
# * Run the update with `clip_eps = 0.1` or `0.3` (`make_ppo_config(clip_eps=...)`) and
#   watch the KL of the epochs follow it.
# * Raise the learning rate of the studied update: the ratio clip lets the KL grow with the
#   epochs, while a KL bound would not.
# * Train TEAC with a smaller τ (`make_config("teac", tau=...)`) and see whether the KL
#   across 32 or 320 of its steps comes down with it.
# * Refresh θ̂ only every 32 updates (`old_policy_refresh=32`, an extension not in the
#   paper): τ then bounds the KL across 32 steps, as PPO's clip roughly bounds an epoch's.
