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
# # 2. The squashed Gaussian policy
#
# TEAC's actor π_θ(·|s) is a diagonal Gaussian pushed through tanh, so that actions lie in
# (−1, 1). This notebook teaches, with `teac_np.core.distributions`:
#
# * **reparameterised sampling** with the noise ξ explicit: u = μ + σξ, ξ ~ N(0, I),
#   a = tanh(u). Eq. 13 differentiates through this map a = f_θ(ξ; s);
# * **the log-density with the change-of-variables correction**
#   log π(a|s) = log N(u; μ, σ²) − Σⱼ log(1 − tanh² uⱼ), and why the correction must be
#   computed as 2(log 2 − u − softplus(−2u)): the naive log(1 − tanh² u) becomes −∞ (and
#   then NaN) at large |u|;
# * **the density before and after tanh**, and where its mass goes as σ grows;
# * **the old policy's log-density at the same action**, log π_θ̂(ã|s), computed from u
#   (Eq. 41 and 45 need it; no atanh);
# * **the exact Gaussian KL and entropy** of the constraints of Eq. 2, against their Monte
#   Carlo estimates: E[log π − log π_θ̂] is the KL, −E[log π] is the entropy that Eq. 48
#   bounds by η.

# %%
import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.core import distributions as dist

N_MC = 50_000 if SMALL else 400_000  # Monte Carlo samples per estimate
setup_printing()
rng = np.random.default_rng(0)


# %% [markdown]
# ## Reparameterised sampling with explicit ξ
#
# Three states, two action dimensions. The actor network would output μ and ℓ = log σ;
# here they are fixed numbers. `dist.sample(mu, log_std, xi)` returns (u, a, log π).

# %%
mu = np.array([[0.2, -0.5], [1.5, 0.0], [-2.0, 3.0]])  # (B, A)
log_std = np.array([[-0.5, 0.1], [0.3, -1.0], [0.0, 0.5]])  # (B, A)
xi = rng.standard_normal(mu.shape)  # (B, A)
u, a, logp = dist.sample(mu, log_std, xi)
print("u = μ + σξ: max |u − (μ + exp(ℓ) ξ)| =", np.max(np.abs(u - (mu + np.exp(log_std) * xi))))
print("a = tanh(u):\n", a)
print("log π(a|s):", logp)

# %% [markdown]
# ## log π term by term
#
# log π = log N(u; μ, σ²) − Σⱼ log(1 − tanh² uⱼ). The correction is the log-Jacobian of
# tanh; it is negative, so the squashed density is *higher* than the Gaussian one.

# %%
log_gauss = dist.gaussian_log_prob(u, mu, log_std)
correction = dist.tanh_log_det(u)
print(f"{'row':>3} {'log N(u)':>10} {'Σ log(1−tanh²u)':>16} {'log π':>10}")
for i in range(len(u)):
    print(f"{i:>3} {log_gauss[i]:>10.4f} {correction[i]:>16.4f} {logp[i]:>10.4f}")
print("max |log N − correction − log π| =", np.max(np.abs(log_gauss - correction - logp)))

# %% [markdown]
# ## The gradient goes through the sample
#
# With ξ fixed, u moves with μ, so log π(f_θ(ξ)) has a *total* derivative
# d log π / dμ = 2 tanh u (the Gaussian part cancels: u − μ = σξ does not depend on μ).
# `sample_backward` chains the partial derivatives; compare with the closed form.

# %%
d_mu, d_log_std = dist.sample_backward(None, np.ones(len(u)), None, mu, log_std, xi, u)
print("d log π / dμ from sample_backward:\n", d_mu)
print("max |d_mu − 2 tanh u| =", np.max(np.abs(d_mu - 2 * np.tanh(u))))
print("max |d_ℓ − (2 tanh(u) σ ξ − 1)| =",
      np.max(np.abs(d_log_std - (2 * np.tanh(u) * np.exp(log_std) * xi - 1))))

# %% [markdown]
# ## The naive correction fails at large |u|
#
# 1 − tanh² u underflows: tanh(u) rounds to exactly 1 from |u| ≈ 10 in float32 and from
# |u| ≈ 19 in float64 (printed below). Then log(1 − tanh² u) = −∞, log π = +∞, and a
# difference such as log π − log π_θ̂ is ∞ − ∞ = NaN. The identity
# log(1 − tanh² u) = 2(log 2 − u − softplus(−2u)) is exact and finite for any u.
# (The warnings numpy would print are silenced on purpose.)

# %%
u_grid = np.linspace(0.0, 25.0, 501)
naive, stable = {}, {}
with np.errstate(divide="ignore", invalid="ignore"):
    for dtype in (np.float32, np.float64):
        ug = u_grid.astype(dtype)
        naive[dtype.__name__] = np.log(1.0 - np.tanh(ug) ** 2)
        stable[dtype.__name__] = dist.tanh_log_det(ug[:, None])
for name in naive:
    first_inf = u_grid[np.argmax(np.isinf(naive[name]))]
    print(f"{name}: naive log(1 − tanh² u) is −inf from u = {first_inf:.2f}; "
          f"softplus form at u = 25: {stable[name][-1]:.4f} (exact 2(log 2 − 25) ≈ "
          f"{2 * (np.log(2) - 25):.4f})")

