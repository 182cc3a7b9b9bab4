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
# # 6. Training on Hopper
#
# Algorithm 1 inside the `teac` preset's schedule, Stable-Baselines3's (10,000 uniform
# random actions first, then one update per environment step, deterministic evaluations),
# on Gymnasium's Hopper-v5. This notebook teaches how to
#
# * build a run from `teac_np.training.config.make_config` and train it from the notebook with live
#   progress (`teac_np.training.loop.Trainer(config, out_dir).run(progress=True)`);
# * read what a run logs (`progress.csv`: one row per evaluation, with the diagnostics of
#   the last update block, here one update — α, β, the sample and the exact
#   KL(π_θ ‖ π_θ̂), the entropy estimate −mean log π and its bound η, the dual function of
#   Eq. 15);
# * draw the learning curve and the diagnostics figure (`teac_np.analysis.plotting`);
# * answer a question the paper leaves open: **is the trust region ever active?** With θ̂
#   one gradient step behind θ (Algorithm 1, line 13), is KL(π_θ ‖ π_θ̂) ever near τ, and
#   does α (Eq. 47-49) move?
# * load the committed Hopper results (`teac-paper` and `sac-eq48`, seeds 0-2) and compare.
#
# With `TEAC_NP_SMALL=1` the run is tiny (2,500 steps, 64×64 networks: a smoke test of the
# pipeline, not of learning). Without it the run is 20,000 steps at the paper's sizes
# (10,000 updates; the training cell prints how long they took); interrupt the kernel to
# stop early: the run saves and returns.

# %%
import os
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from teac_np.analysis.notebook import FIGDIR, SMALL, repo_root, savefig, setup_printing
from teac_np.analysis.plotting import plot_runs
from teac_np.analysis.runs import aligned, group_runs, read_progress
from teac_np.training.config import field_docs, make_config
from teac_np.training.loop import Trainer

RUN_DIR = Path(tempfile.mkdtemp(prefix="teac_np_hopper_")) / "teac_seed0"
setup_printing()
try:
    ROOT = repo_root()
except FileNotFoundError:  # outside a checkout: only TEAC_NP_RESULTS_DIR can name results
    ROOT = None
print("committed results:", "results/ of this checkout" if ROOT else "none (not a checkout)")
print("this run writes to a temporary directory:", f".../{RUN_DIR.parent.name}/{RUN_DIR.name}")

# %% [markdown]
# ## The configuration
#
# Table 1 and the `teac` preset's base (SB3's schedule and numerics) are the defaults; only
# the run length, the evaluation schedule and (in small mode) the sizes change. Every field
# has a one-line description, the same text the command line shows as help.

# %%
if SMALL:
    overrides = dict(total_steps=2_500, hidden=(64, 64), start_steps=1_000, update_after=500,
                     eval_every=500, eval_episodes=2)
else:
    overrides = dict(total_steps=20_000, eval_every=2_000, eval_episodes=5)
config = make_config("teac", env="Hopper-v5", seed=0, **overrides)
docs = field_docs()
for name in ("variant", "tau", "eta", "alpha_init", "beta_init", "lr_alpha", "lr_beta",
             "hidden", "total_steps", "start_steps", "update_after", "update_every",
             "eval_every", "eval_episodes"):
    print(f"{name:14s} = {getattr(config, name)!s:12s} {docs[name]}")

# %% [markdown]
# ## Train, with live progress
#
# The progress bar shows the last evaluation return, α, β and the exact KL of the last
# update block.

# %%
start = time.perf_counter()
trainer = Trainer(config, RUN_DIR).run(progress=True)
print(f"{trainer.t} environment steps, {trainer.agent.n_updates} updates in "
      f"{time.perf_counter() - start:.1f} s; files: {sorted(p.name for p in RUN_DIR.iterdir())}")

# %% [markdown]
# ## What the run logged
#
# One row per evaluation. The diagnostics are means over the update block before it.

# %%
progress = read_progress(RUN_DIR)
columns = ("step", "eval_return_mean", "alpha", "beta", "kl_exact", "entropy", "eta")
print("  ".join(f"{c:>16s}" for c in columns))
for i in range(len(progress["step"])):
    print("  ".join(f"{progress[c][i]:>16.5g}" for c in columns))

# %% [markdown]
# ## The learning curve
#
# The average return of deterministic evaluation episodes (the policy's mean action
# tanh μ), with one standard deviation over the episodes, and the return of recent
# training episodes (stochastic actions; uniform random ones before `start_steps`).

