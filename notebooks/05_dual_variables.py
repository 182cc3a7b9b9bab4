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
# # 5. The dual variables α and β
#
# α prices the trust region KL(π ‖ π_old) ≤ τ and β prices the entropy bound H(π) ≥ η
# (Eq. 2-3). This notebook teaches, on a toy problem where the inner maximisation is exact:
#
# * the **dual function** g(α, β) of **Eq. 14-15** and its gradients **Eq. 16-17**,
#   ∂g/∂α = τ − KL and ∂g/∂β = H − η, in the sample form of the dual losses **Eq. 47-48**
#   (`losses.alpha_loss`, `losses.beta_loss`);
# * the projected step of **Eq. 49** (`losses.dual_step`): a multiplier grows while its
#   constraint is violated and shrinks while it is slack; at convergence each constraint is
#   either **active** (multiplier > 0, constraint tight) or **inactive** (multiplier = 0):
#   complementary slackness;
# * why the parameterisation matters: stepping α directly lets it reach 0; stepping log α
#   (the published code) never does; and how slowly α moves at Table 1's lr_α = 1e-4;
# * the entropy-bound rules compared: constant η = −dim(A), MORE's **Eq. 38** and GAC's
#   **Eq. 39**, with the base entropy E_0 of N(0, 0.01 I) (`losses.eta_more`,
#   `losses.eta_gac`, `losses.base_entropy`).
#
# The toy: one state, a 1-D unsquashed Gaussian policy, the fixed critic
# Q(a) = −(a − 1.5)², the old policy N(0, 0.5²). For given (α, β) the maximiser of the
# Lagrangian is Eq. 10, a Gaussian in closed form (notebook 4), so every dual step below
# sees the exact best response of the actor; only the dual gradients are sampled.

# %%
import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import SMALL, savefig, setup_printing
from teac_np.core import distributions as dist
from teac_np.core import losses

N_ROUNDS = 300 if SMALL else 800  # dual steps per run
N_SAMPLES = 1000  # actions per dual step (the minibatch of Eq. 47-48)
setup_printing()
rng = np.random.default_rng(0)


# %% [markdown]
# ## The toy and its exact best response (Eq. 10)

# %%
c, a_star = 1.0, 1.5
MU_OLD, LS_OLD = 0.0, np.log(0.5)


def best_response(alpha, beta, mu_old=MU_OLD, ls_old=LS_OLD):
    """Eq. 10 for Q = −c(a − a*)² and π_old = N(μ_old, σ_old²): returns (μ, log σ)."""
    w = alpha * np.exp(-2.0 * ls_old)  # α / σ_old²
    return (w * mu_old + 2 * c * a_star) / (w + 2 * c), 0.5 * np.log((alpha + beta) / (w + 2 * c))


def exact_kl_entropy(mu, ls, mu_old=MU_OLD, ls_old=LS_OLD):
    """KL(π ‖ π_old) and H(π) of 1-D Gaussians, exactly."""
    kl = dist.gaussian_kl(np.array([mu]), np.array([ls]), np.array([mu_old]), np.array([ls_old]))
    return float(kl), float(dist.gaussian_entropy(np.array([ls])))


def sample_batch(mu, ls, mu_old=MU_OLD, ls_old=LS_OLD, n=N_SAMPLES):
    """n actions a ~ π with log π(a), log π_old(a) at the same actions and Q(a) (Eq. 47)."""
    xi = rng.standard_normal((n, 1))
    u, a, logp = dist.sample(np.full((n, 1), mu), np.full((n, 1), ls), xi, squash=False)
    logp_old = dist.log_prob_from_u(u, np.full((n, 1), mu_old), np.full((n, 1), ls_old), False)
    return logp, logp_old, -c * (a[:, 0] - a_star) ** 2


mu1, ls1 = best_response(1.0, 1.0)
kl1, h1 = exact_kl_entropy(mu1, ls1)
lp, lp_old, q1 = sample_batch(mu1, ls1)
print(f"α = β = 1: π = N({mu1:.4f}, {np.exp(ls1):.4f}²); KL = {kl1:.4f} (sampled "
      f"{np.mean(lp - lp_old):.4f}), H = {h1:.4f} (sampled {-np.mean(lp):.4f})")

