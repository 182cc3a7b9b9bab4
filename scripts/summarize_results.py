"""Print the results table (Markdown) from run directories grouped by variant.

Usage: python scripts/summarize_results.py results/hopper
"""

import sys
from pathlib import Path

import numpy as np

from teac_np.plotting import aligned, group_runs


def at_step(steps, values, step):
    where = np.flatnonzero(steps == step)
    return values[:, where[0]] if where.size else None


def main(root):
    runs = sorted(p for p in Path(root).iterdir() if (p / "progress.csv").exists())
    groups = group_runs(runs)
    print("| variant | seeds | return at 50k: mean (min–max) | return at 100k: mean (min–max) "
          "| mean of evaluations 80k–100k: mean over seeds (min–max) | env-steps/s |")
    print("|---|---|---|---|---|---|")
    for variant, members in groups.items():
        steps, values = aligned(members, "eval_return_mean")
        cells = []
        for step in (50_000, 100_000):
            v = at_step(steps, values, step)
            cells.append("n/a" if v is None else f"{v.mean():.0f} ({v.min():.0f}–{v.max():.0f})")
        window = (steps >= 80_000) & (steps <= 100_000)
        if window.any():
            per_seed = values[:, window].mean(axis=1)
            cells.append(f"{per_seed.mean():.0f} ({per_seed.min():.0f}–{per_seed.max():.0f})")
        else:
            cells.append("n/a")
        _, wall = aligned(members, "wall_time")
        rate = steps[-1] / wall[:, -1]
        cells.append(f"{rate.mean():.0f} ({rate.min():.0f}–{rate.max():.0f})")
        print(f"| {variant} | {len(members)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/hopper")
