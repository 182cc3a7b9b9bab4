"""``teac-np binds``: does the trust region bind? How often, how α follows, and what return.

The trust region of Eq. 4 asks E_s KL(π_θ‖π_θ̂) ≤ τ. Each row of ``progress.csv`` records,
over every update since the previous row, the fraction whose batch exact KL exceeded τ
(``kl_over_tau``) and the largest batch exact KL (``kl_exact_max``); ``updates`` is the
running count of updates. Per run this module weighs the rows by their updates to get the
fraction of all of the run's updates at which the batch KL exceeded τ, and the same for the
updates after 80k steps. It reads α at the last evaluation and the 80k–100k return of
:mod:`teac_np.analysis.summarize`. Over the runs that learn α, pooled across groups, it
reports Spearman's rank correlation of that return with the exceeding fraction and with
the last α; over several environments, one per environment (their returns are on other
scales). Pooled across τ, a correlation mostly tells the groups apart.

How far the policy moves per update, and what holds it: each row's ``kl_exact`` is the
batch exact KL of the last block of updates before that evaluation (one update at one
update per step), so its mean over a run's rows with updates samples the run's one-update
KL, which a binding bound holds near τ; and β at the last evaluation stands beside α, since
the actor's loss weighs log π by α + β and log π_θ̂ by α (Eq. 45).

A batch KL above τ is not yet the bound binding: when the constraint holds with equality on
average, about half the batches exceed it. The fraction reads as: near 0, the bound is slack
(Eq. 49 then drives α to 0 and the update is SAC's); near ½, it is active; near 1, it is
violated most of the time and α keeps rising.
"""

from __future__ import annotations

import numpy as np

from teac_np.analysis.runs import aligned, find_runs, group_runs
from teac_np.analysis.summarize import WINDOW, describe, window_means


def binding_fraction(prog, after=None):
    """The fraction of a run's updates (those after step ``after``, if given) whose batch
    exact KL exceeded τ; NaN when the run logged no ``kl_over_tau`` or made no update."""
    if "kl_over_tau" not in prog or "updates" not in prog:
        return float("nan")
    updates = np.diff(prog["updates"], prepend=0.0)
    keep = updates > 0
    if after is not None:
        keep &= prog["step"] > after
    fractions = prog["kl_over_tau"][keep]
    if not keep.any() or not np.all(np.isfinite(fractions)):
        return float("nan")
    return float(np.sum(updates[keep] * fractions) / np.sum(updates[keep]))