# %%
with np.errstate(divide="ignore", invalid="ignore"):
    u_big = np.array([[12.0]], dtype=np.float32)
    mu0, ls0 = np.zeros_like(u_big), np.zeros_like(u_big)
    naive_logp = dist.gaussian_log_prob(u_big, mu0, ls0) - np.log(1 - np.tanh(u_big) ** 2)[..., 0]
    naive_diff = naive_logp - naive_logp
    stable_logp = dist.log_prob_from_u(u_big, mu0, ls0)
print("float32, u = 12: naive log π =", naive_logp, "| naive log π − log π =", naive_diff)
print("float32, u = 12: stable log π =", stable_logp)

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
for name, style in (("float32", "-"), ("float64", "--")):
    finite = np.isfinite(naive[name])
    axes[0].plot(u_grid[finite], naive[name][finite], style, label=f"naive, {name}")
    rel = np.abs(naive[name][1:] - stable["float64"][1:]) / np.abs(stable["float64"][1:])
    axes[1].semilogy(u_grid[1:], np.where(np.isfinite(rel), rel, 1.0), style,
                     label=f"naive, {name}")
axes[0].plot(u_grid, stable["float64"], "k:", lw=2, label="softplus form")
axes[0].set_xlabel("u")
axes[0].set_ylabel("log(1 − tanh² u)")
axes[0].set_title("naive curve stops where it becomes −inf")
axes[0].legend()
axes[1].set_xlabel("u")
axes[1].set_ylabel("relative error vs softplus form (1 = −inf)")
axes[1].set_title("cancellation in 1 − tanh² u, then underflow")
axes[1].legend()
savefig(fig, "02_tanh_correction.png")

# %% [markdown]
# ## The density before and after tanh
#
# For a = tanh(u), p_a(a) = N(u; μ, σ²) / (1 − a²) with u = atanh(a) (a grid of a is the
# one place where atanh is harmless). A wide Gaussian piles its mass against ±1: the
# squashed density of σ = 2 is bimodal, with peaks so close to ±1 that the grid of a is
# taken as tanh of an even grid of u. Each density integrates to 1; the histograms are
# samples a = tanh(μ + σξ).

