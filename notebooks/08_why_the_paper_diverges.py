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
# # 8. Why the paper's update diverges on Hopper
#
# TEAC exactly as the paper writes it (`--variant paper`: Eq. 41 with one sample of the
# log-ratio, Eq. 49's plain gradient step on the duals) stopped on an overflow in seed 0
# of Hopper-v5 at step 46,000. Runs are deterministic, so a replay is the run: the replay
# below (`scripts/trace_target_terms.py`, committed as
# `results/divergence_candidates/trace_paper_seed0_*.csv`) recorded every term of the critic
# target of Eq. 41 for every update. This notebook reads that trace; it trains nothing.
#
# What it shows, step by step:
# 1. the cascade of three updates in which the KL, the target and the critic loss explode;
# 2. that the exact KL at each s' is as large as the sampled log-ratio there, so the
#    sampling noise of Eq. 41 is not what starts it;
# 3. why the KL of two Gaussians explodes when the old policy's σ is small;
# 4. how Eq. 49's plain step turns one such batch into a jump of α, and why Adam does not;
# 5. that `teac-dual-adam` (Adam on the duals, log-std ≥ −20) meets the same collapse, that
#    Adam's bounded step comes from α standing still for tens of thousands of updates after
#    it, and that a floor on the log-std (`teac-floor`, whose update the `teac` preset
#    runs) stops the collapse at its source.
#
# `derivations/divergence.md` has the same story with all the numbers.

# %%
import csv

import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import repo_root, savefig, setup_printing
from teac_np.core import distributions as dist
from teac_np.core.optim import Adam

setup_printing()
ROOT = repo_root()
CANDIDATES = ROOT / "results" / "divergence_candidates"  # the divergence study's candidates
FLOOR_REPLAYS = ROOT / "results" / "log_std_floor_replays"  # the replays behind the floor