def spearman(x, y):
    """Spearman's rank correlation of the pairs where both are finite (NaN below 3 pairs).

    Tied values get their mean rank.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 3:
        return float("nan"), int(keep.sum())
    rx, ry = _ranks(x[keep]), _ranks(y[keep])
    if rx.std() == 0 or ry.std() == 0:
        return float("nan"), int(keep.sum())
    return float(np.corrcoef(rx, ry)[0, 1]), int(keep.sum())


def _ranks(v):
    order = np.argsort(v, kind="stable")
    ranks = np.empty(len(v))
    ranks[order] = np.arange(len(v), dtype=float)
    for value in np.unique(v):  # ties share their mean rank
        tied = v == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def mean_block_kl(prog):
    """The mean over a run's rows with updates of ``kl_exact``, the batch exact KL of the
    last block before each evaluation; NaN when the run logged none."""
    if "kl_exact" not in prog or "updates" not in prog:
        return float("nan")
    kl = prog["kl_exact"][np.diff(prog["updates"], prepend=0.0) > 0]
    kl = kl[np.isfinite(kl)]
    return float(kl.mean()) if kl.size else float("nan")


def run_numbers(prog):
    """Per run: binding fraction (all updates, after 80k), largest batch KL, the mean
    last-block KL, last α and last β."""
    largest = prog.get("kl_exact_max")
    finite = largest[np.isfinite(largest)] if largest is not None else np.array([])
    last = {name: float(prog[name][-1]) if name in prog else float("nan")
            for name in ("alpha", "beta")}
    return {"binds": binding_fraction(prog), "binds_late": binding_fraction(prog, WINDOW[0]),
            "kl_max": float(finite.max()) if finite.size else float("nan"),
            "kl_mean": mean_block_kl(prog), **last}


def binds(paths, by=None, names=None):
    """The Markdown table of :mod:`teac_np.analysis.binds` for the runs in or below
    ``paths``, grouped by ``by``, with the correlations over all runs below it."""
    groups = group_runs(find_runs(paths), by, names)
    head = ["group", "seeds", "updates with exact KL > τ", "the same, after 80k",
            "largest batch exact KL", "batch exact KL, mean over evaluations",
            "α at the last evaluation", "β at the last evaluation",
            "evaluations 80k–100k, mean over seeds"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    envs, returns, fractions, alphas = [], [], [], []
    for label, runs in groups.items():
        numbers = [run_numbers(prog) for _, prog, _ in runs]
        steps, values = aligned(runs, "eval_return_mean")
        score = window_means(steps, values)
        learned = [config.get("learn_alpha", True) for _, _, config in runs]
        envs += [config.get("env", "") for (_, _, config), keep in zip(runs, learned, strict=True)
                 if keep]
        returns += [v for v, keep in zip(score.tolist(), learned, strict=True) if keep]
        fractions += [n["binds"] for n, keep in zip(numbers, learned, strict=True) if keep]
        alphas += [n["alpha"] for n, keep in zip(numbers, learned, strict=True) if keep]
        cells = [label, str(len(runs)),
                 describe([100 * n["binds"] for n in numbers], fmt="{:.1f}%"),
                 describe([100 * n["binds_late"] for n in numbers], fmt="{:.1f}%"),
                 describe([n["kl_max"] for n in numbers], fmt="{:.3g}"),
                 describe([n["kl_mean"] for n in numbers], fmt="{:.3g}"),
                 describe([n["alpha"] for n in numbers], fmt="{:.3g}"),
                 describe([n["beta"] for n in numbers], fmt="{:.3g}"),
                 describe(score)]
        lines.append("| " + " | ".join(cells) + " |")
    envs, returns = np.array(envs), np.array(returns)
    several = len(set(envs.tolist())) > 1
    for name, values in (("the fraction of updates with exact KL > τ", fractions),
                         ("α at the last evaluation", alphas)):
        for env in dict.fromkeys(envs.tolist()):
            keep = envs == env
            rho, n = spearman(returns[keep], np.array(values)[keep])
            text = f"{rho:+.2f}" if np.isfinite(rho) else "— (fewer than 3 runs, or no spread)"
            where = f" on {env}" if several else ""
            lines.append(f"\nSpearman rank correlation of the 80k–100k return with {name}, "
                         f"over the {n} runs{where} that learn α (pooled across groups): {text}")
    return "\n".join(lines)


def plot_binds(paths, out, by=None, names=None):
    """The figure: binding fraction, α and the largest batch KL over steps per group, and
    each run's 80k–100k return against its binding fraction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from teac_np.analysis.plotting import band, check_writable, curve_label

    check_writable(out, "--plot")
    groups = group_runs(find_runs(paths), by, names)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    (ax_frac, ax_alpha), (ax_kl, ax_ret) = axes
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for number, (label, runs) in enumerate(groups.items()):
        color, curve = colors[number % len(colors)], curve_label(label, runs)
        steps, frac = aligned(runs, "kl_over_tau")
        band(ax_frac, steps, 100 * frac, curve, color=color)
        band(ax_alpha, *aligned(runs, "alpha"), curve, color=color, scale="symlog")
        steps, kl = aligned(runs, "kl_exact_max")
        band(ax_kl, steps, np.where(kl > 0, kl, np.nan), curve, color=color, scale="log")
        tau = runs[0][2].get("tau")
        if tau is not None:
            ax_kl.axhline(tau, ls="--", lw=1, color=color)
        steps, values = aligned(runs, "eval_return_mean")
        ax_ret.scatter([100 * binding_fraction(prog) for _, prog, _ in runs],
                       window_means(steps, values), color=color, label=label)
    titles = [(ax_frac, "updates with batch exact KL > τ since the last evaluation (%)"),
              (ax_alpha, "α (KL dual)"),
              (ax_kl, "largest batch exact KL since the last evaluation (dashed: τ)")]
    for ax, title in titles:
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    ax_ret.set_xlabel("updates with batch exact KL > τ, whole run (%)")
    ax_ret.set_ylabel("evaluation return, mean over 80k–100k")
    ax_ret.set_title("each run: return against how often the batch KL exceeded τ",
                     fontsize=10)
    ax_ret.grid(alpha=0.3)
    ax_frac.legend(fontsize=7)
    fig.suptitle("Does the trust region bind? Mean over seeds, min–max shaded")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