# %% [markdown]
# ## One dual step, by the numbers
#
# `alpha_loss` returns L(α) = −α(mean(log π − log π_old) − τ) and its derivative
# τ − KL̂ (Eq. 16); `beta_loss` returns L(β) = −β(mean log π + η) and −η − mean log π
# = Ĥ − η (Eq. 17). Eq. 49 steps against the derivative and projects onto α, β ≥ 0.
# `dual_function` is the sample form of Eq. 15, whose gradients are the same two numbers.

# %%
tau, eta, lr_alpha, lr_beta = 0.05, -1.0, 2.0, 0.5
_, grad_a = losses.alpha_loss(1.0, lp, lp_old, tau)
_, grad_b = losses.beta_loss(1.0, lp, eta)
print(f"∂L/∂α = τ − KL̂ = {grad_a:+.4f}: the KL is above τ, so α grows to "
      f"{losses.dual_step(1.0, grad_a, lr_alpha):.4f}")
print(f"∂L/∂β = Ĥ − η  = {grad_b:+.4f}: the entropy is above η, so β shrinks to "
      f"{losses.dual_step(1.0, grad_b, lr_beta):.4f}")
g_value, g_grads = losses.dual_function(1.0, 1.0, tau, eta, q1, lp, lp_old)
print(f"Eq. 15: g(1, 1) = {g_value:.4f}; (∂g/∂α, ∂g/∂β) = ({g_grads[0]:+.4f}, {g_grads[1]:+.4f})")


# %% [markdown]
# ## Dual descent to the constraints
#
# Repeat: best response for (α, β), sample a batch, one dual step each. Two settings:
#
# * **trust region active**: τ = 0.05 is tighter than the KL the critic would like, η = −1
#   is loose. Expect α > 0 with KL → τ, and β → 0 with H > η.
# * **entropy active**: τ = 10 is loose, η = 0.5 is more entropy than the critic wants.
#   Expect α → 0 with KL < τ, and β > 0 with H → η: SAC's regime.

# %%
def dual_run(tau, eta, lr_alpha, lr_beta, param="direct", n_rounds=N_ROUNDS):
    """Dual steps (Eq. 47-49) against the exact best response; returns a dict of arrays."""
    alpha, beta = 1.0, 1.0
    rows = []
    for _ in range(n_rounds):
        mu, ls = best_response(alpha, beta)
        kl, entropy = exact_kl_entropy(mu, ls)
        logp, logp_old, q = sample_batch(mu, ls)
        _, grad_a = losses.alpha_loss(alpha, logp, logp_old, tau)
        _, grad_b = losses.beta_loss(beta, logp, eta)
        g_value, _ = losses.dual_function(alpha, beta, tau, eta, q, logp, logp_old)
        rows.append((alpha, beta, kl, entropy, g_value))
        alpha = losses.dual_step(alpha, grad_a, lr_alpha, param)
        beta = losses.dual_step(beta, grad_b, lr_beta, param)
    return dict(zip(("alpha", "beta", "kl", "entropy", "g"), np.array(rows).T, strict=True))


settings = {"trust region active": (0.05, -1.0, 2.0, 0.5),
            "entropy active": (10.0, 0.5, 0.05, 0.5)}
runs = {name: dual_run(*args) for name, args in settings.items()}
for name, run in runs.items():
    tau_s, eta_s = settings[name][:2]
    tail = slice(-50, None)
    a_end, b_end = run["alpha"][tail].mean(), run["beta"][tail].mean()
    kl_end, h_end = run["kl"][tail].mean(), run["entropy"][tail].mean()
    print(f"{name}: α → {a_end:.4f}, KL → {kl_end:.4f} (τ = {tau_s}); "
          f"β → {b_end:.4f}, H → {h_end:.4f} (η = {eta_s})")
    print(f"   complementary slackness: α(τ − KL) = {a_end * (tau_s - kl_end):+.4f}, "
          f"β(H − η) = {b_end * (h_end - eta_s):+.4f}")


