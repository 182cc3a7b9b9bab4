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
# # 7. The paper against its published code
#
# The authors' code (a trimmed copy of Spinning Up's PyTorch SAC) departs from the paper in
# five ways (`derivations/published_code.md`, sections 1-5). The first three change the
# mathematics. teac-np's `paper` variant follows the paper exactly; each of those three
# departures is a config field (the third is two: the duals' parameterisation and their
# optimiser), and `make_config("published-code")` sets all four fields:
#
# * `old_logp_source`: `same-action`, log π_θ̂ at the action ã ~ π_θ (Eq. 41, 45, 47), or
#   `independent-sample`, at a fresh sample â ~ π_θ̂ (published code);
# * `actor_old_term`: `True` keeps −α log π_θ̂(ã|s) in the actor loss (Eq. 45); `False`
#   leaves (α+β) log π − Q (published code);
# * `dual_param`: `direct` steps α, β and projects onto [0, ∞) (Eq. 49); `log` steps
#   log α, log β (published code);
# * `dual_optimizer`: `sgd` is the plain step of Eq. 49; `adam` (published code).
#
# This notebook shows each departure on **one batch with the same agent weights and the
# same noise ξ**, then measures the effect on a short Hopper run. The other two departures
# do not change the numbers: Spinning Up's critic freeze does nothing (it iterates a spent
# generator, openai/spinningup #329) and costs only compute; and the published code seeds
# torch and numpy but not the environment (teac-np's `Trainer` seeds everything from one
# seed).

# %%
import dataclasses
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.analysis.runs import read_progress
from teac_np.checks import gradcheck
from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.core.agent import TEACAgent
from teac_np.core.optim import Adam
from teac_np.training.config import make_config
from teac_np.training.loop import Trainer

N_REPEATS = 300 if SMALL else 2000  # fresh noise draws for the estimator histograms
N_DUAL_STEPS = 20_000 if SMALL else 200_000  # simulated dual updates
RUNS = Path(tempfile.mkdtemp(prefix="teac_np_paper_vs_code_"))
setup_printing()
rng = np.random.default_rng(0)


# %% [markdown]
# ## One agent, one batch
#
# A short float64 run on Hopper-v5 (11-dimensional states, 3 actions) gives an agent with
# a critic that has learned something and a replay buffer of real transitions. In
# Algorithm 1 θ̂ is then exactly one gradient step behind θ. One minibatch and one draw of
# the noise ξ are fixed for every comparison below.

# %%
OBS, ACT, N = 11, 3, 100
probe_steps = 2_000 if SMALL else 10_000
config = make_config("paper", env="Hopper-v5", seed=1, hidden=(64, 64), dtype="float64",
                     total_steps=probe_steps, start_steps=1_000, update_after=500,
                     eval_every=probe_steps, eval_episodes=1)
trainer = Trainer(config, RUNS / "probe").run(progress=False)
agent, buffer = trainer.agent, trainer.buffer
batch = buffer.sample(N, rng)
s = batch[0]
xi = rng.standard_normal((N, ACT))  # the noise of ã = f_θ(ξ; s), shared by every variant
mu, log_std, _ = agent.actor.forward(s)
mu_old, log_std_old, _ = agent.old_actor.forward(s)
kl_exact = float(np.mean(dist.gaussian_kl(mu, log_std, mu_old, log_std_old)))
print(f"α = {agent.alpha:.6f}, β = {agent.beta:.6f}; exact mean KL(π_θ ‖ π_θ̂) on the batch "
      f"= {kl_exact:.2e} (τ = {config.tau})")

# %% [markdown]
# ## Departure 1: where log π_θ̂ is evaluated
#
# Same action: log π_θ̂(ã|s) with ã = tanh(u), u from π_θ (computed from u). Independent:
# log π_θ̂(â|s) at its own sample â. The mean of log π_θ(ã) − log π_θ̂(·) is then
#
# * same action: an unbiased estimate of KL(π_θ ‖ π_θ̂) (Eq. 47's dual gradient);
# * independent: an estimate of H(π_θ̂) − H(π_θ), an entropy *difference*, not a KL — and
#   a noisy one, because two unrelated samples of log-densities are subtracted.

