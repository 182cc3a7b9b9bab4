"""Adam with bias correction (the optimiser of Eq. 42 and Eq. 46) and polyak averaging (Eq. 43).

See ``derivations/adam_polyak.md``.
"""

from __future__ import annotations

import io
import math
import re

import numpy as np
import pytest

from teac_np.core.optim import Adam, polyak_update


def test_eq46_adam_three_steps_by_hand():
    """lr = 0.1, β1 = 0.9, β2 = 0.999, ε = 1e-8 on θ0 = (1, −1); every number by hand."""
    theta = np.array([1.0, -1.0])
    opt = Adam(theta, lr=0.1, betas=(0.9, 0.999), eps=1e-8)
    eps = 1e-8

    # step 1, g = (1, −2)
    opt.step(np.array([1.0, -2.0]))
    m1 = np.array([0.1, -0.2])  # 0.9·0 + 0.1·g
    v1 = np.array([0.001, 0.004])  # 0.999·0 + 0.001·g²
    # m̂ = m1 / (1 − 0.9) = (1, −2), v̂ = v1 / (1 − 0.999) = (1, 4): the first step is lr·sign(g)
    theta1 = np.array([1.0 - 0.1 * 1.0 / (1.0 + eps), -1.0 - 0.1 * (-2.0) / (2.0 + eps)])
    np.testing.assert_allclose(opt.m, m1, rtol=1e-12)
    np.testing.assert_allclose(opt.v, v1, rtol=1e-12)
    np.testing.assert_allclose(theta, theta1, rtol=1e-12)
    np.testing.assert_allclose(theta, [0.9, -0.9], rtol=1e-7)

    # step 2, g = (0.5, 1)
    opt.step(np.array([0.5, 1.0]))
    m2 = np.array([0.09 + 0.05, -0.18 + 0.1])  # = (0.14, −0.08)
    v2 = np.array([0.000999 + 0.00025, 0.003996 + 0.001])  # = (0.001249, 0.004996)
    bias1, bias2 = 1.0 - 0.81, 1.0 - 0.998001  # 1 − 0.9², 1 − 0.999²
    step2 = np.array([0.1 * (0.14 / bias1) / (math.sqrt(0.001249 / bias2) + eps),
                      0.1 * (-0.08 / bias1) / (math.sqrt(0.004996 / bias2) + eps)])
    theta2 = theta1 - step2
    np.testing.assert_allclose(opt.m, m2, rtol=1e-12)
    np.testing.assert_allclose(opt.v, v2, rtol=1e-12)
    np.testing.assert_allclose(theta, theta2, rtol=1e-12)
    np.testing.assert_allclose(step2, [0.0932180, -0.0266337], rtol=1e-5)

    # step 3, g = (−1, 2)
    opt.step(np.array([-1.0, 2.0]))
    m3 = np.array([0.126 - 0.1, -0.072 + 0.2])  # = (0.026, 0.128)
    v3 = np.array([0.001247751 + 0.001, 0.004991004 + 0.004])  # = (0.002247751, 0.008991004)
    bias1, bias2 = 1.0 - 0.729, 1.0 - 0.997002999  # 1 − 0.9³, 1 − 0.999³
    step3 = np.array([0.1 * (0.026 / bias1) / (math.sqrt(0.002247751 / bias2) + eps),
                      0.1 * (0.128 / bias1) / (math.sqrt(0.008991004 / bias2) + eps)])
    np.testing.assert_allclose(opt.m, m3, rtol=1e-12)
    np.testing.assert_allclose(opt.v, v3, rtol=1e-12)
    np.testing.assert_allclose(theta, theta2 - step3, rtol=1e-12)
    np.testing.assert_allclose(step3, [0.0110783, 0.0272697], rtol=1e-5)
    assert opt.t == 3


def test_adam_zero_gradient_from_rest_does_not_move():
    theta = np.array([0.3, -0.7, 2.0])
    opt = Adam(theta, lr=1e-3)
    opt.step(np.zeros(3))
    np.testing.assert_array_equal(theta, [0.3, -0.7, 2.0])


def _grads(seed, n, size):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal(size) for _ in range(n)]


def test_adam_state_round_trip_continues_identically():
    """Checkpoint (θ, m, v, t) through np.savez, restore into a new Adam, continue: equal."""
    theta = np.random.default_rng(50).standard_normal(7)
    opt = Adam(theta, lr=1e-2)
    for g in _grads(51, 3, 7):
        opt.step(g)
    buf = io.BytesIO()
    np.savez(buf, theta=theta, **opt.state())
    buf.seek(0)
    saved = dict(np.load(buf))

    theta_b = saved.pop("theta").copy()
    opt_b = Adam(theta_b, lr=1e-2)
    opt_b.load_state(saved)
    assert opt_b.t == 3 and isinstance(opt_b.t, int)
    for g in _grads(52, 4, 7):
        opt.step(g)
        opt_b.step(g)
    np.testing.assert_array_equal(theta_b, theta)
    np.testing.assert_array_equal(opt_b.m, opt.m)
    np.testing.assert_array_equal(opt_b.v, opt.v)
    assert opt_b.t == opt.t == 7