# %%
def plot_dual_run(run, tau, eta, title, name):
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.4))
    axes[0].plot(run["alpha"], label="α")
    axes[0].plot(run["beta"], label="β")
    axes[0].set_title("dual variables (Eq. 49)")
    axes[0].legend()
    axes[1].semilogy(run["kl"], label="KL(π ‖ π_old)")
    axes[1].axhline(tau, color="k", ls="--", lw=1, label="τ")
    axes[1].set_title("trust region")
    axes[1].legend()
    axes[2].plot(run["entropy"], label="H(π)")
    axes[2].axhline(eta, color="k", ls="--", lw=1, label="η")
    axes[2].set_title("entropy bound")
    axes[2].legend()
    axes[3].plot(run["g"])
    axes[3].set_title("sample dual function g (Eq. 15)")
    for ax in axes:
        ax.set_xlabel("dual step")
    fig.suptitle(title)
    savefig(fig, name)


plot_dual_run(runs["trust region active"], 0.05, -1.0, "τ = 0.05, η = −1: the KL bound binds",
              "05_duals_trust_region_active.png")

# %%
plot_dual_run(runs["entropy active"], 10.0, 0.5, "τ = 10, η = 0.5: the entropy bound binds",
              "05_duals_entropy_active.png")

# %% [markdown]
# ## Direct against log parameterisation
#
# In the entropy-active setting α's constraint is slack, so its multiplier should be 0.
# The projected step of Eq. 49 puts it there exactly, after finitely many steps. The
# published code steps log α with the same gradient (`param="log"`): α shrinks
# geometrically and never reaches 0, so a trace of the trust-region term always remains.

# %%
run_log = dual_run(*settings["entropy active"], param="log")
run_direct = runs["entropy active"]
first_zero = int(np.argmax(run_direct["alpha"] == 0.0))
print(f"direct: α = 0 exactly from step {first_zero}; log: α at the last step = "
      f"{run_log['alpha'][-1]:.2e} (> 0)")
print(f"β agrees: direct {run_direct['beta'][-50:].mean():.4f}, log "
      f"{run_log['beta'][-50:].mean():.4f}")

# %%
fig, ax = plt.subplots(figsize=(6, 4))
ax.semilogy(np.maximum(run_direct["alpha"], 1e-300), label="direct (projected onto α ≥ 0)")
ax.semilogy(run_log["alpha"], label="log α (published code)")
ax.set_xlabel("dual step")
ax.set_ylabel("α (log scale; direct reaches 0 and leaves the plot)")
ax.set_ylim(1e-30, 10)
ax.set_title("a slack constraint: where its multiplier goes")
ax.legend()
savefig(fig, "05_direct_vs_log.png")

# %% [markdown]
# ## How fast does α move at Table 1's learning rate?
#
# In a TEAC run θ̂ is one gradient step behind θ, so the KL is tiny (notebook 6 measures
# it). With lr_α = 1e-4 and τ = 0.005, a slack trust region moves α by about
# 1e-4 · (τ − KL) per update. Counting steps with `dual_step` itself:

# %%
kl_typical = 1e-4
grad_slack = 0.005 - kl_typical
alpha_direct, alpha_log = 1.0, 1.0
for _ in range(100_000):
    alpha_direct = losses.dual_step(alpha_direct, grad_slack, 1e-4, "direct")
    alpha_log = losses.dual_step(alpha_log, grad_slack, 1e-4, "log")
print(f"after 100,000 updates: α = {alpha_direct:.4f} (direct), {alpha_log:.4f} (log)")
print(f"direct α reaches 0 after {1.0 / (1e-4 * grad_slack):,.0f} updates; log α halves every "
      f"{np.log(2) / (1e-4 * grad_slack):,.0f}")

# %% [markdown]
# ## The entropy-bound rules (Eq. 38, 39)
#
# E_0 is the entropy of the base policy N(0, 0.01 I) in dim(A) dimensions. MORE sets
# η = γ(E_old − E_0) + E_0: the entropy may lose at most a fraction 1 − γ of its excess over
# E_0 per step. GAC sets η = max(γ(E − E_0) + E_0, E_0) from the current entropy E.

