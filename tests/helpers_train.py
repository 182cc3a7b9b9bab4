"""Tiny real-MuJoCo runs shared by the training, checkpoint and command-line tests.

A tiny run is Hopper-v5 with 32x32 networks: 600 steps, updates from step 200 in blocks of
50, an evaluation every 300 steps. It takes well under a second, yet walks every branch of
the loop (random actions, policy actions, update blocks, evaluations, episode resets).
"""

from __future__ import annotations

import csv

import numpy as np

from teac_np.training.config import make_config
from teac_np.training.loop import LOOP_FLOATS, Trainer

TINY = dict(total_steps=600, start_steps=200, update_after=200, update_every=50,
            eval_every=300, eval_episodes=1, hidden=(32, 32), batch_size=32,
            buffer_size=5000, max_episode_steps=200)

TINY_FLAGS = ["--steps", "600", "--start-steps", "200", "--update-after", "200",
              "--update-every", "50", "--eval-every", "300", "--eval-episodes", "1",
              "--hidden", "32", "32", "--batch-size", "32", "--buffer-size", "5000",
              "--max-episode-steps", "200", "--no-progress"]


def tiny_config(variant="paper", **overrides):
    """The tiny Hopper config, with ``overrides`` on top."""
    return make_config(variant, **{**TINY, **overrides})


def run_tiny(out_dir, **overrides):
    """Train a tiny run into ``out_dir`` and return its Trainer."""
    return Trainer(tiny_config(**overrides), out_dir).run(progress=False)


def progress_rows(run_dir):
    """``progress.csv`` as a list of dicts of strings, in file order."""
    with open(run_dir / "progress.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def progress_numbers(run_dir):
    """Every number of ``progress.csv`` except ``wall_time``, as a (rows, columns) array."""
    rows = progress_rows(run_dir)
    keys = [k for k in rows[0] if k != "wall_time"]
    return np.array([[float(r[k]) for k in keys] for r in rows])


def full_state(trainer):
    """Everything a checkpoint holds for ``trainer`` (agent, buffer, loop, generators)."""
    return trainer._state()


def assert_same_state(a, b):
    """Two trainers' states are bit-identical, wall clock aside.

    Covers the actor, old actor, critics, targets, Adam moments and step counts, α and β,
    the buffer, the loop counters, every generator and the simulator state.
    """
    sa, sb = full_state(a), full_state(b)
    assert sorted(sa) == sorted(sb)
    for key in sa:
        x, y = sa[key], sb[key]
        if key == "loop.floats":  # all but the wall clock
            kept = [i for i, name in enumerate(LOOP_FLOATS) if name != "elapsed"]
            x, y = x[kept], y[kept]
        assert x.dtype == y.dtype, key
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f"{key} differs"
