"""What a training run shows while it runs and what it records: a tqdm bar, or plain progress
lines for a sweep's driver, the Ctrl-C flag that stops it at a step boundary, and the rows of
``progress.csv`` (one per evaluation, columns in :data:`CSV_COLUMNS`)."""

from __future__ import annotations

import csv
import signal
import time

LINE_EVERY = 1000  # environment steps between two progress lines
EXIT_STOPPED = 130  # a run stopped by Ctrl-C before its last step (the shell's code for SIGINT)

CSV_COLUMNS = ("step", "wall_time", "eval_return_mean", "eval_return_std", "train_return_recent",
               "critic_loss", "actor_loss", "alpha", "beta", "kl_estimate", "kl_exact",
               "entropy", "eta", "q_mean", "v_mean", "dual_g", "updates", "kl_over_tau",
               "kl_exact_max", "critic_loss_max")
DIAG_KEYS = ("critic_loss", "actor_loss", "alpha", "beta", "kl_estimate", "kl_exact", "entropy",
             "eta", "q_mean", "v_mean", "dual_g")
# Counted over every update since the last evaluation (not only the last block); kept in
# last_info, so a checkpoint taken between evaluations carries them and resume is exact.
INTERVAL_KEYS = ("interval_updates", "interval_kl_over_tau", "interval_kl_exact_max",
                 "interval_critic_loss_max")


def count_update(interval, info, tau):
    """Add one update, whose diagnostics are ``info``, to the ``INTERVAL_KEYS`` counts: its
    batch exact KL against τ, and its critic loss (a block's mean hides a spike of one
    update: a loss of 1e25 in one update of 50 reads as 2e23, and the block after as normal)."""
    interval["interval_updates"] += 1
    interval["interval_kl_over_tau"] += float(info["kl_exact"] > tau)
    interval["interval_kl_exact_max"] = max(interval["interval_kl_exact_max"], info["kl_exact"])
    interval["interval_critic_loss_max"] = max(interval["interval_critic_loss_max"],
                                               info["critic_loss"])


def interval_columns(info):
    """Of the updates since the last evaluation: the fraction whose batch exact
    KL(π_θ‖π_θ̂) exceeded τ (the trust region binds), the largest batch exact KL and the
    largest critic loss; then the counts in ``info`` restart."""
    n, nan = info.get("interval_updates", 0.0), float("nan")
    columns = {"kl_over_tau": info.get("interval_kl_over_tau", 0.0) / n if n else nan,
               "kl_exact_max": info.get("interval_kl_exact_max", 0.0) if n else nan,
               "critic_loss_max": info.get("interval_critic_loss_max", 0.0) if n else nan}
    info.update(dict.fromkeys(INTERVAL_KEYS, 0.0))
    return columns


def append_row(path, row):
    """Append one row to ``progress.csv``, with the header first if the file is new."""
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def install_sigint(handler):
    """Ctrl-C sets a flag checked between steps (only possible in the main thread)."""
    try:
        return signal.signal(signal.SIGINT, handler)
    except ValueError:
        return None


class ProgressLines:
    """``progress step=T total=N sps=R`` on stdout: the rate since the previous line (for a
    sweep's driver reading this run's output)."""

    def __init__(self, step):
        self.step, self.time = step, time.perf_counter()

    def report(self, step, total):
        now = time.perf_counter()
        rate = (step - self.step) / max(now - self.time, 1e-9)
        print(f"progress step={step} total={total} sps={rate:.1f}", flush=True)
        self.step, self.time = step, now


def progress_bar(enabled, total, initial):
    """A tqdm bar when ``enabled`` is True (not for "lines" or False)."""
    if not enabled or enabled == "lines":
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.05)
