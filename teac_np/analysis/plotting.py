"""Figures from run directories: learning curves (the paper's Figure 1 style) and diagnostics.

Runs are grouped by variant and by any setting in which runs of one variant differ (read
from each ``config.json``: plotted together, ``teac, dual_optimizer=sgd`` and ``teac,
dual_optimizer=adam`` are two groups); a group's curve is the mean over its seeds with the
min–max range shaded.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

PER_RUN_FIELDS = ("seed", "total_steps", "blas_threads")  # differ between seeds, not setups


def read_progress(run_dir):
    """``progress.csv`` of a run as a dict of float arrays, one per column."""
    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} has no progress.csv (no evaluation yet?)")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path} has no rows")
    needed = ("step", "eval_return_mean")
    if any(key not in rows[0] for key in needed):
        raise ValueError(f"{path} lacks the column(s) "
                         f"{', '.join(k for k in needed if k not in rows[0])}")
    columns = {}
    for key in rows[0]:
        try:
            columns[key] = np.array([float(r[key]) for r in rows])
        except (TypeError, ValueError):
            bad = next(i for i, r in enumerate(rows) if not _is_number(r[key]))
            raise ValueError(f"{path} line {bad + 2}: column {key} is {rows[bad][key]!r}, not a "
                             "number (a truncated or edited file?)") from None
    return columns


def _is_number(text):
    try:
        float(text)
    except (TypeError, ValueError):
        return False
    return True


def read_config(run_dir):
    """The ``config`` object of a run's ``config.json`` ({} when the run has none)."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable JSON: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise ValueError(f"{path} has no \"config\" object")
    return data["config"]


def run_labels(configs):
    """Each run's group: its variant, plus every setting in which runs of that variant differ
    (seeds, step budgets and thread counts aside), e.g. ``teac, dual_optimizer=sgd`` and
    ``teac, dual_optimizer=adam``; runs of one setup on several seeds share a label."""
    by_variant = {}
    for config in configs:
        by_variant.setdefault(config.get("variant", "unknown"), []).append(config)
    varying = {}
    for variant, group in by_variant.items():
        keys = set().union(*group) - {"variant", *PER_RUN_FIELDS}
        varying[variant] = sorted(k for k in keys if len({json.dumps(c.get(k), sort_keys=True)
                                                          for c in group}) > 1)
    return [", ".join([variant := c.get("variant", "unknown"),
                       *(f"{k}={c.get(k)}" for k in varying[variant])]) for c in configs]


def group_runs(run_dirs):
    """:func:`run_labels` -> list of (run_dir, progress, config), in the order given."""
    loaded = [(run, read_progress(run), read_config(run)) for run in run_dirs]
    groups = {}
    for label, run in zip(run_labels([c for _, _, c in loaded]), loaded, strict=True):
        groups.setdefault(label, []).append(run)
    return groups


def aligned(runs, column):
    """Every evaluation step of any run, and the (runs, steps) matrix of ``column``.

    A run that has no row at a step (it stopped early, e.g. on a NaN) has NaN there, so
    statistics over seeds at that step use the runs that reached it.
    """
    steps = np.array(sorted(set().union(*(prog["step"].tolist() for _, prog, _ in runs))))
    values = np.full((len(runs), len(steps)), np.nan)
    index = {s: i for i, s in enumerate(steps.tolist())}
    for r, (_, prog, _) in enumerate(runs):
        for s, v in zip(prog["step"].tolist(), prog[column], strict=True):
            values[r, index[s]] = v
    return steps, values


def _band(ax, steps, values, label, color=None, scale="linear"):
    reached = np.isfinite(values).sum(axis=0)
    keep = reached > 0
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


def plot_runs(run_dirs, out, diagnostics_out=None):
    """Write the learning-curve figure to ``out`` and the diagnostics figure beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    diagnostics_out = Path(diagnostics_out or out.with_name(out.stem + "_diagnostics.png"))
    for path in (out, diagnostics_out):
        if path.is_dir() or not path.parent.is_dir() or not os.access(path.parent, os.W_OK):
            raise ValueError(f"cannot write {path}: it is a directory, or {path.parent} is "
                             "not a writable directory")
    groups = group_runs(run_dirs)
    env = next(iter(groups.values()))[0][2].get("env", "")

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for variant, runs in groups.items():
        steps, values = aligned(runs, "eval_return_mean")
        _band(ax, steps, values, variant)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("average evaluation return")
    ax.set_title(f"{env}: mean over seeds, min–max shaded")
    ax.text(0.01, 0.99, "after a run stops early, the band covers the runs still going",
            transform=ax.transAxes, va="top", fontsize=7, alpha=0.7)
    ax.legend()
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
            line = _band(ax, steps, values, variant, scale=scale)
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
    fig.suptitle(f"{env}: TEAC diagnostics, averaged over the updates before each evaluation")
    fig.tight_layout()
    fig.savefig(diagnostics_out, dpi=120)
    plt.close(fig)
    return out, diagnostics_out