# %%
fig, ax = plt.subplots(figsize=(6.4, 4))
steps, mean, std = progress["step"], progress["eval_return_mean"], progress["eval_return_std"]
ax.plot(steps, mean, "o-", label="evaluation (deterministic)")
ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
ax.plot(steps, progress["train_return_recent"], "s--", ms=3, label="training episodes (recent)")
ax.axvline(config.start_steps, color="gray", ls=":", lw=1, label="end of random actions")
ax.set_xlabel("environment steps")
ax.set_ylabel("return")
ax.set_title(f"{config.env}, TEAC, seed {config.seed}")
ax.legend()
savefig(fig, "06_learning_curve.png")

# %% [markdown]
# ## The package's figures
#
# `plot_runs` groups run directories by variant and writes a learning-curve PNG and a
# diagnostics PNG (α, β, exact KL against τ, entropy against η).

# %%
curve_png, diag_png = plot_runs([RUN_DIR], FIGDIR / "06_plot_runs_curve.png",
                                FIGDIR / "06_plot_runs_diagnostics.png")
display(Image(filename=str(curve_png)))
display(Image(filename=str(diag_png)))

# %% [markdown]
# ## Is the trust region ever active?
#
# The KL constraint is active when KL(π_θ ‖ π_θ̂) reaches τ; only then does Eq. 47 push α
# up. Below: the exact KL (from the Gaussian parameters, notebook 2) and the sample
# estimate mean(log π_θ − log π_θ̂) against τ, and α. If the KL stays below τ, Eq. 49's
# plain step lowers α by lr_α (τ − KL) per update: the predicted total (each logged block's
# mean KL standing in for all the updates since the previous evaluation) is compared with
# what α did. The `teac` preset steps α by Adam instead, whose step is about lr_α in size
# whatever the gap (`derivations/dual_function.md`), so there α moves further than this
# prediction.

# %%
logged = np.isfinite(progress["kl_exact"])
kl, kl_hat = progress["kl_exact"][logged], progress["kl_estimate"][logged]
alpha_log = progress["alpha"][logged]
updates = progress["updates"][logged]
above = int(np.sum(kl >= config.tau))
per_interval = np.diff(np.concatenate([[0.0], updates]))
predicted_change = -config.lr_alpha * np.sum(per_interval * (config.tau - kl))
print(f"exact KL over the logged blocks: min {kl.min():.2e}, max {kl.max():.2e}, "
      f"τ = {config.tau}; largest KL/τ = {kl.max() / config.tau:.3f}")
print(f"KL ≥ τ in {above} of {len(kl)} logged update blocks")
print(f"α: {config.alpha_init} → {alpha_log[-1]:.6f} (change "
      f"{alpha_log[-1] - config.alpha_init:+.2e}; predicted from the logged KL "
      f"{predicted_change:+.2e})")
verdict = "was active at some point" if above else "was never active"
print(f"answer for this run: the trust region {verdict}; α stayed within "
      f"{abs(alpha_log[-1] - config.alpha_init):.1e} of its initial value")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
axes[0].semilogy(progress["step"][logged], kl, "o-", label="exact KL(π_θ ‖ π_θ̂)")
axes[0].semilogy(progress["step"][logged], np.abs(kl_hat), "s--", ms=3,
                 label="|sample estimate| (Eq. 47)")
axes[0].axhline(config.tau, color="k", ls="--", lw=1, label="τ")
axes[0].set_xlabel("environment steps")
axes[0].set_title("KL to the old policy, one step behind")
axes[0].legend()
axes[1].plot(progress["step"][logged], alpha_log, "o-", label="α")
axes[1].plot(progress["step"][logged], progress["beta"][logged], "s-", ms=3, label="β")
axes[1].set_xlabel("environment steps")
axes[1].set_yscale("log")
axes[1].set_title("dual variables")
axes[1].legend()
savefig(fig, "06_trust_region.png")

# %% [markdown]
# ## The committed results
#
# `results/hopper/<variant>_seed<k>/` holds the project's longer runs, seeds 0-2, each with
# `progress.csv` and `config.json`. Their `config.json` says `variant` `teac` and `sac`, but
# neither is what those presets make in this version of the code, so the figures and
# printouts below label them by the configurations' stable names
# (`results/hopper/README.md`):
# * `teac_seed<k>` is `teac-paper`, the paper as written (β and α by Eq. 49's plain step,
#   log-std clamp −20), which `make_config("paper")` makes;
# * `sac_seed<k>` is `sac-eq48`, α ≡ 0 with β by Eq. 48's plain projected step at the
#   published code's schedule, which `make_config("sac", dual_param="direct",
#   dual_optimizer="sgd", update_after=1000, update_every=50, critic_loss_half=False,
#   tanh_eps=0.0)` makes.
#
# The environment variable `TEAC_NP_RESULTS_DIR` points the notebook elsewhere (the tests
# use it).

