"""Print the results table (Markdown) from run directories grouped by variant.

Usage: python scripts/summarize_results.py results/hopper

Runs that stopped early (training stops with an error on a NaN or inf) count only at the
steps they reached; each cell says how many seeds it averages.
"""

import sys
from pathlib import Path

import numpy as np

from teac_np.analysis.plotting import aligned, group_runs


def describe(values):
    """'mean (min–max)' over the finite entries, with the count when some are missing."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return "—"
    text = f"{v.mean():.0f} ({v.min():.0f}–{v.max():.0f})"
    return text if v.size == values.size else f"{text} [{v.size} of {values.size} seeds]"


def main(root):
    runs = sorted(p for p in Path(root).iterdir() if (p / "progress.csv").exists())
    groups = group_runs(runs)
    all_steps, _ = aligned([m for members in groups.values() for m in members],
                           "eval_return_mean")
    # Evaluations come every eval_every steps: report the last one at or before 50k and 100k.
    marks = [int(all_steps[all_steps <= m].max()) for m in (50_000, 100_000)]
    print(f"| variant | seeds | return at {marks[0]:,} | return at {marks[1]:,} | evaluations "
          "80k–100k, mean over seeds | env-steps/s | last step reached |")
    print("|---|---|---|---|---|---|---|")
    for variant, members in groups.items():
        steps, values = aligned(members, "eval_return_mean")
        cells = []
        for step in marks:
            where = np.flatnonzero(steps == step)
            cells.append(describe(values[:, where[0]]) if where.size else "—")
        window = (steps >= 80_000) & (steps <= 100_000)
        complete = np.all(np.isfinite(values[:, window]), axis=1) if window.any() else None
        per_seed = np.where(complete, values[:, window].mean(axis=1), np.nan) \
            if complete is not None else np.full(len(members), np.nan)
        cells.append(describe(per_seed))
        rates, last = [], []
        for _, prog, _ in members:
            rates.append(prog["step"][-1] / prog["wall_time"][-1])
            last.append(int(prog["step"][-1]))
        cells.append(describe(np.array(rates)))
        cells.append(", ".join(f"{s:,}" for s in last))
        print(f"| {variant} | {len(members)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/hopper")
