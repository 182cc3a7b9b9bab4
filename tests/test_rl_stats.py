"""The rliable statistics of ``teac-np summarize`` against computations done here by hand: the IQM
as the mean of the middle half, the bootstrap intervals against the exact bootstrap
distribution (every resample enumerated), and P(better) counted pair by pair."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from teac_np.analysis import rl_stats


def exact_cdf(statistic, *groups):
    """The exact bootstrap distribution of ``statistic`` when each group's runs are resampled
    with replacement, independently: every ordered resample, each equally likely. Returns
    ``F(v) = P(stat <= v)`` and ``F(v-) = P(stat < v)``."""
    values = np.array([statistic(*resample) for resample in itertools.product(
        *(itertools.product(g, repeat=len(g)) for g in groups))])
    return (lambda v: np.mean(values <= v + 1e-12)), (lambda v: np.mean(values < v - 1e-12))


def assert_percentile_interval(low, high, at, below, tol=0.012):
    """``low`` and ``high`` are the 2.5% and 97.5% quantiles of the exact distribution, up to
    the Monte Carlo error of ``rl_stats.REPS`` resamples (±0.012 is over 3 standard errors
    at 2,000)."""
    assert below(low) <= 0.025 + tol and at(low) >= 0.025 - tol, (low, below(low), at(low))
    assert below(high) <= 0.975 + tol and at(high) >= 0.975 - tol, (high, below(high), at(high))


def middle_half_mean(x):
    x = np.sort(x)
    cut = len(x) // 4
    return x[cut:len(x) - cut].mean()


def test_iqm_of_8_scores_is_the_mean_of_the_middle_4_and_the_mean_is_the_mean():
    """Bug caught: the IQM taken as the mean or the median, or the two estimates swapped."""
    scores = [700.0, 100.0, 10_000.0, 300.0, 600.0, 200.0, 500.0, 400.0]
    est = rl_stats.mean_and_iqm(scores + [np.nan])  # a run without a score is left out
    assert est["iqm"][0] == pytest.approx((300 + 400 + 500 + 600) / 4)
    assert est["mean"][0] == pytest.approx(12_800 / 8)
    for point, low, high in est.values():
        assert 100 <= low <= point <= high <= 10_000


def test_mean_and_iqm_intervals_are_the_95_percent_bootstrap_percentiles_over_seeds():
    """Bug caught: another confidence level (90% puts F(low) near 5%), or an interval that is
    not resampling the runs."""
    scores = [0.0, 10.0, 20.0, 40.0, 80.0, 160.0]
    est = rl_stats.mean_and_iqm(scores)
    for name, statistic in (("mean", np.mean), ("iqm", middle_half_mean)):
        at, below = exact_cdf(lambda x, f=statistic: f(np.array(x)), scores)
        assert_percentile_interval(*est[name][1:], at, below)
    # two seeds: each end of the bootstrap distribution is an atom of 1/4, so [min, max]
    assert rl_stats.mean_and_iqm([900.0, 910.0])["mean"] == (905.0, 900.0, 910.0)


def test_probability_of_improvement_counts_pairs_with_ties_as_half():
    """Bug caught: the reference and the group swapped (0.375 and 0.125 below)."""
    assert rl_stats.probability_of_improvement([1, 3, 5, 7], [2, 4])[0] == 5 / 8
    assert rl_stats.probability_of_improvement([2, 3], [2, 1])[0] == 3.5 / 4  # 2 vs 2: half


def test_probability_of_improvement_of_separated_groups_is_1_and_of_identical_ones_half():
    assert rl_stats.probability_of_improvement([10, 11, 12], [1, 2, 3]) == (1.0, 1.0, 1.0)
    assert rl_stats.probability_of_improvement([1, 2, 3], [10, 11, 12]) == (0.0, 0.0, 0.0)
    p, low, high = rl_stats.probability_of_improvement([1, 2, 3], [1, 2, 3])
    assert p == 0.5 and low < 0.5 < high


def test_probability_of_improvement_interval_resamples_each_group_on_its_own():
    """Bug caught: both groups resampled with the same indices, or not at all."""
    x, y = [1.0, 3.0, 5.0, 7.0], [2.0, 4.0, 6.0]

    def improvement(a, b):
        return np.mean([(ai > bi) + 0.5 * (ai == bi) for ai in a for bi in b])

    p, low, high = rl_stats.probability_of_improvement(x, y)
    assert p == pytest.approx(improvement(x, y))
    assert_percentile_interval(low, high, *exact_cdf(improvement, x, y))


def test_too_few_seeds_give_no_interval_and_no_seeds_no_estimate():
    one = rl_stats.mean_and_iqm([np.nan, 5.0])
    assert one["iqm"][0] == 5.0 and np.isnan(one["iqm"][1:]).all()
    assert np.isnan(rl_stats.mean_and_iqm([np.nan])["mean"]).all()
    p, low, high = rl_stats.probability_of_improvement([3.0, 4.0], [2.0])
    assert p == 1.0 and np.isnan(low) and np.isnan(high)
    assert np.isnan(rl_stats.probability_of_improvement([], [1.0, 2.0])).all()


def test_the_bootstrap_is_the_same_every_time_and_leaves_numpys_global_generator_alone():
    """Bug caught: rliable's resampling left to NumPy's global generator unseeded (it ignores
    its ``random_state``), or that generator not put back."""
    scores = [3.0, 8.0, 1.0, 9.0, 4.0, 7.0, 2.0]
    np.random.seed(5)  # noqa: NPY002
    expected = np.random.random()  # noqa: NPY002
    np.random.seed(5)  # noqa: NPY002
    first = rl_stats.mean_and_iqm(scores), rl_stats.probability_of_improvement(scores, [5, 6, 0])
    assert np.random.random() == expected  # noqa: NPY002
    np.random.seed(6)  # noqa: NPY002
    again = rl_stats.mean_and_iqm(scores), rl_stats.probability_of_improvement(scores, [5, 6, 0])
    assert first == again
    other_seed = rl_stats.mean_and_iqm(scores, seed=1)
    assert other_seed["mean"][1:] != first[0]["mean"][1:]  # the seed is what fixes it
