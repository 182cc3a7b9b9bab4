"""Running normalisers: observations by their running mean and variance, rewards by the
running standard deviation of the discounted return (``derivations/running_normalisers.md``).

Both follow the statistics that CleanRL's wrappers and SB3's ``VecNormalize`` keep: the
count starts at 1e-4 (a prior of mean 0, variance 1 with that weight), batches are merged
by Chan et al.'s parallel rule, and ``x / sqrt(var + 1e-8)`` is clipped to ±clip. Their
state is a few arrays, saved in the checkpoint and checked on load: count in [0, 10^13],
|mean| and |G| at most 10^100, var in [0, 10^200] (what a run's count of samples, given
``total_steps`` ≤ 10^12, can reach; the count of a run is checked exactly by
``ppo.state_ranges``, with :func:`count_after`).
"""

from __future__ import annotations

import math

import numpy as np

from teac_np.training.checkpoint import check_range

PRIOR_COUNT = 1e-4
EPS = 1e-8
# Bounds on a loaded state under which no product in ``update`` can overflow: with count ≤
# 10^13, var·count ≤ 10^213 and δ² ≤ (|x| + 10^100)², far below float64's 1.8·10^308.
MAX_COUNT, MAX_MEAN, MAX_VAR = 1e13, 1e100, 1e200


def count_after(n):
    """The count after ``n`` one-sample updates from the prior, as ``update`` computes it:
    1e-4 plus 1.0, n times, each sum rounded. Within a binade [2^k, 2^(k+1)) the sums are
    exact (1 is a multiple of the spacing), so only the step into the next one rounds:
    O(log n) additions instead of n."""
    x = PRIOR_COUNT
    while n > 0:
        if x < 1.0:
            x, n = x + 1.0, n - 1
            continue
        top = 2.0 ** math.frexp(x)[1]  # the next power of two above x
        exact = min(n, math.ceil(top - x) - 1)  # x + j < top for every j ≤ exact
        x, n = x + exact, n - exact
        if n:
            x, n = x + 1.0, n - 1
    return x


class RunningMeanStd:
    """Mean, variance and count of every sample seen; shape ``shape`` per sample."""

    def __init__(self, shape=()):
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = PRIOR_COUNT

    def update(self, batch):
        """Merge a batch (N, *shape) (Chan et al., 1979): with n = count + N and δ the
        difference of the means, mean ← mean + δ N/n and
        var ← (count·var + N·var_batch + δ² count N / n) / n."""
        batch = np.asarray(batch, np.float64)
        b_count = batch.shape[0]
        if b_count == 1:  # one sample (every step): its mean and variance, exactly
            b_mean, b_var = batch[0], 0.0
        else:
            b_mean, b_var = batch.mean(axis=0), batch.var(axis=0)
        delta = b_mean - self.mean
        total = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.mean = self.mean + delta * b_count / total
        self.var = m2 / total
        self.count = total

    def state(self, prefix):
        return {f"{prefix}.mean": self.mean.copy(), f"{prefix}.var": np.array(self.var),
                f"{prefix}.count": np.array(self.count, np.float64)}

    def load_state(self, arrays, prefix, path="checkpoint"):
        """Restore, refusing a state outside :func:`check_stats` (one line naming the key)."""
        check_stats(arrays, prefix, path)
        self.mean = np.array(arrays[f"{prefix}.mean"], np.float64)
        self.var = np.array(arrays[f"{prefix}.var"], np.float64)
        self.count = float(arrays[f"{prefix}.count"])


def check_stats(arrays, prefix, path="checkpoint"):
    """A saved count in [0, 10^13], mean in ±10^100 and variance in [0, 10^200]: bounds no
    run passes, under which ``update`` cannot overflow."""
    check_range(arrays[f"{prefix}.count"], f"{prefix}.count", path, 0, MAX_COUNT,
                why="a count of samples")
    check_range(arrays[f"{prefix}.mean"], f"{prefix}.mean", path, -MAX_MEAN, MAX_MEAN,
                why="a mean the update cannot overflow on")
    check_range(arrays[f"{prefix}.var"], f"{prefix}.var", path, 0, MAX_VAR,
                why="a variance the update cannot overflow on")


class ObsNormalizer:
    """``clip((s − mean) / sqrt(var + 1e-8), ±clip)``; ``enabled`` false passes s through."""

    def __init__(self, obs_dim, clip=10.0, enabled=True):
        self.rms = RunningMeanStd((obs_dim,))
        self.clip, self.enabled = float(clip), bool(enabled)

    def __call__(self, obs):
        """Normalise with the current statistics (nothing is updated). obs: (..., S)"""
        obs = np.asarray(obs, np.float64)
        if not self.enabled:
            return obs
        return np.clip((obs - self.rms.mean) / np.sqrt(self.rms.var + EPS), -self.clip, self.clip)

    def update(self, obs):
        """Count one observation (S,), then normalise it."""
        if self.enabled:
            self.rms.update(np.asarray(obs, np.float64)[None])
        return self(obs)


class RewardScaler:
    """``r / sqrt(var(G) + 1e-8)`` clipped to ±clip, where G ← γ G + r is the running
    discounted return of the episode in progress (reset to 0 when an episode ends)."""

    def __init__(self, gamma, clip=10.0, enabled=True):
        self.rms = RunningMeanStd(())
        self.gamma, self.clip, self.enabled = float(gamma), float(clip), bool(enabled)
        self.ret = 0.0

    def __call__(self, reward, ended):
        """Count one reward (its return), scale it; ``ended``: the episode ended here."""
        if not self.enabled:
            return float(reward)
        self.ret = self.ret * self.gamma + float(reward)
        self.rms.update(np.array([self.ret]))
        scaled = float(np.clip(reward / np.sqrt(self.rms.var + EPS), -self.clip, self.clip))
        if ended:
            self.ret = 0.0
        return scaled

    def state(self, prefix):
        return {**self.rms.state(prefix), f"{prefix}.ret": np.array(self.ret, np.float64)}

    def load_state(self, arrays, prefix, path="checkpoint"):
        self.rms.load_state(arrays, prefix, path)
        self.ret = float(check_range(arrays[f"{prefix}.ret"], f"{prefix}.ret", path, -MAX_MEAN,
                                     MAX_MEAN, why="a discounted return"))