def read_trace(name, folder=CANDIDATES):
    with open(folder / name, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


spike = read_trace("trace_paper_seed0_spike.csv")
blocks = read_trace("trace_paper_seed0_blocks.csv")
print(f"{len(spike['update'])} updates around the spike; {len(blocks['update'])} blocks of 50")

# %% [markdown]
# ## 1. The cascade
#
# Each row is one update at environment step 25,400. `logratio_max` is the largest
# per-sample log π_θ(a'|s') − log π_θ̂(a'|s') in the batch, `kl_s2_max` the largest exact
# KL(π_θ(·|s') ‖ π_θ̂(·|s')), `logstd_min` the smallest log σ of the actor on the batch,
# `y_min` the smallest target.

# %%
cols = ["alpha", "logratio_max", "kl_s2_max", "logstd_min", "y_min", "critic_loss",
        "critic_grad_norm"]
window = (spike["update"] >= 24432) & (spike["update"] <= 24441)
print("update  " + "  ".join(f"{c:>15}" for c in cols))
for i in np.flatnonzero(window):
    print(f"{int(spike['update'][i]):6d}  " + "  ".join(f"{spike[c][i]:15.4g}" for c in cols))

# %% [markdown]
# Read it top to bottom. At update 24,435 the smallest log-std in the batch falls to −6.3
# (σ ≈ 0.002) and the largest KL at one next state is 365; one update later it is 6.4e4,
# then 2.2e7. The target carries α times that log-ratio at a', so y at one sample reaches
# −6.9e4 and then −2.7e7, and the critic loss jumps from 3e3 to 1e8 and 1e13. All of this
# happens at α ≈ 1.1, *before* α moves. Only then does Eq. 49 act: α goes from 1.21 to
# 31.7 in one step.

# %%
fig, ax = plt.subplots(figsize=(7, 3.8))
u = spike["update"]
for c, label in [("kl_s2_max", "max exact KL at s'"), ("logratio_max", "max log-ratio at a'"),
                 ("critic_loss", "critic loss"), ("alpha", "α")]:
    ax.semilogy(u, np.maximum(spike[c], 1e-6), label=label)
ax.set_xlabel("update")
ax.set_title("TEAC as written, Hopper-v5 seed 0: the first spike")
ax.legend(fontsize=8)
savefig(fig, "08_cascade.png")

# %% [markdown]
# ## 2. Sample against exact
#
# The hypothesis to test was that the *one-sample* log-ratio in Eq. 41 is heavy-tailed:
# one a' far in π_θ̂'s tail drives y down although the KL itself is small. The trace
# refutes it as the cause of the spike. The last line below prints sampled / exact for the
# updates of the window above whose largest exact KL exceeds 10: at the three updates of the
# cascade (24,435-24,437) the largest sampled log-ratio equals the largest exact KL in the
# same batch to three digits, and at 24,438 to 1%; only the aftershocks at 24,440 and
# 24,441, with KLs of hundreds and tens, differ by 10-50%. The policy itself moved that far
# at one state. In calm updates the sample does carry noise (its largest value is about 3
# times the largest exact KL in the median block, about 10 and 20 times at the 90th and
# 99th percentiles), but there the largest exact KL is itself typically below one nat.

# %%
calm = blocks["update"] < 24400
ratio = blocks["logratio_max"][calm] / np.maximum(blocks["kl_s2_max"][calm], 1e-12)
print("calm blocks: largest sampled log-ratio / largest exact KL, quantiles 50/90/99:",
      np.round(np.percentile(ratio, [50, 90, 99]), 1))
print("calm blocks: largest exact KL at s', quantiles 50/90/99/100:",
      np.round(np.percentile(blocks["kl_s2_max"][calm], [50, 90, 99, 100]), 3))
at_spike = window & (spike["kl_s2_max"] > 10)
print("spike updates: sampled / exact:",
      np.round(spike["logratio_max"][at_spike] / spike["kl_s2_max"][at_spike], 3))

# %% [markdown]
# ## 3. Why a small σ̂ makes the KL explode
#
# KL(π_θ ‖ π_θ̂) = Σ [ℓ̂ − ℓ + (σ² + (μ − μ̂)²) / (2σ̂²) − ½] (`gaussian_kl.md`). A mean shift
# δ costs δ²/(2σ̂²): with σ̂ = e^−8 ≈ 3.4e-4 a shift of 0.01 already costs 450 nats, and one
# Adam step of the actor moves the pre-tanh mean at one state by more than that.

# %%
delta = 0.01
for log_sigma in (-1, -2, -4, -6, -8, -10):
    kl = dist.gaussian_kl(np.array([[delta]]), np.array([[log_sigma]]), np.array([[0.0]]),
                          np.array([[log_sigma]]))[0]
    print(f"log σ̂ = {log_sigma:4d}: KL of a mean shift of {delta} = {kl:12.4g}")

# %% [markdown]
# ## 4. The dual step
#
# Eq. 49 moves α by ω_α (KL̂ − τ). With ω_α = 1e-4 and a batch whose KL estimate is 3e5,
# that is a jump of 30 in one update, which is what the trace shows (1.21 → 31.7). α then
# stays large (it comes down by at most ω_α τ = 5e-7 per update), and every later spike
# is multiplied by it in the target and in the actor loss: at α ≈ 52 the second spike ends
# in an overflow. Adam divides the gradient by a running root-mean-square, so one outlier
# moves α by about its learning rate, not by lr × KL.

# %%
grads = np.full(400, 0.004)  # ∂L/∂α = τ − KL̂ (Eq. 16) of calm batches, KL̂ a little below τ,
grads[200] = -3.05e5  # and of the spike's batch (KL̂ = 3.05e5): descent raises α
sgd, alpha_sgd = [], 1.0
adam, alpha_adam = Adam(np.array([1.0]), 1e-4), []
for g in grads:
    alpha_sgd = max(0.0, alpha_sgd - 1e-4 * g)
    sgd.append(alpha_sgd)
    adam.step(np.array([g]))
    adam.params[0] = max(0.0, adam.params[0])
    alpha_adam.append(float(adam.params[0]))
print(f"after the outlier: plain step α = {sgd[201]:.3f}, Adam α = {alpha_adam[201]:.5f}")
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(sgd, label="Eq. 49 (plain step)")
ax.plot(alpha_adam, label="Adam on the projected dual")
ax.set_yscale("log")
ax.set_xlabel("update")
ax.set_ylabel("α")
ax.legend()
savefig(fig, "08_dual_step.png")

# %% [markdown]
# ## 5. `teac-dual-adam` meets the same spike: Adam goes deaf
#
# `teac-dual-adam` (the paper's equations with Adam on the duals, log-std ≥ −20) finishes
# every run. But in Figure 1 its seed 0 on Hopper reached a batch exact KL of 1.7e10 near
# step 70,000. `results/log_std_floor_replays/` holds a replay of that run, of `sac-eq48`
# seed 0 and of `teac-floor`, the same TEAC with the log-std floored at −5 (blocks of 50
# updates: the largest critic loss, the smallest log-std, the mean α of each block). The
# cell below reads them and shows the same collapse (log-std near the −20 clamp, a critic
# loss far above SAC's worst), α standing still after it, and, under the floor, a log-std
# held at −5 and α moving. The floor does not make the critic as calm as SAC's: its largest
# critic loss of one update is still far above SAC's worst, but some nineteen orders of
# magnitude below `teac-dual-adam`'s.

# %%
teac = read_trace("trace_dualadam_seed0_blocks.csv", FLOOR_REPLAYS)  # teac-dual-adam
sac = read_trace("trace_sac_seed0_blocks.csv", FLOOR_REPLAYS)  # sac-eq48
floor = read_trace("trace_teac_floor5_seed0_blocks.csv", FLOOR_REPLAYS)  # teac-floor
for name, t in (("teac-dual-adam, log-std ≥ −20", teac), ("sac-eq48", sac),
                ("teac-floor, log-std ≥ −5", floor)):
    print(f"{name}: largest critic loss of one update {t['critic_loss'].max():.3g}, "
          f"smallest log-std {t['logstd_min'].min():.2f}, largest exact KL at s' "
          f"{t['kl_s2_max'].max():.3g}")
block_moves = np.abs(np.diff(teac["alpha"]))
for lo, hi in ((60_000, 69_000), (70_500, 71_050)):
    keep = (teac["update"][1:] > lo) & (teac["update"][1:] <= hi)
    print(f"updates {lo:,}-{hi:,}: α moves {block_moves[keep].mean():.2g} per block of 50 "
          "(the CSV keeps 6 digits: below 1e-5 prints as 0)")
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
ax1.semilogy(teac["step"], teac["critic_loss"], label="teac-dual-adam (log-std ≥ −20)", lw=0.8)
ax1.semilogy(sac["step"], sac["critic_loss"], label="sac-eq48", lw=0.8)
ax1.semilogy(floor["step"], floor["critic_loss"], label="teac-floor (log-std ≥ −5)", lw=0.8)
ax1.set_xlabel("environment step")
ax1.set_title("largest critic loss per block of 50 updates")
ax1.legend()
ax2.plot(teac["step"], teac["alpha"], label="teac-dual-adam (log-std ≥ −20)")
ax2.plot(floor["step"], floor["alpha"], label="teac-floor (log-std ≥ −5)")
ax2.set_xlabel("environment step")
ax2.set_title("α (mean per block)")
ax2.legend()
fig.tight_layout()
savefig(fig, "08_dual_adam_spike.png")

# %% [markdown]
# Why α stops: Adam divides the step by √v, a running mean of the squared gradient with
# β2 = 0.999. One gradient of about 1.7e10 (the spike's τ − KL̂) leaves v ≈ 2.9e17, so
# the ordinary gradients that follow (|g| ≈ 0.01) move α by about lr·|g|/√v ≈ 2e-15, and
# v takes ln(1e-3 × 1.7e10² / 0.01²)/1e-3 ≈ 49,000 updates to forget the spike. Adam
# bounds the jump by ignoring the dual's gradient for tens of thousands of updates. The
# same in miniature:

# %%
grads = 0.01 * np.random.default_rng(0).standard_normal(60_000) + 0.002
grads[5_000] = -1.7e10
adam = Adam(np.array([1.0]), 1e-4)
moves = []
for g in grads:
    before = float(adam.params[0])
    adam.step(np.array([g]))
    adam.params[0] = max(0.0, adam.params[0])
    moves.append(abs(float(adam.params[0]) - before))
moves = np.array(moves)
for lo, hi in ((0, 5_000), (5_500, 6_000), (30_000, 31_000), (54_000, 55_000)):
    print(f"updates {lo:>6,}-{hi:,}: mean |Δα| per update {moves[lo:hi].mean():.2g}")

# %% [markdown]
# ## What to try next
#
# * Run the trace yourself: `python scripts/trace_target_terms.py trace.npz 0 26000
#   --variant paper` replays the paper's seed 0 to just past the spike (a few minutes) and
#   records the same columns.
# * Trace `--variant paper --target-kl exact` (the candidate `exact-kl`): the
#   closed-form KL in the target removes the calm-time noise of part 2, but not the spike,
#   which is in the exact KL itself.
# * Compare the divergence study's candidates: `teac-np summarize
#   results/divergence_candidates/sweep --by label`.
# * Replay `teac-dual-adam` to its spike: `python scripts/trace_target_terms.py teac.npz 0
#   72000 --log-std-min -20 --beta-param direct --update-after 1000 --update-every 50
#   --no-critic-loss-half --tanh-eps 0` (about ten minutes), and look for the states whose
#   log-std collapses; without `--log-std-min -20` the replay is `teac-floor`, which floors
#   it at −5.
# * Compare the floor with `teac-dual-adam` over 5 seeds: `teac-np summarize
#   results/figure1_hopper/variant=teac results/probe_log_std_floor --by log_std_min
#   --versus log_std_min=-20.0`.
