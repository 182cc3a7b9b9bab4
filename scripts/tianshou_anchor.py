"""Tianshou's SAC on Hopper-v3 (the anchor of 2,613 at step 100k), Walker2d-v3 and HalfCheetah-v3
on this project's axis.

    python scripts/tianshou_anchor.py TIANSHOU_GIT > results/tianshou_anchor.txt
    python scripts/tianshou_anchor.py TIANSHOU_GIT --task Hopper --ours RUN_DIR ...

TIANSHOU_GIT is a clone of github.com/thu-ml/tianshou (its work tree or its git directory).
The per-seed test returns behind its MuJoCo benchmark's SAC curves are in its history only:
``examples/mujoco/benchmark/<task>-v3/sac/test_rew_10seeds.csv`` at commit ``beab227d``, the
last commit that holds them. They are read from there with ``git show``; no file of
Tianshou's is copied into this repository, which keeps only what this script prints.

Tianshou's off-policy trainer collects its 10,000 uniform random steps before it starts and
counts its steps from 0 after them, so its step s is environment step s + 10,000 and s
updates; this project counts every environment step, so its step s is s − 10,000 updates
on the same schedule (``sac-sb3``, ``sac-tianshou``). Tianshou evaluates every 5,000 of its
steps, 10 deterministic episodes; this project every 4,000 environment steps, 10 episodes.

It prints, per task: the anchor as published (the mean over its 10 seeds at its step 100k
and the population standard deviation over seeds, as its plotting tool computes it, beside
the sample one); the mean curve on both axes around it; and each seed's score on this
project's axis, the mean of its evaluations at environment steps 80k–100k (Tianshou's
70k–90k) and its evaluation at environment step 100k (Tianshou's 90k), compared with each
group of runs under ``--ours`` (default: on Hopper ``sac-sb3`` and ``teac-floor-sb3`` over
seeds 0–19 and ``sac-tianshou``; on the other two the presets' runs, on Walker2d v4's too)
by the statistics of ``teac-np summarize``: Welch's 95% interval, the IQM and mean with their
stratified-bootstrap intervals, and P(better). Runs evaluated at environment step 110,000
are compared there too, with the published point itself.
"""

from __future__ import annotations

import contextlib
import csv
import io
import subprocess
import sys
from pathlib import Path

import numpy as np

from teac_np.analysis import rl_stats
from teac_np.analysis.runs import aligned, find_runs, group_runs
from teac_np.analysis.summarize import describe, interval_cell, versus_cell, window_means
from teac_np.cli_args import OneLineParser

ROOT = Path(__file__).resolve().parents[1]
COMMIT = "beab227d14950610f459174670e8be77f788638a"
CSV = "examples/mujoco/benchmark/{task}-v3/sac/test_rew_10seeds.csv"
WARMUP = 10_000  # Tianshou's random steps, not counted on its axis
WINDOW = (80_000, 100_000)  # environment steps, this project's axis
AT = 100_000
PRESETS = ("presets_walker_cheetah", "presets_walker_cheetah_seeds5_9")
OURS = {  # per task, this project's runs to compare: sac-sb3 and teac-floor-sb3 first
    "Hopper": ["sac_screen_hopper/label=sac-sb3", "sac_final_hopper/label=sac-sb3",
               "teac_sac_hopper_seeds10_19/label=sac-sb3",
               "teac_sb3_base_hopper/label=teac-floor-sb3",
               "teac_sac_hopper_seeds10_19/label=teac-floor-sb3", "sac_tianshou_hopper",
               "sac_tianshou_grid_hopper", "sac_tianshou_grid_cut_terminal_hopper"],
    "Walker2d": [*(f"{d}/env=Walker2d-v5" for d in PRESETS), "sac_sb3_walker2d_v4",
                 "teac_walker2d_v4", "presets_walker2d_v4_seeds5_9"],
    "HalfCheetah": [f"{d}/env=HalfCheetah-v5" for d in PRESETS],
}


class AnchorError(ValueError):
    """The Tianshou clone or its CSV is not what this script reads."""


