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
# # 1. Networks and backprop, checked by finite differences
#
# TEAC's actor and critics are multilayer perceptrons whose gradients are written by hand
# (no autograd). This notebook teaches
#
# * the affine layer and its backward pass: for `out = x W + b` and an upstream gradient
#   `d_out`, **d_x = d_out Wᵀ**, **d_W = xᵀ d_out**, **d_b = Σ_rows d_out**;
# * the chain rule through ReLU (the gradient passes where the pre-activation was positive)
#   and a whole MLP whose backward pass walks the forward lines in reverse
#   (`teac_np.core.nn`);
# * the centred finite difference **(f(x + h) − f(x − h)) / 2h** and the relative error
#   **|a − n| / max(|a| + |n|, tiny)** that `teac_np.checks.gradcheck.check_grad` reports, how the
#   step h trades truncation against round-off, and why the checks run in float64;
# * the vector-Jacobian check along one random direction (`vjp_check`), which costs two
#   function evaluations at any network size;
# * the project's full report (`teac_np.checks.suite`), which covers every gradient the
#   paper's updates use: the critic gradient of Eq. 9 / 42 and the actor gradient of
#   Eq. 13 / 45 are chains of exactly these pieces.

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

from teac_np.analysis.notebook import savefig, setup_printing
from teac_np.checks import gradcheck
from teac_np.checks import suite as gradcheck_suite
from teac_np.core import layers, nn

setup_printing()


# %% [markdown]
# ## The affine layer, forward
#
# `linear_forward` returns the output and a *cache* `(x, W, b, wb)`; the backward pass
# needs nothing else. `wb` is the stacked `[W; b]` block when the layer computes
# `[x, 1] @ wb` in one product (the networks do; `derivations/performance.md`), and `None`
# when, as here, it is called with `W` and `b` alone. The cache is returned, never stored
# on the layer: in one TEAC update the same critic runs on replay actions and on policy
# actions.

# %%
rng = np.random.default_rng(0)
x = rng.standard_normal((4, 3))  # (B, I)
W = rng.standard_normal((3, 2))  # (I, O)
b = np.array([0.5, -1.0])  # (O,)
out, lin_cache = layers.linear_forward(x, W, b)
print("out = x W + b, shape", out.shape)
print(out)

# %% [markdown]
# ## The affine layer, backward, against the formulas
#
# Take the scalar L = Σ d_out ⊙ out for a fixed random `d_out`; then ∂L/∂out = d_out and the
# three formulas above give ∂L/∂x, ∂L/∂W, ∂L/∂b.

# %%
d_out = rng.standard_normal(out.shape)  # (B, O)
d_x, d_W, d_b = layers.linear_backward(d_out, lin_cache)
for name, package, formula in [("d_x = d_out Wᵀ", d_x, d_out @ W.T),
                               ("d_W = xᵀ d_out", d_W, x.T @ d_out),
                               ("d_b = Σ_rows d_out", d_b, d_out.sum(axis=0))]:
    print(f"{name:20s} max |package − formula| = {np.max(np.abs(package - formula)):.1e}")

# %% [markdown]
# ## A one-hidden-layer MLP by hand
#
# Forward, one operation per line: `pre = x W0 + b0`, `h = relu(pre)`, `y = h W1 + b1`.
# Backward walks the same lines in reverse with `d_<name>` variables. The network is
# `teac_np.core.nn.MLP((3, 5, 2))` in float64; its parameters are views into one flat array.
# `MLP.forward` is the layer functions above composed, `layers.linear_forward` then the
# activation's forward per layer, and `param_grad` / `input_grad` call their backward
# functions in reverse: the code checked here is the code that trains the agent.

# %%
net = nn.MLP((3, 5, 2), rng, activation="relu", dtype=np.float64)
P = net.params
pre = x @ P["W0"] + P["b0"]  # (B, 5)
h = np.maximum(pre, 0.0)  # (B, 5)
y = h @ P["W1"] + P["b1"]  # (B, 2)
y_package, mlp_cache = net.forward(x)
print("max |y_by_hand − net.forward(x)| =", np.max(np.abs(y - y_package)))
print("smallest |pre-activation| =", f"{np.min(np.abs(pre)):.3f}",
      "(far from the ReLU kink, so finite differences are meaningful)")