# %%
NAMES = {"teac": "teac-paper", "sac": "sac-eq48"}  # the runs' variant -> the configuration
results_env = os.environ.get("TEAC_NP_RESULTS_DIR")
RESULTS = Path(results_env) if results_env else (ROOT / "results" / "hopper" if ROOT else None)
expected = [f"{variant}_seed{seed}" for variant in ("teac", "sac") for seed in range(3)]
committed = [RESULTS / name for name in expected if RESULTS is not None
             and (RESULTS / name / "progress.csv").is_file()
             and (RESULTS / name / "config.json").is_file()]
missing = [name for name in expected if RESULTS is None or RESULTS / name not in committed]
# the directory as the checkout names it (results/hopper), not as this machine's disk does
SHOWN = (RESULTS.relative_to(ROOT).as_posix() if RESULTS is not None and ROOT is not None
         and RESULTS.is_relative_to(ROOT) else RESULTS)
if not committed:
    print(f"No committed results under {SHOWN} yet (expected <variant>_seed<k>/progress.csv "
          "and config.json); skipping this section.")
else:
    print(f"found {len(committed)} runs under {SHOWN}: {[p.name for p in committed]}")
    if missing:
        print(f"missing (left out of the figures): {missing}")

# %%
if committed:
    curve, diagnostics = plot_runs(committed, FIGDIR / "06_results_curve.png",
                                   FIGDIR / "06_results_diagnostics.png", names=NAMES)
    display(Image(filename=str(curve)))
    display(Image(filename=str(diagnostics)))
else:
    print("skipped: no committed results to plot")

# %% [markdown]
# Final returns per variant (mean ± std over seeds at the last evaluation step of any of its
# runs), the returns at the steps of the paper's Figure 1 where the runs reach them, and
# the trust-region question over whole runs. A run that stopped early has no value at the
# later steps (`aligned` puts NaN there), so each mean is over the seeds that reached the
# step, and the line says how many did: `teac_seed0` (`teac-paper`) stopped after its
# evaluation at step 44,000, when its critic loss overflowed (notebook 8 replays why).

# %%
def summarise(run_dirs):
    """variant -> (shared steps, (runs, steps) returns, (runs, steps) KL, a config dict)."""
    summary = {}
    for variant, runs in group_runs(run_dirs, names=NAMES).items():
        steps_v, returns = aligned(runs, "eval_return_mean")
        _, kls = aligned(runs, "kl_exact")
        summary[variant] = (steps_v, returns, kls, runs[0][2])
    return summary


def over_seeds(values):
    """'mean ± std' over the seeds that reached the step, and how many did if not all."""
    reached = values[np.isfinite(values)]
    text = f"{reached.mean():.0f} ± {reached.std():.0f}"
    if reached.size == values.size:
        return text
    return f"{text} ({reached.size} of {values.size} seeds)"


if committed:
    for variant, (steps_v, returns, kls, config_v) in summarise(committed).items():
        tau_v = config_v.get("tau")
        print(f"{variant}: {len(returns)} seeds, step {steps_v[-1]:.0f}: "
              f"return {over_seeds(returns[:, -1])}")
        for mark in (100_000, 300_000, 1_000_000):
            if steps_v[-1] >= mark:
                j = int(np.argmin(np.abs(steps_v - mark)))
                print(f"   at step {steps_v[j]:.0f}: {over_seeds(returns[:, j])}")
        finite = np.isfinite(kls)
        print(f"   exact KL: max {np.nanmax(kls):.2e}; KL ≥ τ = {tau_v} in "
              f"{int(np.sum(kls[finite] >= tau_v))} of {int(finite.sum())} logged blocks")
        if config_v.get("alpha_init") == 0 and not config_v.get("learn_alpha", True):
            print("   (α = 0 throughout: this variant has no trust region; KL for reference)")
else:
    print("skipped: no committed results to summarise")

# %% [markdown]
# ## What to try next
#
# * Train `make_config("sac", ...)` with the same seed and compare the curves: with α = 0
#   TEAC's updates are SAC's with learned temperature β.
# * Refresh the old policy less often (`old_policy_refresh=1000`): does the KL now reach τ,
#   and does α start to move?
# * Raise `lr_alpha` to 1e-2: how far does α fall in a run whose trust region is slack?
# * Run the same configuration from a shell: `teac-np train --env Hopper-v5 --steps 20000
#   --out runs/hopper_teac` and `teac-np plot runs/hopper_teac --out runs/hopper.png`.