# %%
u, a_pi, logp = dist.sample(mu, log_std, xi)
logp_old_same = dist.log_prob_from_u(u, mu_old, log_std_old)
xi_old = rng.standard_normal((N, ACT))
_, _, logp_old_indep = dist.sample(mu_old, log_std_old, xi_old)
print(f"same action : mean(log π_θ − log π_θ̂) = {np.mean(logp - logp_old_same):+.2e}, "
      f"per-sample std {np.std(logp - logp_old_same):.2e}")
print(f"independent : mean(log π_θ − log π_θ̂) = {np.mean(logp - logp_old_indep):+.2e}, "
      f"per-sample std {np.std(logp - logp_old_indep):.2e}")
print(f"exact KL = {kl_exact:.2e}; τ = {config.tau}")

# %%
def estimates(mu_p, ls_p, mu_q, ls_q, repeats=N_REPEATS):
    """Batch means of log π_p − log π_q, at the same actions and at independent samples."""
    same, indep = [], []
    for _ in range(repeats):
        u_p, _, lp = dist.sample(mu_p, ls_p, rng.standard_normal(mu_p.shape))
        _, _, lq = dist.sample(mu_q, ls_q, rng.standard_normal(mu_q.shape))
        same.append(np.mean(lp - dist.log_prob_from_u(u_p, mu_q, ls_q)))
        indep.append(np.mean(lp - lq))
    return np.array(same), np.array(indep)


near = estimates(mu, log_std, mu_old, log_std_old)
far_mu, far_ls = mu_old + 0.3, log_std_old - 0.2  # a distant old policy, for contrast
far = estimates(mu, log_std, far_mu, far_ls)
kl_far = float(np.mean(dist.gaussian_kl(mu, log_std, far_mu, far_ls)))
print(f"θ̂ one step behind: same-action mean {near[0].mean():+.2e} ± {near[0].std():.1e}, "
      f"independent {near[1].mean():+.2e} ± {near[1].std():.1e}; KL {kl_exact:.2e}")
