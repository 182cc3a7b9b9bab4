"""The rliable statistics of a group's scores (Agarwal et al., NeurIPS 2021), by ``rliable``.

A score is one run's mean evaluation return over 80k–100k steps; a group's scores form rliable's
``(runs, tasks)`` matrix with one task, since every table compares groups on one environment.
rliable's *stratified* bootstrap resamples runs within each task; with one task it is the plain
bootstrap over runs (seeds), which is what it measures here: how the statistic would move with
other seeds of the same configuration on the same environment.

- the interquartile mean (IQM): the mean of the middle 50% of the scores (25% trimmed from each
  end, ``rliable.metrics.aggregate_iqm``; at 3 seeds nothing is trimmed and it is the mean);
- the mean and the IQM each with a 95% percentile interval of the stratified bootstrap;
- the probability of improvement P(X > Y): the chance that a run of group X scores above a run
  of group Y, ties counting half (the Mann–Whitney U over the product of the run counts), with
  the 95% interval of the bootstrap that resamples each group's runs independently.

The bootstrap draws ``REPS`` resamples from a fixed ``SEED``, so a table is the same every time
it is printed. At 3–5 seeds a percentile bootstrap interval covers much less than 95%
(see ``summarize.welch_interval``): read these intervals as rliable reports
them, and the Welch interval for the difference of the means.
"""

from __future__ import annotations

import contextlib

import numpy as np

REPS = 2_000
"""Bootstrap resamples per interval."""
SEED = 0
"""The seed of every bootstrap: the same scores always give the same interval."""
CONFIDENCE = 0.95


@contextlib.contextmanager
def _global_seed(seed):
    """NumPy's global generator seeded with ``seed`` for the block, and put back after it.

    rliable 1.2.0's bootstraps draw their run indices with ``np.random.choice`` (its
    ``update_indices``), not from the ``random_state`` they accept; that argument only reaches
    arch, which warns that it is deprecated. Seeding the global generator is what makes an
    interval reproducible; restoring it leaves the caller's random numbers as they were.
    """
    state = np.random.get_state()  # noqa: NPY002 -- the generator rliable draws from
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _per_multiset(func):
    """``func`` computed once per multiset of runs: the statistics here ignore the order of
    the runs, and a bootstrap of a few seeds draws the same multiset many times (3 seeds have
    10), so each distinct resample is evaluated once by rliable's function."""
    cache = {}

    def cached(*matrices):
        key = tuple(np.sort(m, axis=0).tobytes() for m in matrices)
        if key not in cache:
            cache[key] = func(*matrices)
        return cache[key]

    return cached


def _matrix(scores):
    """The finite scores as rliable's (runs, 1 task) matrix."""
    v = np.asarray(scores, dtype=float)
    return v[np.isfinite(v)].reshape(-1, 1)  # (runs, 1)


def _estimates(data, func, reps, seed):
    """``(point, low, high)`` arrays of ``func`` by rliable's stratified bootstrap."""
    from rliable import library

    with _global_seed(seed):
        points, intervals = library.get_interval_estimates(
            {"group": data}, _per_multiset(func), reps=reps,
            confidence_interval_size=CONFIDENCE)
    return np.asarray(points["group"]), intervals["group"][0], intervals["group"][1]


def mean_and_iqm(scores, reps=REPS, seed=SEED):
    """``{"mean": (point, low, high), "iqm": (point, low, high)}`` of the finite ``scores``
    (one per run), both from one bootstrap; NaN intervals below 2 runs, all NaN with none."""
    from rliable import metrics

    x = _matrix(scores)
    nan = (np.nan, np.nan, np.nan)
    if x.shape[0] == 0:
        return {"mean": nan, "iqm": nan}
    if x.shape[0] == 1:
        return {"mean": (x[0, 0], np.nan, np.nan), "iqm": (x[0, 0], np.nan, np.nan)}

    def both(m):
        return np.array([metrics.aggregate_mean(m), metrics.aggregate_iqm(m)])

    point, low, high = _estimates(x, both, reps, seed)
    return {name: (float(point[k]), float(low[k]), float(high[k]))
            for k, name in enumerate(("mean", "iqm"))}


def probability_of_improvement(scores, reference, reps=REPS, seed=SEED):
    """``(P(scores > reference), low, high)`` over the finite entries of each, with the
    bootstrap that resamples each side independently; NaN interval when a side has fewer
    than 2 runs, all NaN when a side has none."""
    from rliable import metrics

    x, y = _matrix(scores), _matrix(reference)
    if x.shape[0] == 0 or y.shape[0] == 0:
        return np.nan, np.nan, np.nan
    if min(x.shape[0], y.shape[0]) == 1:
        return float(metrics.probability_of_improvement(x, y)), np.nan, np.nan

    def improvement(a, b):
        return np.array([metrics.probability_of_improvement(a, b)])

    point, low, high = _estimates((x, y), improvement, reps, seed)
    return float(point[0]), float(low[0]), float(high[0])