def read_anchor(git_dir, task="Hopper"):
    """``(steps, returns)`` of the task's CSV at ``COMMIT`` in the clone ``git_dir``."""
    csv_path = CSV.format(task=task)
    try:
        text = subprocess.run(["git", "-C", str(git_dir), "show", f"{COMMIT}:{csv_path}"],
                              capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        why = (getattr(exc, "stderr", "") or str(exc)).strip().splitlines()
        raise AnchorError(f"{git_dir}: no {csv_path} at commit {COMMIT[:8]} (is it a clone of "
                          f"thu-ml/tianshou?)" + (f": {why[0]}" if why else "")) from exc
    return parse_anchor(text, f"{git_dir}: {csv_path}")


def parse_anchor(text, where):
    """``(steps, returns)``: Tianshou's steps (its axis) and the (seeds, steps) test returns
    of the CSV ``text`` (``where`` names it in errors)."""
    rows = list(csv.reader(io.StringIO(text)))
    header = rows[0] if rows else []
    seeds = [k for k, name in enumerate(header) if name.startswith("rew:seed_")]
    if not header or header[0] != "env_step" or len(seeds) != 10:
        raise AnchorError(f"{where} has columns {header[:3]}, expected env_step and ten "
                          "rew:seed_* columns")
    try:
        table = np.array([[float(r[0])] + [float(r[k]) for k in seeds] for r in rows[1:]])
    except (ValueError, IndexError) as exc:
        raise AnchorError(f"{where} has a row that is not numbers: {exc}") from exc
    if table.size == 0 or not np.isfinite(table).all():
        raise AnchorError(f"{where} holds no rows or a value that is not finite")
    return table[:, 0].astype(int), table[:, 1:].T


def at(steps, returns, step):
    """Each seed's return at ``step`` of ``steps``."""
    where = np.flatnonzero(steps == step)
    if not len(where):
        raise AnchorError(f"Tianshou's CSV has no evaluation at its step {step:,}")
    return returns[:, where[0]]


def robust(scores):
    """'mean (min–max); IQM [95% CI]; mean [95% CI]' of one score per seed, in the cells
    of ``teac-np summarize``."""
    stats = rl_stats.mean_and_iqm(scores)
    return (f"{describe(scores)}; IQM {interval_cell(*stats['iqm'], '{:.0f}')}; mean "
            f"{interval_cell(*stats['mean'], '{:.0f}')}")


def measures(steps, values):
    """Each seed's score on this project's axis (environment ``steps``): the window's mean
    and the evaluations at 100,000 and at 110,000 (Tianshou's published point), those the
    steps hold."""
    out = {f"{WINDOW[0]:,}-{WINDOW[1]:,}": window_means(steps, values, WINDOW)}
    for step in (AT, AT + WARMUP):
        where = np.flatnonzero(steps == step)
        if len(where):
            out[f"at {step:,}"] = values[:, where[0]]
    return {name: v[np.isfinite(v)] for name, v in out.items() if np.isfinite(v).any()}


def on_this_axis(steps, returns):
    """:func:`measures` of Tianshou's runs, its steps moved to environment steps."""
    return measures(steps + WARMUP, returns)


def print_anchor(task, steps, returns):
    """The anchor as published, the curve around it, and its scores on this axis."""
    published = at(steps, returns, AT)
    print(f"Tianshou SAC, {task}-v3, 10 seeds, commit {COMMIT[:8]} of thu-ml/tianshou")
    print(f"  at its step {AT:,} (environment step {AT + WARMUP:,}): mean {published.mean():,.1f}"
          f", std over seeds {published.std():,.1f} (population; sample "
          f"{published.std(ddof=1):,.1f})")
    print("  per seed: " + ", ".join(f"{v:,.0f}" for v in published))
    print("  mean over seeds, its step (environment step): " + ", ".join(
        f"{s:,} ({s + WARMUP:,}) {returns[:, k].mean():,.0f}" for k, s in enumerate(steps)
        if 70_000 <= s <= 110_000))
    env_steps = steps + WARMUP
    inside = env_steps[(env_steps >= WINDOW[0]) & (env_steps <= WINDOW[1])]
    print("On this project's axis, environment steps (the window's evaluations at "
          f"{', '.join(f'{s:,}' for s in inside)}):")
    anchor = on_this_axis(steps, returns)
    for name, scores in anchor.items():
        print(f"  {name}: {robust(scores)}")
        print("    per seed: " + ", ".join(f"{v:,.0f}" for v in scores))
    return anchor


def print_ours(task, paths, anchor):
    """Each group of our runs of ``task`` against the anchor's scores on this axis."""
    for label, runs in group_runs(find_runs(paths), by=["label"]).items():
        for run, _, config in runs:
            if not str(config.get("env", "")).startswith(f"{task}-"):
                raise AnchorError(f"{run}: a run of {config.get('env')!r}, not of {task}")
        steps, values = aligned(runs, "eval_return_mean")
        print(f"{label}, {len(runs)} runs:")
        for name, ours in measures(steps, values).items():
            print(f"  {name} ({len(ours)} seeds): {robust(ours)}")
            print(f"    minus Tianshou's (Welch 95%): {versus_cell(ours, anchor[name])}")


def main(argv=None):
    parser = OneLineParser(prog="python scripts/tianshou_anchor.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("tianshou", type=Path, help="a clone of thu-ml/tianshou")
    parser.add_argument("--task", choices=sorted(OURS), action="append",
                        help="a task to compare (repeatable; default all three)")
    parser.add_argument("--ours", nargs="+", type=Path,
                        help="run directories to compare, grouped by label (one --task only)")
    args = parser.parse_args(argv)
    tasks = args.task or list(OURS)
    if args.ours and len(tasks) != 1:
        parser.error("--ours: name one --task whose runs these are")
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):  # printed whole, or not at all
            for k, task in enumerate(tasks):
                ours = args.ours or [ROOT / "results" / d for d in OURS[task]
                                     if (ROOT / "results" / d).exists()]
                print("" if k == 0 else "\n", end="")
                print_ours(task, ours, print_anchor(task, *read_anchor(args.tianshou, task)))
    except (ValueError, OSError) as exc:  # AnchorError, and the run readers' errors
        print(f"python scripts/tianshou_anchor.py: {exc}", file=sys.stderr)
        return 1
    print(out.getvalue(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