# %%
g = rng.standard_normal(y.shape)  # upstream gradient ∂L/∂y of L = Σ g ⊙ y
d_W1 = h.T @ g
d_b1 = g.sum(axis=0)
d_h = g @ P["W1"].T
d_pre = d_h * (pre > 0)  # ReLU passes the gradient where pre > 0
d_W0 = x.T @ d_pre
d_b0 = d_pre.sum(axis=0)
d_x_hand = d_pre @ P["W0"].T
d_x_package = net.input_grad(g, mlp_cache)  # ∂L/∂x
grads = net.named(net.param_grad(g, mlp_cache))  # ∂L/∂W0, ∂L/∂b0, ... by name
by_hand = {"W0": d_W0, "b0": d_b0, "W1": d_W1, "b1": d_b1}
for name, value in by_hand.items():
    print(f"d_{name}: max |by hand − net.param_grad| = {np.max(np.abs(value - grads[name])):.1e}")
print(f"d_x : max |by hand − net.input_grad| = {np.max(np.abs(d_x_hand - d_x_package)):.1e}")

# %% [markdown]
# ## One centred difference
#
# Perturb a single weight by ±h and compare the slope of L with the analytic entry of d_W0.

# %%
def loss():
    """L = Σ g ⊙ net(x): its gradient with respect to the output is g."""
    return float(np.sum(net.forward(x)[0] * g))


step = 1e-6
index = (1, 2)
saved = P["W0"][index]
P["W0"][index] = saved + step
loss_plus = loss()
P["W0"][index] = saved - step
loss_minus = loss()
P["W0"][index] = saved
numeric = (loss_plus - loss_minus) / (2 * step)
analytic = grads["W0"][index]
print(f"∂L/∂W0{index}: analytic {analytic:.10f}, centred difference {numeric:.10f}")
print(f"relative error {gradcheck.relative_error(analytic, numeric):.2e}")

# %% [markdown]
# ## Every entry of every tensor: `check_grad` and the report table
#
# `check_grad(name, f, x, analytic)` perturbs each entry of `x` in place and returns a row
# with the worst relative error and where it occurs; `format_report` prints the rows.

# %%
rows = [gradcheck.check_grad(f"mlp d_{name}", loss, p, grads[name]) for name, p in P.items()]
rows.append(gradcheck.check_grad("mlp d_input", loss, x, d_x_package))
print(gradcheck.format_report(rows))

# %% [markdown]
# ## Choosing the step h: truncation against round-off
#
# The centred difference has truncation error O(h²) and round-off error O(ε/h) with ε the
# machine precision. The total is smallest near h ≈ ε^(1/3): about 1e-5 in float64
# (ε ≈ 2e-16) but only about 5e-3 in float32 (ε ≈ 1e-7), where the best achievable
# relative error is far worse. This is why every check in the project runs in float64.
#
# A ReLU network is *linear* in each single weight between kinks, so its truncation error
# is zero; the sweep uses the same layout with tanh hidden units to show both effects.

# %%
def centred(f, array, index, h):
    """(f(x + h e_i) − f(x − h e_i)) / 2h in the dtype of ``array``."""
    saved = array[index]
    array[index] = saved + h
    plus = f()
    array[index] = saved - h
    minus = f()
    array[index] = saved
    return (plus - minus) / (2 * h)


smooth = nn.MLP((3, 5, 2), rng, activation="tanh", dtype=np.float64)
smooth_grads = smooth.named(smooth.param_grad(g, smooth.forward(x)[1]))
exact = smooth_grads["W0"][index]
smooth32 = smooth.astype(np.float32)
x32, g32 = x.astype(np.float32), g.astype(np.float32)
steps = np.logspace(-1, -12, 45)
errors = {}
for label, model, xx, gg in [("float64", smooth, x, g), ("float32", smooth32, x32, g32)]:
    def f(model=model, xx=xx, gg=gg):
        return np.sum(model.forward(xx)[0] * gg)

    slopes = [centred(f, model.params["W0"], index, model.dtype.type(s)) for s in steps]
    errors[label] = gradcheck.relative_error(exact, np.array(slopes, dtype=np.float64))
for label, err in errors.items():
    best = int(np.argmin(err))
    print(f"{label}: best h = {steps[best]:.1e}, relative error there {err[best]:.1e}")

# %%
fig, ax = plt.subplots(figsize=(6, 4))
for label, err in errors.items():
    ax.loglog(steps, np.maximum(err, 1e-16), "o-", ms=3, label=label)
ax.axhline(1e-6, color="k", ls="--", lw=1, label="tolerance of check_grad (1e-6)")
ax.set_xlabel("finite-difference step h")
ax.set_ylabel("relative error of ∂L/∂W0[1, 2] (tanh MLP)")
ax.set_title("centred differences: O(h²) truncation vs O(ε/h) round-off")
ax.invert_xaxis()
ax.legend()
savefig(fig, "01_fd_step_size.png")

