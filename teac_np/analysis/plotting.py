"""Figures from run directories: learning curves (the paper's Figure 1 style) and diagnostics.

Runs are grouped as :func:`teac_np.analysis.runs.group_runs` does (by chosen fields, by a
sweep's swept values, or by variant and the settings in which runs of one variant differ);
a group's curve is the mean over its seeds with the min–max range shaded. Runs on several
environments get one panel each.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from teac_np.analysis.runs import aligned, group_runs, swept_values
from teac_np.analysis.summarize import WINDOW, stopped_early, window_means


def curve_label(label, runs):
    """A group's legend entry: its label, its runs, and how many stopped before their
    ``total_steps`` (as ``summarize`` counts them, not against the group's longest run)."""
    stopped = stopped_early(runs)
    return f"{label} (n={len(runs)}" + (f", {stopped} stopped early" if stopped else "") + ")"


def band(ax, steps, values, label, color=None, scale="linear"):
    """Mean over runs with the min–max shaded; None (nothing drawn) when no run logged it."""
    reached = np.isfinite(values).sum(axis=0)
    keep = reached > 0
    if not keep.any():
        return None
    steps, values = steps[keep], values[:, keep]
    line, = ax.plot(steps, np.nanmean(values, axis=0), label=label, color=color)
    ax.fill_between(steps, np.nanmin(values, axis=0), np.nanmax(values, axis=0), alpha=0.2,
                    color=line.get_color())
    if scale == "symlog":  # duals span 0 (a variant that fixes them) to large values
        ax.set_yscale("symlog", linthresh=1e-2)
    elif scale != "linear":
        ax.set_yscale(scale)
    return line


def check_writable(path, flag="--out"):
    """A one-line ValueError naming ``flag`` unless a figure can be written at ``path``: its
    suffix a format matplotlib writes (checked before any run is read, not after the figure
    is drawn), in a writable directory."""
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(path)
    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lower().lstrip(".") not in formats:
        raise ValueError(f"{flag} {path}: unknown figure format {path.suffix or '(none)'!r}; "
                         f"use one of {', '.join('.' + f for f in sorted(formats))}")
    if path.is_dir() or not path.parent.is_dir() or not os.access(path.parent, os.W_OK):
        raise ValueError(f"{flag}: cannot write {path}: it is a directory, or {path.parent} is "
                         "not a writable directory")


def numeric_values(groups, by):
    """Each group's value of the one field ``by`` names, when every value is a number
    (a hyperparameter sweep such as ``--by tau``); otherwise None."""
    if not by or len(by) != 1:
        return None
    values = {}
    for label, runs in groups.items():
        run_dir, _, config = runs[0]
        try:
            values[label] = float(swept_values(run_dir).get(by[0], config.get(by[0])))
        except (TypeError, ValueError):
            return None
    return values


def _score_panel(ax, env_id, groups, numbers, colors, field):
    """Each seed's mean evaluation over 80k–100k against the field's value, means joined."""
    xs, means = [], []
    for label, runs in groups.items():
        if label not in colors:
            continue
        steps, values = aligned(runs, "eval_return_mean")
        scores = window_means(steps, values)
        x = numbers[label]
        ax.scatter([x] * len(scores), scores, color=colors[label], s=18, alpha=0.8)
        if np.isfinite(scores).any():
            xs.append(x)
            means.append(np.nanmean(scores))
    order = np.argsort(xs)
    ax.plot(np.asarray(xs)[order], np.asarray(means)[order], color="black", lw=1,
            label="mean over the seeds that finished")
    if xs and min(xs) > 0 and max(xs) >= 10 * min(xs):
        ax.set_xscale("log")
    ax.set_xlabel(field)
    ax.set_ylabel(f"evaluations {WINDOW[0] // 1000}k–{WINDOW[1] // 1000}k, mean")
    ax.set_title(f"{env_id}: each seed (dots) and the mean (line)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


TEAC_PANELS = [("alpha", "α (KL dual)", "symlog"), ("beta", "β (entropy dual)", "symlog"),
               ("kl_exact", "exact KL(π_θ‖π_θ̂) vs τ", "log"),
               ("entropy", "entropy estimate vs η", "linear")]
PPO_PANELS = [("clip_fraction", "fraction of samples clipped (|r − 1| > ε)", "linear"),
              ("epoch_kl", "exact KL(π_before‖π_after) of one epoch", "log"),
              ("explained_variance", "explained variance of V", "linear"),
              ("entropy", "policy entropy", "linear")]


def plot_runs(run_dirs, out, diagnostics_out=None, by=None, names=None):
    """Write the learning-curve figure to ``out`` and the diagnostics figure beside it;
    ``by`` names the fields that group the runs and ``names`` gives groups their
    configurations' stable names (:func:`teac_np.analysis.runs.group_runs`).
    Grouped by one numeric field, the figure gains a row: each seed's 80k–100k score
    against the field's value."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:  # a notebook keeps its inline backend
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    diagnostics_out = Path(diagnostics_out or out.with_name(out.stem + "_diagnostics.png"))
    for path, flag in ((out, "--out"), (diagnostics_out, "--diagnostics-out")):
        check_writable(path, flag)
    groups = group_runs(run_dirs, by, names)
    env = ", ".join(dict.fromkeys(runs[0][2].get("env", "") for runs in groups.values()))

    envs = list(dict.fromkeys(runs[0][2].get("env", "") for runs in groups.values()))
    numbers = numeric_values(groups, by)
    rows = 1 if numbers is None else 2
    fig, axes = plt.subplots(rows, len(envs), figsize=(6.4 * len(envs), 4.2 * rows),
                             squeeze=False)
    for column, (ax, env_id) in enumerate(zip(axes[0], envs, strict=True)):
        colors = {}
        for label, runs in groups.items():
            if runs[0][2].get("env", "") == env_id:
                steps, values = aligned(runs, "eval_return_mean")
                line = band(ax, steps, values, curve_label(label.removeprefix(f"{env_id}: "), runs))
                colors[label] = None if line is None else line.get_color()
        if numbers is not None:
            _score_panel(axes[1, column], env_id, groups, numbers, colors, by[0])
        ax.set_xlabel("environment steps")
        ax.set_ylabel("average evaluation return")
        ax.set_title(f"{env_id}: mean over seeds, min–max shaded")
        ax.text(0.99, 0.01, "after a run stops early, the band covers the runs still going",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=7, alpha=0.7)
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    ppo = all(run[2].get("algo") == "ppo" for runs in groups.values() for run in runs)
    panels = PPO_PANELS if ppo else TEAC_PANELS
    curves = {variant: curve_label(variant, runs) for variant, runs in groups.items()}
    for ax, (column, title, scale) in zip(axes.flat, panels, strict=True):
        for variant, runs in groups.items():
            steps, values = aligned(runs, column)
            if scale == "log":
                values = np.where(np.isfinite(values), np.maximum(values, 1e-12), np.nan)
            line = band(ax, steps, values, curves[variant], scale=scale)
            if line is None:
                continue
            if column == "kl_exact":
                tau = runs[0][2].get("tau")
                if tau is not None:
                    ax.axhline(tau, ls="--", color=line.get_color(), lw=1)
            if column == "entropy" and not ppo:
                _, eta = aligned(runs, "eta")
                logged = np.isfinite(eta).any(axis=0)  # a peer's run logs no bound
                if logged.any():
                    bound_mean = np.full(eta.shape[1], np.nan)
                    bound_mean[logged] = np.nanmean(eta[:, logged], axis=0)
                    ax.plot(steps, bound_mean, ls="--", color=line.get_color(), lw=1)
        bound = column in ("kl_exact", "entropy") and not ppo
        ax.set_title(title + (" (dashed: bound)" if bound else ""))
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("environment steps")
    axes[0, 0].legend()
    fig.suptitle(f"{env}: PPO diagnostics of the last update before each evaluation" if ppo
                 else f"{env}: TEAC diagnostics, averaged over the last block of updates "
                 "before each evaluation")
    fig.tight_layout()
    fig.savefig(diagnostics_out, dpi=120)
    plt.close(fig)
    return out, diagnostics_out
