"""The replay buffer: ring overwrite, reproducible uniform sampling, checkpoint state, size."""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.training.replay import ReplayBuffer


def _fill(buf, n, start=0):
    """Add transitions whose every field encodes their index i (obs = i, reward = i, ...)."""
    for i in range(start, start + n):
        buf.add(np.full(buf.obs_dim, i), np.full(buf.act_dim, -i), float(i),
                np.full(buf.obs_dim, i + 0.5), i % 3 == 0)


def test_add_stores_terminated_as_done():
    buf = ReplayBuffer(2, 1, 4)
    buf.add(np.zeros(2), np.zeros(1), 1.0, np.ones(2), True)
    buf.add(np.zeros(2), np.zeros(1), 1.0, np.ones(2), False)
    np.testing.assert_array_equal(buf.done[:2], [1.0, 0.0])
    np.testing.assert_array_equal(buf.next_obs[0], [1.0, 1.0])


def test_ring_overwrites_the_oldest_transitions():
    buf = ReplayBuffer(3, 2, capacity=5)
    _fill(buf, 7)
    assert (buf.size, buf.ptr) == (5, 2)
    # Slots 0, 1 hold transitions 5, 6; slots 2-4 still hold 2, 3, 4.
    np.testing.assert_array_equal(buf.rew, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.obs[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.act[:, 1], [-5, -6, -2, -3, -4])
    np.testing.assert_array_equal(buf.next_obs[:, 2], [5.5, 6.5, 2.5, 3.5, 4.5])
    np.testing.assert_array_equal(buf.done, [0, 1, 0, 1, 0])


def test_uniform_sampling_is_reproducible_and_rows_stay_together():
    buf = ReplayBuffer(3, 2, capacity=50)
    _fill(buf, 40)
    a = buf.sample(32, np.random.default_rng(7))
    b = buf.sample(32, np.random.default_rng(7))
    c = buf.sample(32, np.random.default_rng(8))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[2], c[2])
    s, act, r, s2, d = a
    np.testing.assert_array_equal(s[:, 0], r)  # one index per row across all fields
    np.testing.assert_array_equal(act[:, 0], -r)
    np.testing.assert_array_equal(s2[:, 0], r + 0.5)
    np.testing.assert_array_equal(d, (r % 3 == 0).astype(d.dtype))
    assert r.min() >= 0 and r.max() < 40  # never the empty slots


def test_sampling_is_uniform_over_the_filled_part():
    buf = ReplayBuffer(1, 1, capacity=100)
    _fill(buf, 10)
    rng = np.random.default_rng(0)
    r = np.concatenate([buf.sample(10, rng)[2] for _ in range(2000)])
    counts = np.bincount(r.astype(int), minlength=10)
    assert counts.size == 10
    # Each count is Binomial(20000, 0.1): std 42; 5 std is a loose but real bound.
    assert np.all(np.abs(counts - 2000) < 5 * 42), counts


def test_sampling_more_than_the_size_raises():
    buf = ReplayBuffer(3, 2, capacity=100)
    _fill(buf, 10)
    with pytest.raises(ValueError, match="cannot sample 11 transitions from a buffer holding 10"):
        buf.sample(11, np.random.default_rng(0))
    buf.sample(10, np.random.default_rng(0))


def test_capacity_must_be_positive():
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 2, 0)


@pytest.mark.parametrize("n", [3, 8])  # partly filled, and wrapped round
def test_state_load_state_round_trip(n):
    buf = ReplayBuffer(3, 2, capacity=5)
    _fill(buf, n)
    copy = ReplayBuffer(3, 2, capacity=5)
    _fill(copy, 2, start=100)  # stale contents must be replaced
    copy.load_state({k: v.copy() for k, v in buf.state().items()})
    assert (copy.size, copy.ptr) == (buf.size, buf.ptr)
    for field in ReplayBuffer.FIELDS:
        np.testing.assert_array_equal(getattr(copy, field)[:copy.size],
                                      getattr(buf, field)[:buf.size])
    _fill(buf, 3, start=50)
    _fill(copy, 3, start=50)  # both overwrite the same slots next
    for field in ReplayBuffer.FIELDS:
        np.testing.assert_array_equal(getattr(copy, field)[:copy.size],
                                      getattr(buf, field)[:buf.size])
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    np.testing.assert_array_equal(buf.sample(4, rng_a)[2], copy.sample(4, rng_b)[2])


def test_load_state_refuses_more_than_capacity():
    big = ReplayBuffer(3, 2, capacity=10)
    _fill(big, 8)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 2, capacity=5).load_state(big.state())


def test_full_size_hopper_buffer_fits_in_150_mb():
    """Table 1's 1e6 transitions of Hopper (11-d state, 3-d action) in float32."""
    buf = ReplayBuffer(11, 3, 1_000_000, np.float32)
    assert buf.nbytes == 1_000_000 * (11 + 3 + 1 + 11 + 1) * 4
    assert buf.nbytes < 150e6