# %% [markdown]
# ## What a failure looks like (1): a ReLU kink
#
# A centred difference across a kink averages two slopes. At x = 3e-7 with h = 1e-6 the
# difference of ReLU sees both sides, so it is not the derivative 1 there: the check fails
# and names the tensor and index. The project's checks keep pre-activations away from 0.

# %%
x_kink = np.array([3e-7, 0.4])
_, relu_mask = layers.relu_forward(x_kink)
g_kink = np.ones_like(x_kink)
kink_row = gradcheck.check_grad("relu at a kink d_x",
                                lambda: float(np.sum(layers.relu_forward(x_kink)[0] * g_kink)),
                                x_kink, layers.relu_backward(g_kink, relu_mask))
print("passed:", kink_row.passed)
print(kink_row.message())

# %% [markdown]
# ## What a failure looks like (2): a bug in a backward pass
#
# Forget the ReLU mask in the by-hand backward (a classic slip) and check the result: the
# error is of order one and the worst index points at a unit whose pre-activation is
# negative.

# %%
d_W0_buggy = x.T @ d_h  # the mask (pre > 0) is missing
bug_row = gradcheck.check_grad("mlp d_W0 (mask forgotten)", loss, P["W0"], d_W0_buggy)
print(bug_row.message())
print("pre-activations of that hidden unit:", pre[:, bug_row.worst_index[1]])

# %% [markdown]
# ## Full size: one random direction
#
# Element-wise checks cost two evaluations per parameter. A 256×256 actor of Hopper
# (11 inputs, 2·3 outputs) has about 70k parameters. `vjp_check` compares
# (f(θ + hv) − f(θ − hv)) / 2h with ⟨∇f, v⟩ along one random unit direction v instead:
# two evaluations whatever the size.

# %%
big = nn.MLP((11, 256, 256, 6), rng, activation="relu", dtype=np.float64)
s_big = rng.standard_normal((8, 11))
g_big = rng.standard_normal((8, 6))
_, big_cache = big.forward(s_big)
big_grad = big.param_grad(g_big, big_cache)  # (P,), laid out as big.flat


def big_loss():
    return float(np.sum(big.forward(s_big)[0] * g_big))


start = time.perf_counter()
vjp_row = gradcheck.vjp_check("mlp 256x256 d_params", big_loss, big.flat, big_grad, rng)
seconds = time.perf_counter() - start
print(gradcheck.format_report([vjp_row]))
print(f"{big.flat.size} parameters: the directional check took {seconds * 1e3:.1f} ms; an "
      f"element-wise check would need {2 * big.flat.size} forward passes")

# %% [markdown]
# ## The project's report: every registered check
#
# `teac_np.checks.suite.run_all` builds a small float64 problem for each component
# (layers, MLPs, twin critics, the tanh-Gaussian sample path, the old-policy density, the
# Gaussian KL, the losses of Eq. 40-48, full-size actors and critics) and checks it. The
# same table prints from the shell with `teac-np gradcheck`.

# %%
suite = gradcheck_suite.run_all(seed=0)
print(gradcheck.format_report(suite))
n_failed = sum(not r.passed for r in suite)
print(f"\n{len(suite) - n_failed} passed, {n_failed} failed")

# %%
fig, ax = plt.subplots(figsize=(7, 0.16 * len(suite) + 1.5))
errs = np.array([max(r.max_rel_error, 1e-16) for r in suite])
colors = ["tab:blue" if r.passed else "tab:red" for r in suite]
ax.barh(np.arange(len(suite)), errs, color=colors)
ax.axvline(1e-6, color="k", ls="--", lw=1, label="tolerance")
ax.set_xscale("log")
ax.set_yticks(np.arange(len(suite)), [r.name for r in suite], fontsize=6)
ax.invert_yaxis()
ax.set_xlabel("max relative error (float64, centred differences)")
ax.set_title("teac_np gradient checks")
ax.legend()
savefig(fig, "01_gradcheck_suite.png")

# %% [markdown]
# ## What to try next
#
# * Run `check_grad` with `h=1e-3` and with `h=1e-10` on the MLP above: which rows fail,
#   and does the failure match the step-size curve?
# * Write the backward pass of a tanh hidden layer by hand (`1 − tanh²`) and check it with
#   `check_grad`; then compare with `nn.MLP(..., activation="tanh")`.
# * `nn.TwinQ` returns the gradient with respect to its *input action*. Check it with
#   `check_grad` and find where the agent uses it (the ∇ₐQ factor of Eq. 13).
# * Run `teac-np gradcheck` from a shell: the same table, and a non-zero exit status if any
#   row fails.