def test_adam_state_restore_without_t_would_differ():
    """The step counter matters: a restore that forgot t (bias correction) diverges."""
    theta = np.random.default_rng(53).standard_normal(4)
    opt = Adam(theta, lr=1e-2)
    for g in _grads(54, 2, 4):
        opt.step(g)
    state = {k: np.array(v, copy=True) for k, v in opt.state().items()}
    theta_b = theta.copy()
    opt_b = Adam(theta_b, lr=1e-2)
    opt_b.load_state({**state, "t": np.array(0)})
    g = _grads(55, 1, 4)[0]
    opt.step(g)
    opt_b.step(g)
    assert not np.allclose(theta_b, theta)


@pytest.mark.parametrize("change, words", [
    ({"t": np.array(-1)}, "t must be a whole number >= 0"),
    ({"t": np.array(3.0)}, "t must be a whole number >= 0"),
    ({"t": np.array([3])}, "t must be a whole number >= 0"),
    ({"m": np.full(4, np.nan)}, "m must be finite with shape (4,)"),
    ({"v": np.ones(5)}, "v must be finite with shape (4,)"),
    ({"v": np.array([1.0, -1e-12, 0.0, 1.0])}, "v must be >= 0"),
])
def test_adam_load_state_refuses_a_state_no_run_reaches_and_changes_nothing(change, words):
    """t = -1 would make the next step divide by 1 − β1⁰ = 0; v < 0 would take a root of a
    negative mean of squares."""
    opt = Adam(np.zeros(4), lr=1e-2)
    opt.step(np.arange(4.0))
    before = {k: np.array(v, copy=True) for k, v in opt.state().items()}
    with pytest.raises(ValueError, match=re.escape(words)):
        opt.load_state({**before, **change})
    after = opt.state()
    assert all(np.array_equal(before[k], after[k]) for k in before)
    opt.load_state(before)  # control: the state it came from loads
    opt.step(np.ones(4))
    assert opt.t == 2 and np.isfinite(opt.params).all()


@pytest.mark.parametrize("lr", [0.0, -1e-3, float("nan")])
def test_adam_invalid_lr_raises(lr):
    with pytest.raises(ValueError, match="learning rate"):
        Adam(np.zeros(2), lr=lr)


def test_eq43_polyak_update():
    """φ̄ ← κ φ + (1 − κ) φ̄, in place on the target array."""
    rng = np.random.default_rng(56)
    target, source = rng.standard_normal(10), rng.standard_normal(10)
    expected = 0.005 * source + 0.995 * target
    view = target[:]  # parameter views of a flat array must see the update
    out = polyak_update(target, source, 0.005)
    assert out is target
    np.testing.assert_allclose(view, expected, rtol=1e-13)
    copy_all = target.copy()
    polyak_update(copy_all, source, 1.0)
    np.testing.assert_array_equal(copy_all, source)
    keep = target.copy()
    polyak_update(keep, source, 0.0)
    np.testing.assert_array_equal(keep, target)


def test_eq43_polyak_converges_geometrically_to_a_fixed_source():
    target, source = np.zeros(3), np.array([1.0, -2.0, 0.5])
    for _ in range(100):
        polyak_update(target, source, 0.05)
    np.testing.assert_allclose(target, (1.0 - 0.95**100) * source, rtol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_eq46_adam_flush_zeroes_only_subnormal_moments(dtype):
    """Every ``flush_every`` steps, moments below the smallest normal float become 0, and
    no other: entries that land at 1.5 and 0.5 times that float after the decay (and the
    ordinary ones) pin the threshold within a factor of 3, so one far above the subnormal
    range would zero moments that still move the parameters."""
    tiny, k = float(np.finfo(dtype).tiny), Adam.flush_every
    m0 = np.array([1.5 * tiny / 0.9**k, 0.5 * tiny / 0.9**k, 1e-20, 0.3], dtype=dtype)
    v0 = np.array([1.5 * tiny / 0.999**k, 0.5 * tiny / 0.999**k, 1e-20, 0.2], dtype=dtype)
    opt = Adam(np.zeros(4, dtype=dtype), lr=1e-3)
    opt.m[...], opt.v[...] = m0, v0
    m_plain, v_plain = m0.copy(), v0.copy()
    for _ in range(k):  # zero gradients: the moments only decay
        opt.step(np.zeros(4, dtype=dtype))
        m_plain *= dtype(0.9)
        v_plain *= dtype(0.999)
    assert opt.t == k
    np.testing.assert_array_equal(opt.m[[1]], 0.0)
    np.testing.assert_array_equal(opt.v[[1]], 0.0)
    keep = [0, 2, 3]
    np.testing.assert_allclose(opt.m[keep], m_plain[keep], rtol=1e-5)
    np.testing.assert_allclose(opt.v[keep], v_plain[keep], rtol=1e-5)
    assert np.all(opt.m[keep] > 0) and np.all(opt.v[keep] > 0)
