"""What a PPO run logs: one ``progress.csv`` row per evaluation.

Columns besides the evaluation's (step, wall time, return mean and std, the mean of the
last 10 training episodes, gradient steps so far), the last update's means over its
minibatches and epochs:

- ``policy_loss``, ``value_loss``, ``entropy``, ``loss``: Eq. 7's clipped surrogate (as a
  loss), Eq. 9's value loss and entropy, and their weighted sum;
- ``clip_fraction``: the fraction of samples with |r − 1| > ε;
- ``approx_kl``: mean((r − 1) − log r), the KL estimate against the rollout's policy that
  SB3 and CleanRL log;
- ``epoch_kl``, ``epoch_kl_max``: the exact KL(π_before ‖ π_after) of each epoch (mean over
  the rollout's states), averaged over the epochs and their largest;
- ``explained_variance``: 1 − Var(R − V)/Var(R) of the rollout's values before the update;
- ``log_std_mean``: the policy's mean log-std; ``lr``: the learning rate; ``grad_norm``: the
  global gradient norm before clipping.
"""

from __future__ import annotations

import csv

PPO_COLUMNS = ("step", "wall_time", "eval_return_mean", "eval_return_std",
               "train_return_recent", "updates", "policy_loss", "value_loss", "entropy",
               "loss", "clip_fraction", "approx_kl", "epoch_kl", "epoch_kl_max",
               "explained_variance", "log_std_mean", "lr", "grad_norm")
UPDATE_KEYS = PPO_COLUMNS[6:]


def append_row(path, row):
    """Append one row to ``progress.csv``, with the header first if the file is new."""
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=PPO_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)