# %%
a_grid = np.tanh(np.linspace(-12.0, 12.0, 6001))  # dense near ±1
u_line = np.linspace(-6, 6, 1201)
cases = [(0.5, 0.3), (0.5, 1.0), (0.5, 2.0)]  # (μ, σ)
for m, sd in cases:
    ls = np.log(sd)
    p_a = np.exp(dist.log_prob_from_u(np.arctanh(a_grid)[:, None], np.full((1, 1), m),
                                      np.full((1, 1), ls)))
    print(f"μ = {m}, σ = {sd}: ∫ p_a(a) da = {np.trapezoid(p_a, a_grid):.5f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
for m, sd in cases:
    mu_c, ls_c = np.full((1, 1), m), np.full((1, 1), np.log(sd))
    p_u = np.exp(dist.gaussian_log_prob(u_line[:, None], mu_c, ls_c))
    line, = axes[0].plot(u_line, p_u, label=f"σ = {sd}")
    p_a = np.exp(dist.log_prob_from_u(np.arctanh(a_grid)[:, None], mu_c, ls_c))
    axes[1].plot(a_grid, p_a, color=line.get_color(), label=f"σ = {sd}")
    _, samples, _ = dist.sample(mu_c, ls_c, rng.standard_normal((N_MC // 4, 1)))
    axes[1].hist(samples[:, 0], bins=80, density=True, alpha=0.25, color=line.get_color())
axes[0].set_title("before tanh: N(u; 0.5, σ²)")
axes[0].set_xlabel("u")
axes[1].set_title("after tanh: p(a) = N(atanh a) / (1 − a²)")
axes[1].set_xlabel("a")
axes[1].set_ylim(0, 3.5)
for ax in axes:
    ax.legend()
savefig(fig, "02_densities.png")

# %% [markdown]
# ## The old policy's density at the *same* action
#
# Eq. 45 needs log π_θ̂(ã|s) at the action ã drawn from π_θ. `log_prob_from_u(u, μ̂, ℓ̂)`
# evaluates it from the pre-tanh u, so the tanh correction is the *same number* in both
# log-densities and cancels in log π_θ − log π_θ̂.

# %%
mu_old = mu + np.array([[0.1, -0.05], [0.0, 0.2], [-0.1, 0.0]])
log_std_old = log_std + np.array([[0.05, 0.0], [-0.1, 0.0], [0.0, 0.1]])
logp_old = dist.log_prob_from_u(u, mu_old, log_std_old)
gauss_ratio = dist.gaussian_log_prob(u, mu, log_std) - dist.gaussian_log_prob(u, mu_old,
                                                                              log_std_old)
print("log π_θ(ã|s)  :", logp)
print("log π_θ̂(ã|s)  :", logp_old)
print("max |(log π_θ − log π_θ̂) − Gaussian log-ratio| =",
      np.max(np.abs((logp - logp_old) - gauss_ratio)))

# %% [markdown]
# Going through the action instead, u = atanh(a), loses u once tanh(u) rounds to ±1:
# the float32 action of u = 10.5 is exactly 1 and atanh(1) = ∞.

# %%
with np.errstate(divide="ignore"):
    for u_val in (0.5, 3.0, 6.0, 10.5):
        for dtype in (np.float32, np.float64):
            a_val = np.tanh(dtype(u_val))
            u_back = np.arctanh(a_val)
            print(f"u = {u_val:4}  {dtype.__name__}: tanh(u) = {a_val:.10f}, "
                  f"atanh(tanh(u)) − u = {float(u_back) - u_val:+.2e}")

# %% [markdown]
# ## KL(π_θ ‖ π_θ̂): exact against Monte Carlo
#
# For diagonal Gaussians KL = Σⱼ [ℓ̂ − ℓ + (σ² + (μ − μ̂)²)/(2σ̂²) − ½], and because tanh is
# a bijection the same number is the KL of the two squashed policies. The sample estimate
# mean(log π_θ(ã) − log π_θ̂(ã)), ã ~ π_θ, is the one the α update of Eq. 47 uses.

# %%
row = 0  # one state, two action dimensions
m_p, l_p, m_q, l_q = mu[row], log_std[row], mu_old[row], log_std_old[row]
exact_kl = float(dist.gaussian_kl(m_p, l_p, m_q, l_q))
xi_mc = rng.standard_normal((N_MC, 2))
for squash in (True, False):
    u_mc, _, lp_mc = dist.sample(m_p, l_p, xi_mc, squash)
    ratio = lp_mc - dist.log_prob_from_u(u_mc, m_q, l_q, squash)
    print(f"squash={squash!s:5}: Monte Carlo KL = {ratio.mean():.5f} ± "
          f"{ratio.std() / np.sqrt(N_MC):.5f} (1 s.e.); exact = {exact_kl:.5f}")
print("KL(π ‖ π) =", float(dist.gaussian_kl(m_p, l_p, m_p, l_p)))

# %% [markdown]
# ## Entropy: the Gaussian's, and the squashed policy's
#
# H(N(μ, σ²)) = Σⱼ [ℓⱼ + ½ log(2πe)]. The squashed policy's entropy is lower:
# H(π) = H(N) + E[Σⱼ log(1 − tanh² uⱼ)], which depends on μ, and which peaks and then
# *falls* as σ grows and the mass piles up against ±1.
# The agent's entropy diagnostic and the β update of Eq. 48 use −mean log π of squashed
# samples, i.e. the squashed entropy; the bound η = −dim(A) applies to it.

# %%
log_stds = np.linspace(-3.0, 1.5, 19)
xi_1d = rng.standard_normal((N_MC // 4, 1))
entropy_rows = {}
for m in (0.0, 1.5):
    rows = []
    for ls in log_stds:
        mu_c, ls_c = np.full((1, 1), m), np.full((1, 1), ls)
        _, _, lp_sq = dist.sample(mu_c, ls_c, xi_1d)
        _, _, lp_g = dist.sample(mu_c, ls_c, xi_1d, squash=False)
        rows.append((float(dist.gaussian_entropy(ls_c)[0]), -lp_g.mean(), -lp_sq.mean()))
    entropy_rows[m] = np.array(rows)
print("μ = 0, ℓ = 0: Gaussian entropy exact {:.4f}, Monte Carlo {:.4f}, squashed {:.4f}".format(
    *entropy_rows[0.0][np.argmin(np.abs(log_stds))]))

# %%
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(log_stds, entropy_rows[0.0][:, 0], "k-", label="Gaussian, exact (any μ)")
ax.plot(log_stds, entropy_rows[0.0][:, 1], "k.", label="Gaussian, −mean log N (μ = 0)")
for m, marker in ((0.0, "o-"), (1.5, "s-")):
    ax.plot(log_stds, entropy_rows[m][:, 2], marker, ms=3, label=f"squashed, −mean log π (μ = {m})")
ax.axhline(-1.0, color="gray", ls="--", lw=1, label="η = −dim(A) for one dimension")
ax.set_xlabel("log σ")
ax.set_ylabel("entropy (nats)")
ax.set_title("entropy of one action dimension")
ax.legend(fontsize=8)
savefig(fig, "02_entropy.png")

# %% [markdown]
# ## What to try next
#
# * Estimate the KL with log π_θ̂ taken at an *independent* sample of π_θ̂ (as the
#   published code does): what does mean(log π_θ(ã) − log π_θ̂(â)) converge to? (Notebook
#   7 answers it.)
# * Push μ to ±4 with σ = 0.1: what happens to the squashed entropy, and to the β update
#   of Eq. 48 when η = −1?
# * Repeat the KL check in float32: how many samples before the estimator's noise hides a
#   KL of τ = 0.005?
# * Check `sample_backward`'s d log π / dℓ against a centred difference with
#   `teac_np.checks.gradcheck.check_grad` (notebook 1).
