"""Tiny real sweeps: Hopper-v5 runs of a few hundred steps, made by real processes."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

TINY_BASE = """
[base]
env = "{env}"
total_steps = {steps}
start_steps = 200
update_after = 200
update_every = 50
eval_every = 300
eval_episodes = 1
hidden = [16, 16]
batch_size = 32
buffer_size = {buffer}
max_episode_steps = {episode}
"""

GRID = """
[grid]
variant = ["teac", "sac"]
seed = [0, 1]
"""


def tiny_spec_text(env="Hopper-v5", steps=600, buffer=5000, episode=200):
    """The ``[base]`` table of a tiny sweep."""
    return TINY_BASE.format(env=env, steps=steps, buffer=buffer, episode=episode)


def write_spec(directory, steps=600, extra=GRID):
    path = Path(directory) / "spec.toml"
    path.write_text(tiny_spec_text(steps=steps) + extra)
    return path


def cli(*args, **kwargs):
    """``python -m teac_np.cli ARGS`` in a real process; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "teac_np.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300, **kwargs)


def rows_without_time(run_dir):
    """progress.csv as rows of strings, without the wall_time column."""
    with open(Path(run_dir) / "progress.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]


def run_dirs(sweep_dir):
    """Run directory names (relative, '/'-joined) under a sweep, sorted."""
    root = Path(sweep_dir)
    return sorted(str(p.parent.relative_to(root)) for p in root.rglob("config.json"))