# %%
for dim in (1, 3, 6):
    print(f"dim(A) = {dim}: E_0 = {losses.base_entropy(dim):+.4f}, the constant rule's "
          f"η = −dim(A) = {-dim}")
e0 = losses.base_entropy(1)
print(f"one step of each rule from E = E_old = 1.0 (γ = 0.99): MORE η = "
      f"{losses.eta_more(0.99, 1.0, e0):.4f}, GAC η = {losses.eta_gac(0.99, 1.0, e0):.4f}")
print(f"... and from E = −2 (below E_0): GAC η = {losses.eta_gac(0.99, -2.0, e0):.4f} = E_0")


# %% [markdown]
# ## The rules in a loop
#
# Now the old policy follows: each round π_old ← π (Algorithm 1, line 13), α stays fixed at
# 1 to isolate the entropy constraint, β takes dual steps with η from each rule, and the
# policy is the best response of Eq. 10 to the new π_old. Starting from N(0, 1), the
# constant rule lets the entropy fall to −1 as fast as the proximal α-term allows; MORE and
# GAC hold it up and let it come down gradually towards E_0. GAC's bound uses the current
# entropy, already below E_old while the entropy falls, so on the way down it lets it fall
# faster than MORE's. Near E_0 the sampled β gradient makes both wander; GAC's bound,
# γ(E − E_0) + E_0, sits just under whatever the entropy is, so it pushes back only when the
# entropy is below E_0 and lets it drift above: its entropy at the end can lie well above
# E_0, and above MORE's, although it fell faster on the way down.

# %%
def eta_rule_run(rule, gamma=0.99, alpha=1.0, lr_beta=0.2, n_rounds=N_ROUNDS + 100):
    beta, mu, ls = 1.0, 0.0, 0.0
    mu_old, ls_old = mu, ls
    rows = []
    for _ in range(n_rounds):
        entropy = exact_kl_entropy(mu, ls)[1]
        entropy_old = exact_kl_entropy(mu_old, ls_old)[1]
        eta_k = {"constant": -1.0, "more": losses.eta_more(gamma, entropy_old, e0),
                 "gac": losses.eta_gac(gamma, entropy, e0)}[rule]
        logp, _, _ = sample_batch(mu, ls, mu_old, ls_old)
        _, grad_b = losses.beta_loss(beta, logp, eta_k)
        beta = losses.dual_step(beta, grad_b, lr_beta)
        rows.append((beta, entropy, eta_k))
        mu_old, ls_old = mu, ls
        mu, ls = best_response(alpha, beta, mu_old, ls_old)
    return np.array(rows)


rule_runs = {rule: eta_rule_run(rule) for rule in ("constant", "more", "gac")}
for rule, rows in rule_runs.items():
    print(f"{rule:8s}: entropy after 50 rounds {rows[50, 1]:+.3f}, at the end "
          f"{rows[-1, 1]:+.3f}; β at the end {rows[-1, 0]:.4f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
for rule, rows in rule_runs.items():
    line, = axes[0].plot(rows[:, 1], label=f"H(π), {rule}")
    axes[0].plot(rows[:, 2], ls=":", color=line.get_color(), lw=1)
    axes[1].plot(rows[:, 0], color=line.get_color(), label=rule)
axes[0].axhline(e0, color="gray", ls="--", lw=1, label="E_0 (base policy)")
axes[0].set_title("entropy (solid) and its bound η (dotted)")
axes[0].legend(fontsize=8)
axes[1].set_title("β under each rule")
axes[1].legend()
for ax in axes:
    ax.set_xlabel("round (π_old ← π each round)")
savefig(fig, "05_eta_rules.png")

# %% [markdown]
# ## What to try next
#
# * Make both bounds bind at once (τ = 0.05 and η = 0.5): which multiplier ends larger,
#   and is the best response still feasible?
# * Lower `N_SAMPLES` to 50: how noisy do α and β become, and does complementary slackness
#   still hold on average?
# * In the entropy-active setting run the log parameterisation for longer: α keeps
#   shrinking; does its tiny value still change the policy measurably?
# * Replace the exact best response by a few actor steps per dual step (notebook 4's
#   `actor_step_terms`): this is Algorithm 1's alternation.
