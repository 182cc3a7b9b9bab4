"""The layer functions (Linear, ReLU, Tanh): backward passes against centred differences
(float64), and the networks' [W; b] path of the linear layer against the plain one.

See ``derivations/mlp_backprop.md``. Every check asserts a max relative error below 1e-6.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_grad import check_all as _check_all

from teac_np.checks.gradcheck import assert_grad, check_grad
from teac_np.core import layers

# --- layers -----------------------------------------------------------------------------


def test_linear_backward_plain():
    rng = np.random.default_rng(0)
    x, W, b = rng.standard_normal((4, 3)), rng.standard_normal((3, 5)), rng.standard_normal(5)
    g = rng.standard_normal((4, 5))

    def f():
        return np.sum(layers.linear_forward(x, W, b)[0] * g)

    d_x, d_W, d_b = layers.linear_backward(g, layers.linear_forward(x, W, b)[1])
    _check_all("linear", f, {"x": x, "W": W, "b": b}, {"x": d_x, "W": d_W, "b": d_b})
    no_params = layers.linear_backward(g, layers.linear_forward(x, W, b)[1], need_param_grads=False)
    np.testing.assert_array_equal(no_params[0], d_x)
    assert no_params[1] is None and no_params[2] is None


def test_linear_backward_ensemble_shared_input_sums_d_x():
    """A 2-D input broadcast against K = 2 stacked weights: d_x is the sum over members."""
    rng = np.random.default_rng(1)
    x = rng.standard_normal((4, 3))
    W, b = rng.standard_normal((2, 3, 5)), rng.standard_normal((2, 1, 5))
    g = rng.standard_normal((2, 4, 5))

    def f():
        return np.sum(layers.linear_forward(x, W, b)[0] * g)

    d_x, d_W, d_b = layers.linear_backward(g, layers.linear_forward(x, W, b)[1])
    assert d_x.shape == x.shape and d_W.shape == W.shape and d_b.shape == b.shape
    _check_all("ensemble linear", f, {"x": x, "W": W, "b": b}, {"x": d_x, "W": d_W, "b": d_b})
    np.testing.assert_allclose(d_x, g[0] @ W[0].T + g[1] @ W[1].T, rtol=1e-12)


@pytest.mark.parametrize("ensemble", [None, 2])
def test_linear_with_the_bias_row_block_is_the_same_layer(ensemble):
    """[x, 1] @ [W; b] with its backward (the networks' path) = x @ W + b with its own."""
    rng = np.random.default_rng(16)
    lead = () if ensemble is None else (ensemble,)
    wb = rng.standard_normal(lead + (4, 5))  # [W; b] for I = 3, O = 5
    W, b = wb[..., :3, :], (wb[3] if ensemble is None else wb[:, 3:, :])
    x = rng.standard_normal((6, 3))
    x1 = np.concatenate([x, np.ones((6, 1))], axis=-1)
    g = rng.standard_normal(lead + (6, 5))
    out, cache = layers.linear_forward(x, W, b)
    out_wb, cache_wb = layers.linear_forward(x1, W, b, wb=wb)
    np.testing.assert_allclose(out_wb, out, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(layers.linear_forward(x1, W, b, wb=wb, add_bias=True)[0], out)
    d_x, d_W, d_b = layers.linear_backward(g, cache)
    d_x1, d_W1, d_b1 = layers.linear_backward(g, cache_wb)
    assert d_x1.shape == (6, 4)  # the gradient of [x, 1]; its last column is dropped
    np.testing.assert_allclose(d_x1[:, :3], d_x, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(d_W1, d_W)
    np.testing.assert_array_equal(d_b1, d_b)
    cols = layers.linear_backward(g, cache_wb, need_param_grads=False, input_cols=slice(1, 3))
    np.testing.assert_allclose(cols[0], d_x[:, 1:3], rtol=1e-12, atol=1e-12)
    assert cols[1] is None and cols[2] is None
    out_W, out_b = np.empty_like(W), np.empty_like(b)
    skipped = layers.linear_backward(g, cache_wb, input_cols=None, out=(None, out_W, out_b))
    assert skipped[0] is None and skipped[1] is out_W and skipped[2] is out_b
    np.testing.assert_array_equal(out_W, d_W)
    np.testing.assert_array_equal(out_b, d_b)


@pytest.mark.parametrize("name", ["relu", "tanh"])
def test_activation_backward(name):
    rng = np.random.default_rng(2)
    fwd, bwd = layers.ACTIVATIONS[name]
    x = rng.uniform(0.1, 2.0, (4, 5)) * rng.choice([-1.0, 1.0], (4, 5))  # no kink at 0
    g = rng.standard_normal((4, 5))

    def f():
        return np.sum(fwd(x)[0] * g)

    assert_grad(check_grad(f"{name} d_x", f, x, bwd(g, fwd(x)[1])))