print(f"distant θ̂       : same-action mean {far[0].mean():+.3f} ± {far[0].std():.3f}, "
      f"independent {far[1].mean():+.3f} ± {far[1].std():.3f}; KL {kl_far:.3f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
for ax, (same, indep), kl_true, title in ((axes[0], near, kl_exact, "θ̂ one step behind θ"),
                                          (axes[1], far, kl_far, "a distant θ̂")):
    bins = np.linspace(min(same.min(), indep.min()), max(same.max(), indep.max()), 60)
    ax.hist(indep, bins=bins, alpha=0.6, label="independent sample (published code)")
    ax.hist(same, bins=bins, alpha=0.6, label="same action (paper)")
    ax.axvline(kl_true, color="k", lw=1.5, label="exact KL")
    ax.axvline(config.tau, color="k", ls="--", lw=1, label="τ")
    ax.set_xlabel(f"batch mean of log π_θ − log π_θ̂ (N = {N})")
    ax.set_title(title)
    ax.legend(fontsize=8)
savefig(fig, "07_old_logp_estimators.png")

# %% [markdown]
# ## Departure 2: the actor gradient with and without the π_θ̂ term
#
# The gradient of Eq. 45 by the agent's own chain, `TEACAgent.actor_loss_grad` (Eq. 13 plus
# the path of ã into log π_θ̂, the phase `update` runs), with θ̂ and the critics held
# fixed; an agent whose config drops the π_θ̂ term gives the published code's gradient.
# First, two checks that this chain is the right one: a finite difference of the loss along
# a random direction of θ, and the agent's own step (a fresh Adam's first step is
# −lr g/(|g| + ε), so it reveals g).

# %%
without_old_term = TEACAgent(OBS, ACT, dataclasses.replace(config, actor_old_term=False),
                             np.random.default_rng(3))


def actor_gradient(weights_of, s, xi, alpha, beta, old_term=True):
    """Eq. 45 and its gradient in the actor's flat parameters, at the weights of the agent
    ``weights_of``, by the agent's chain (with or without the π_θ̂ term)."""
    chain = weights_of
    if not old_term:
        chain = without_old_term
        chain.load_state(weights_of.state())
    loss, grad = chain.actor_loss_grad(s, xi, alpha, beta)
    return loss, grad.copy()


def paper_gradient(old_term=True, alpha=None, beta=None, s=s, xi=xi):
    alpha = agent.alpha if alpha is None else alpha
    beta = agent.beta if beta is None else beta
    return actor_gradient(agent, s, xi, alpha, beta, old_term)


_, g_paper = paper_gradient()
check = gradcheck.vjp_check("Eq. 45 d_theta", lambda: paper_gradient()[0], agent.actor.flat,
                            g_paper, rng)
print(gradcheck.format_report([check]))

# %%
probe = TEACAgent(OBS, ACT, config, np.random.default_rng(2))
probe.load_state(agent.state())
probe.actor_opt = Adam(probe.actor.flat, config.lr_actor)  # fresh: first step reveals g
before = TEACAgent(OBS, ACT, config, np.random.default_rng(2))
before.load_state(probe.state())  # θ and θ̂ before the update
alpha_before, beta_before = probe.alpha, probe.beta
xi_update = np.concatenate([xi, rng.standard_normal((N, ACT))])  # rows :N for s, N: for s'
probe.update(batch, xi=xi_update)
before.critic.flat[...] = probe.critic.flat  # Eq. 44: the critics after their step
_, g_probe = actor_gradient(before, s, xi, alpha_before, beta_before)
step_taken = probe.actor.flat - before.actor.flat
step_predicted = -config.lr_actor * g_probe / (np.abs(g_probe) + 1e-8)
print("max |agent's actor step − step from this chain| =",
      f"{np.max(np.abs(step_taken - step_predicted)):.1e} (lr = {config.lr_actor})")

# %% [markdown]
# Now the two losses on the same weights and ξ, and a third reference: SAC's gradient at
# temperature β (loss β log π − Q). With θ̂ one step behind, the paper's gradient is SAC(β)'s
# plus α times a zero-mean score term (notebook 4), plus α ∇KL(π_θ ‖ π_θ̂), which vanishes
# at θ̂ = θ; the published code's is SAC's at temperature α + β. The noise shrinks with
# the batch size, the temperature gap does not.

# %%
def cosine(x, y):
    return float(x @ y / (np.linalg.norm(x) * np.linalg.norm(y)))


_, g_published = paper_gradient(old_term=False)
_, g_sac_beta = paper_gradient(old_term=False, alpha=0.0)
g_old_term = g_paper - g_published
print(f"‖g_paper‖ = {np.linalg.norm(g_paper):.4f}, ‖g_published‖ = "
      f"{np.linalg.norm(g_published):.4f}, cos = {cosine(g_paper, g_published):+.3f}")
print(f"the π_θ̂ term's own gradient: ‖g_paper − g_published‖ = {np.linalg.norm(g_old_term):.4f}")
print(f"entropy temperature of the actor step: paper ≈ β = {agent.beta:.4f} (in expectation), "
      f"published code α + β = {agent.alpha + agent.beta:.4f}")
_, g_q_only = paper_gradient(old_term=False, alpha=0.0, beta=0.0)
print(f"the critic's part alone (loss −Q): ‖g_Q‖ = {np.linalg.norm(g_q_only):.4f}")
print(f"cos(g_paper, g_SAC(β)) = {cosine(g_paper, g_sac_beta):+.3f}; "
      f"cos(g_published, g_SAC(β)) = {cosine(g_published, g_sac_beta):+.3f}")

# %%
sizes = (25, 100, 400, 1600) if SMALL else (25, 100, 400, 1600, 6400)
gaps = []
for n in sizes:
    s_n, xi_n = buffer.sample(n, rng)[0], rng.standard_normal((n, ACT))
    g_p = paper_gradient(s=s_n, xi=xi_n)[1]
    g_pub = paper_gradient(old_term=False, s=s_n, xi=xi_n)[1]
    g_b = paper_gradient(old_term=False, alpha=0.0, s=s_n, xi=xi_n)[1]
    gaps.append((np.linalg.norm(g_p - g_b), np.linalg.norm(g_p - g_pub), np.linalg.norm(g_b)))
gaps = np.array(gaps)
for n, (noise, gap, ref) in zip(sizes, gaps, strict=True):
    print(f"N = {n:5d}: ‖g_paper − g_SAC(β)‖ = {noise:.4f}, ‖g_paper − g_published‖ = "
          f"{gap:.4f}, ‖g_SAC(β)‖ = {ref:.4f}")

# %%
fig, ax = plt.subplots(figsize=(6, 4))
ax.loglog(sizes, gaps[:, 0], "o-", label="‖g_paper − g_SAC(β)‖ (score noise)")
ax.loglog(sizes, gaps[:, 1], "s-", label="‖g_paper − g_published‖ (π_θ̂ term)")
ax.loglog(sizes, gaps[0, 0] * np.sqrt(sizes[0] / np.array(sizes)), "k:", lw=1, label="∝ 1/√N")
ax.set_xlabel("batch size N")
ax.set_ylabel("gradient norm")
ax.set_title("θ̂ one step behind: what the π_θ̂ term contributes")
ax.legend(fontsize=8)
savefig(fig, "07_actor_gradients.png")

# %% [markdown]
# ## Departure 3: stepping α or log α, with SGD or Adam
#
# On this batch the trust region is slack, so ∂L/∂α = τ − KL̂ > 0 and α should fall. One
# step of Eq. 49 directly or on log α is nearly the same number. Over many updates they
# differ: plain steps at lr_α = 1e-4 barely move α, while Adam — which the published code
# uses on log α — moves log α by about lr_α per update whatever the gradient's size, as
# long as the gradient keeps its sign. In the published code it does not: its KL estimate
# is the independent-sample one, whose spread per batch (departure 1) is far larger than
# τ, so τ − KL̂ flips sign and Adam's averaging slows α down. The short run below measures
# what α actually does.

# %%
_, grad_alpha = losses.alpha_loss(agent.alpha, logp, logp_old_same, config.tau)
print(f"∂L/∂α on this batch = τ − KL̂ = {grad_alpha:+.6f}")
for param in ("direct", "log"):
    print(f"one {param:6s} step: α {agent.alpha:.8f} → "
          f"{losses.dual_step(agent.alpha, grad_alpha, config.lr_alpha, param):.8f}")


# %%
def dual_trajectory(param, optimizer, grad=grad_alpha, n_steps=N_DUAL_STEPS, lr=1e-4):
    """α over n_steps updates with a constant gradient, as each scheme would move it."""
    alpha, path = 1.0, np.empty(n_steps + 1)
    path[0] = alpha
    adam = Adam(np.array([np.log(alpha) if param == "log" else alpha]), lr)
    for k in range(1, n_steps + 1):
        if optimizer == "sgd":
            alpha = losses.dual_step(alpha, grad, lr, param)
        else:
            adam.step(np.array([grad]))
            if param == "direct":
                adam.params[0] = max(0.0, adam.params[0])
            alpha = float(np.exp(adam.params[0]) if param == "log" else adam.params[0])
        path[k] = alpha
    return path


schemes = {(p, o): dual_trajectory(p, o) for p in ("direct", "log") for o in ("sgd", "adam")}
print("(a constant gradient: the upper bound of how fast each scheme can move α)")
for (param, opt_name), path in schemes.items():
    print(f"{param:6s} + {opt_name:4s}: α after {N_DUAL_STEPS:,} updates = {path[-1]:.4g}")

# %%
fig, ax = plt.subplots(figsize=(6.4, 4))
for (param, opt_name), path in schemes.items():
    tag = " (paper, Eq. 49)" if (param, opt_name) == ("direct", "sgd") else (
        " (published code)" if (param, opt_name) == ("log", "adam") else "")
    ax.plot(np.maximum(path, 1e-6), ls="--" if (param, opt_name) == ("log", "sgd") else "-",
            label=f"{param} + {opt_name}{tag}")
ax.set_yscale("log")
ax.set_xlabel("updates (constant gradient τ − KL̂ from the batch)")
ax.set_ylabel("α")
ax.set_title("α under a slack trust region, lr_α = 1e-4")
ax.legend(fontsize=8)
savefig(fig, "07_dual_schemes.png")

# %% [markdown]
# ## The measured effect on a short run
#
# `paper` (the paper as written) against `published-code` (all four fields switched), same
# seed, same sizes. One seed of a short run says what the departures do to α, β and the entropy; it
# cannot say which variant learns Hopper better (that needs the seeds and lengths of
# notebook 6's committed results).

# %%
if SMALL:
    run_overrides = dict(total_steps=2_500, hidden=(64, 64), start_steps=1_000,
                         update_after=500, eval_every=500, eval_episodes=2)
else:
    run_overrides = dict(total_steps=20_000, eval_every=2_000, eval_episodes=5)
histories = {}
for variant in ("paper", "published-code"):
    start = time.perf_counter()
    run_config = make_config(variant, env="Hopper-v5", seed=0, **run_overrides)
    Trainer(run_config, RUNS / variant).run(progress=False)
    histories[variant] = read_progress(RUNS / variant)
    last = {k: histories[variant][k][-1] for k in ("eval_return_mean", "alpha", "beta")}
    print(f"{variant:15s}: {time.perf_counter() - start:5.1f} s; final return "
          f"{last['eval_return_mean']:.1f}, α = {last['alpha']:.5f}, β = {last['beta']:.5f}")

# %%
fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
panels = [("eval_return_mean", "evaluation return", False), ("alpha", "α", False),
          ("beta", "β", True), ("entropy", "entropy estimate −mean log π", False)]
for ax, (column, title, log) in zip(axes.flat, panels, strict=True):
    for variant, prog in histories.items():
        ok = np.isfinite(prog[column])
        ax.plot(prog["step"][ok], prog[column][ok], "o-", ms=3, label=variant)
    if log:
        ax.set_yscale("log")
    ax.set_title(title)
    ax.legend(fontsize=8)
for ax in axes[1]:
    ax.set_xlabel("environment steps")
fig.suptitle("Hopper-v5, seed 0: the paper as written against the published code")
savefig(fig, "07_short_run.png")

# %% [markdown]
# ## What to try next
#
# * Switch on one departure at a time (`make_config("paper", actor_old_term=False)`,
#   `make_config("paper", dual_optimizer="adam", dual_param="log")`, ...) and rerun the short
#   run: which departure moves α the most?
# * Refresh θ̂ only every 1,000 updates (`old_policy_refresh=1000`) and redo departure 2:
#   does the π_θ̂ term now contribute more than noise?
# * With `old_logp_source="independent-sample"`, the critic target of Eq. 41 gets
#   α(log π_θ̂(â) − log π_θ(a')): estimate its bias and variance on the batch above.
# * Compare the published code's α after 100,000 updates (Adam on log α) with SAC's
#   learned temperature: is the published TEAC SAC in disguise?
