"""Figures from run directories: learning curves (the paper's Figure 1 style) and diagnostics.

Runs are grouped as :func:`teac_np.analysis.runs.group_runs` does (by chosen fields, by a
sweep's swept values, or by variant and the settings in which runs of one variant differ);
a group's curve is the mean over its seeds with the min–max range shaded. Runs on several
environments get one panel each.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from teac_np.analysis.runs import aligned, group_runs


def band(ax, steps, values, label, color=None, scale="linear"):
    """Mean over runs with the min–max shaded; None (nothing drawn) when no run logged it."""
    reached = np.isfinite(values).sum(axis=0)
    keep = reached > 0
    if not keep.any():
        return None
    steps, values = steps[keep], values[:, keep]
    n_full = int(np.sum(np.isfinite(values[:, -1]))) if values.size else 0
    note = f"n={len(values)}" + (f", {len(values) - n_full} stopped early"
                                 if n_full < len(values) else "")
    line, = ax.plot(steps, np.nanmean(values, axis=0), label=f"{label} ({note})", color=color)
    ax.fill_between(steps, np.nanmin(values, axis=0), np.nanmax(values, axis=0), alpha=0.2,
                    color=line.get_color())
    if scale == "symlog":  # duals span 0 (a variant that fixes them) to large values
        ax.set_yscale("symlog", linthresh=1e-2)
    elif scale != "linear":
        ax.set_yscale(scale)
    return line


def check_writable(path):
    """A one-line ValueError unless a figure can be written at ``path``."""
    path = Path(path)
    if path.is_dir() or not path.parent.is_dir() or not os.access(path.parent, os.W_OK):
        raise ValueError(f"cannot write {path}: it is a directory, or {path.parent} is not a "
                         "writable directory")


def plot_runs(run_dirs, out, diagnostics_out=None, by=None):
    """Write the learning-curve figure to ``out`` and the diagnostics figure beside it;
    ``by`` names the fields that group the runs (:func:`teac_np.analysis.runs.group_runs`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    diagnostics_out = Path(diagnostics_out or out.with_name(out.stem + "_diagnostics.png"))
    for path in (out, diagnostics_out):
        check_writable(path)
    groups = group_runs(run_dirs, by)
    env = ", ".join(dict.fromkeys(runs[0][2].get("env", "") for runs in groups.values()))

    envs = list(dict.fromkeys(runs[0][2].get("env", "") for runs in groups.values()))
    fig, axes = plt.subplots(1, len(envs), figsize=(6.4 * len(envs), 4.2), squeeze=False)
    for ax, env_id in zip(axes[0], envs, strict=True):
        for label, runs in groups.items():
            if runs[0][2].get("env", "") == env_id:
                steps, values = aligned(runs, "eval_return_mean")
                band(ax, steps, values, label.removeprefix(f"{env_id}: "))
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
    panels = [("alpha", "α (KL dual)", "symlog"), ("beta", "β (entropy dual)", "symlog"),
              ("kl_exact", "exact KL(π_θ‖π_θ̂) vs τ", "log"),
              ("entropy", "entropy estimate vs η", "linear")]
    for ax, (column, title, scale) in zip(axes.flat, panels, strict=True):
        for variant, runs in groups.items():
            steps, values = aligned(runs, column)
            if scale == "log":
                values = np.where(np.isfinite(values), np.maximum(values, 1e-12), np.nan)
            line = band(ax, steps, values, variant, scale=scale)
            if line is None:
                continue
            if column == "kl_exact":
                tau = runs[0][2].get("tau")
                if tau is not None:
                    ax.axhline(tau, ls="--", color=line.get_color(), lw=1)
            if column == "entropy":
                _, eta = aligned(runs, "eta")
                ax.plot(steps, np.nanmean(eta, axis=0), ls="--", color=line.get_color(), lw=1)
        ax.set_title(title + (" (dashed: bound)" if column in ("kl_exact", "entropy") else ""))
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("environment steps")
    axes[0, 0].legend()
    fig.suptitle(f"{env}: TEAC diagnostics, averaged over the last block of updates "
                 "before each evaluation")
    fig.tight_layout()
    fig.savefig(diagnostics_out, dpi=120)
    plt.close(fig)
    return out, diagnostics_out
