"""Layers, MLPs and the twin critics: backward passes against centred differences (float64).

See ``derivations/mlp_backprop.md``. Every check asserts a max relative error below 1e-6;
ReLU pre-activations are kept at least 1e-2 from zero (``tests/conftest.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_grad import check_all as _check_all

from teac_np.checks.gradcheck import assert_grad, check_grad, vjp_check
from teac_np.core import layers, nn
from teac_np.core.workspace import Workspace

F64 = np.float64


# --- MLPs -------------------------------------------------------------------------------


def _mlp_check(net, x, g, tag, margin_of):
    assert margin_of(net, x) > 1e-2  # no hidden unit near a ReLU kink

    def f():
        return np.sum(net.forward(x)[0] * g)

    cache = net.forward(x)[1]
    d_x, grads = net.input_grad(g, cache), net.named(net.param_grad(g, cache))
    _check_all(tag, f, {"input": x, **net.params}, {"input": d_x, **grads})


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_mlp_backward_plain(activation, safe_input, margin_of):
    rng = np.random.default_rng(3)
    net = nn.MLP((4, 6, 5, 3), rng, activation=activation, dtype=F64)
    x = safe_input(net, rng, (5, 4))
    _mlp_check(net, x, rng.standard_normal((5, 3)), f"mlp[{activation}]", margin_of)


def test_mlp_backward_ensemble_shared_input(safe_input, margin_of):
    rng = np.random.default_rng(4)
    net = nn.MLP((4, 6, 5, 3), rng, ensemble=2, dtype=F64)
    x = safe_input(net, rng, (5, 4))  # (B, I), shared by both members
    _mlp_check(net, x, rng.standard_normal((2, 5, 3)), "ensemble mlp", margin_of)


def test_mlp_backward_ensemble_per_member_input(safe_input, margin_of):
    rng = np.random.default_rng(5)
    net = nn.MLP((4, 6, 5, 3), rng, ensemble=2, dtype=F64)
    x = safe_input(net, rng, (2, 5, 4))  # (K, B, I)
    _mlp_check(net, x, rng.standard_normal((2, 5, 3)), "ensemble mlp (K, B, I)", margin_of)


# --- twin critics -----------------------------------------------------------------------


def _safe_state_action(q, rng, batch, safe_input):
    x = safe_input(q.net, rng, (batch, q.obs_dim + q.act_dim))
    return x[:, : q.obs_dim].copy(), x[:, q.obs_dim :].copy()


def test_twin_q_backward_d_action_and_params(safe_input):
    rng = np.random.default_rng(6)
    q = nn.TwinQ(5, 3, (7, 6), rng, dtype=F64)
    s, a = _safe_state_action(q, rng, 4, safe_input)
    g = rng.standard_normal((2, 4))

    def f():
        return np.sum(q.forward(s, a)[0] * g)

    cache = q.forward(s, a)[1]
    d_a, grads = q.action_grad(g, cache), q.net.named(q.param_grad(g, cache))
    d_s = q.net.input_grad(g[..., None], cache)[:, : q.obs_dim]
    assert d_a.shape == a.shape and d_s.shape == s.shape
    _check_all("twin Q", f, {"action": a, "state": s, **q.params},
               {"action": d_a, "state": d_s, **grads})


def test_twin_q_batching_equals_two_separate_critics(safe_input):
    rng = np.random.default_rng(7)
    obs, act, hidden = 5, 3, (7, 6)
    critics = [nn.MLP((obs + act, *hidden, 1), rng, dtype=F64) for _ in range(2)]
    q = nn.TwinQ(obs, act, hidden, np.random.default_rng(70), dtype=F64)
    assert not np.allclose(q.params["W0"][0], critics[0].params["W0"])
    for k, c in enumerate(critics):
        for name, p in c.params.items():
            q.params[name][k] = p  # b: (O,) into (1, O)
    s, a = _safe_state_action(q, rng, 6, safe_input)
    g = rng.standard_normal((2, 6))
    q_out, cache = q.forward(s, a)
    d_x, grads = q.net.input_grad(g[..., None], cache), q.net.named(q.param_grad(g, cache))
    d_s, d_a = d_x[:, :obs], q.action_grad(g, cache)
    x = np.concatenate([s, a], axis=-1)
    d_x_sum = np.zeros_like(x)
    for k, c in enumerate(critics):
        out_k, cache_k = c.forward(x)
        np.testing.assert_allclose(q_out[k], out_k[:, 0], rtol=1e-12, atol=1e-14)
        d_x_k = c.input_grad(g[k][:, None], cache_k)
        grads_k = c.named(c.param_grad(g[k][:, None], cache_k))
        d_x_sum += d_x_k
        for name, gk in grads_k.items():
            np.testing.assert_allclose(grads[name][k].reshape(gk.shape), gk, rtol=1e-12,
                                       atol=1e-14, err_msg=f"critic {k} d_{name}")
    np.testing.assert_allclose(d_a, d_x_sum[:, obs:], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d_s, d_x_sum[:, :obs], rtol=1e-12, atol=1e-14)


def test_twin_q_full_size_256x256(safe_input):
    """Full-size critics: d_action element-wise, all parameters along a random direction."""
    rng = np.random.default_rng(8)
    q = nn.TwinQ(11, 3, (256, 256), rng, dtype=F64)
    x = safe_input(q.net, rng, (8, 14), margin=1e-5)
    s, a = x[:, :11].copy(), x[:, 11:].copy()
    g = rng.standard_normal((2, 8))

    def f():
        return np.sum(q.forward(s, a)[0] * g)

    cache = q.forward(s, a)[1]
    assert_grad(check_grad("twin Q 256x256 d_action", f, a, q.action_grad(g, cache)))
    assert_grad(vjp_check("twin Q 256x256 d_params", f, q.flat, q.param_grad(g, cache), rng))


# --- cache_rows -------------------------------------------------------------------------


@pytest.mark.parametrize("ensemble", [None, 2])
def test_cache_rows_backward_equals_separate_forward(ensemble):
    """Backward on rows 0:n of a stacked forward = backward of a forward on those rows."""
    rng = np.random.default_rng(9)
    net = nn.MLP((4, 8, 7, 3), rng, ensemble=ensemble, dtype=F64)
    n = 5
    stacked = rng.standard_normal((2 * n, 4))
    lead = () if ensemble is None else (ensemble,)
    g = rng.standard_normal(lead + (n, 3))
    out_all, cache_all = net.forward(stacked)
    out_sep, cache_sep = net.forward(stacked[:n])
    np.testing.assert_allclose(out_all[..., :n, :], out_sep, rtol=1e-12, atol=1e-14)
    rows = nn.cache_rows(cache_all, slice(0, n))
    d_x_rows, d_x_sep = net.input_grad(g, rows), net.input_grad(g, cache_sep)
    assert d_x_rows.shape == (n, 4)
    np.testing.assert_allclose(d_x_rows, d_x_sep, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(net.param_grad(g, rows), net.param_grad(g, cache_sep),
                               rtol=1e-12, atol=1e-14)
    d_x_tail = net.input_grad(g, nn.cache_rows(cache_all, slice(n, 2 * n)))
    np.testing.assert_allclose(d_x_tail, net.input_grad(g, net.forward(stacked[n:])[1]),
                               rtol=1e-12, atol=1e-14)


# --- float32 ----------------------------------------------------------------------------


def _rel_max(a, b):
    return float(np.max(np.abs(a.astype(F64) - b)) / np.max(np.abs(b)))


def test_float32_forward_matches_float64_mlp():
    rng = np.random.default_rng(10)
    net = nn.MLP((11, 256, 256, 6), rng)  # float32 by default
    x = rng.standard_normal((32, 11)).astype(np.float32)
    out32, _ = net.forward(x)
    out64, _ = net.astype(F64).forward(x.astype(F64))
    assert net.flat.dtype == np.float32 and out32.dtype == np.float32
    assert _rel_max(out32, out64) < 1e-5


def test_float32_forward_matches_float64_twin_q():
    rng = np.random.default_rng(11)
    q = nn.TwinQ(11, 3, (256, 256), rng)
    s = rng.standard_normal((32, 11)).astype(np.float32)
    a = rng.uniform(-1, 1, (32, 3)).astype(np.float32)
    q32, _ = q.forward(s, a)
    q64, _ = q.astype(F64).forward(s.astype(F64), a.astype(F64))
    assert q32.dtype == np.float32 and q32.shape == (2, 32)
    assert _rel_max(q32, q64) < 1e-5


# --- initialisation and parameter storage -----------------------------------------------


@pytest.mark.parametrize("ensemble", [None, 2])
def test_init_within_fan_in_bound(ensemble):
    sizes = (11, 256, 64, 3)
    net = nn.MLP(sizes, np.random.default_rng(12), ensemble=ensemble)
    for i, fan_in in enumerate(sizes[:-1]):
        bound = 1.0 / np.sqrt(fan_in)
        for name in (f"W{i}", f"b{i}"):
            p = net.params[name]
            assert np.all(np.abs(p) <= bound), name
        W = net.params[f"W{i}"]
        assert np.max(np.abs(W)) > 0.9 * bound  # the whole range is used, not a sliver
        assert abs(float(np.mean(W))) < 0.1 * bound
    if ensemble:
        assert not np.allclose(net.params["W0"][0], net.params["W0"][1])


def test_init_same_seed_same_weights_different_seeds_differ():
    def build(seed):
        return nn.MLP((5, 16, 16, 2), np.random.default_rng(seed)).flat

    np.testing.assert_array_equal(build(3), build(3))
    assert not np.allclose(build(3), build(4))
    q_a = nn.TwinQ(5, 2, (16, 16), np.random.default_rng(3)).flat
    q_b = nn.TwinQ(5, 2, (16, 16), np.random.default_rng(3)).flat
    np.testing.assert_array_equal(q_a, q_b)
    assert not np.allclose(q_a, nn.TwinQ(5, 2, (16, 16), np.random.default_rng(4)).flat)


def test_params_are_views_of_flat_and_copies_are_independent():
    rng = np.random.default_rng(13)
    net = nn.MLP((3, 4, 2), rng, ensemble=2, dtype=F64)
    assert net.flat.size == sum(p.size for p in net.params.values())
    net.flat[...] = 0.5
    assert all(np.all(p == 0.5) for p in net.params.values())
    twin, wide = net.clone(), net.astype(np.float32)
    net.params["W1"][...] = -1.0
    assert np.all(twin.params["W1"] == 0.5) and np.all(wide.params["W1"] == 0.5)
    twin.copy_from(net)
    np.testing.assert_array_equal(twin.flat, net.flat)
    with pytest.raises(ValueError, match="different layouts"):
        twin.copy_from(nn.MLP((3, 5, 2), rng))


@pytest.mark.parametrize("ensemble", [None, 2])
def test_each_layer_is_one_block_with_its_bias_as_the_last_row(ensemble):
    rng = np.random.default_rng(14)
    net = nn.MLP((3, 4, 5, 2), rng, ensemble=ensemble, dtype=F64)
    for i, block in enumerate(net.blocks):  # [W_i; b_i], (K, I + 1, O), inside flat
        assert np.shares_memory(block, net.flat) and block.flags.c_contiguous
        np.testing.assert_array_equal(block[..., :-1, :], net.params[f"W{i}"])
        np.testing.assert_array_equal(block[..., -1:, :], net.params[f"b{i}"].reshape(
            block.shape[:-2] + (1, -1)))
    assert all(np.shares_memory(v, net.flat) for v in net.named(net.flat).values())
    x = rng.standard_normal((6, 3))
    out, cache = net.forward(x)
    h = x  # the same network from the layer functions, with separate bias adds
    for i in range(net.n_layers):
        h = layers.linear_forward(h, net.params[f"W{i}"], net.params[f"b{i}"])[0]
        h = h if i == net.n_layers - 1 else layers.relu_forward(h)[0]
    np.testing.assert_allclose(out, h, rtol=1e-13, atol=1e-13)
    for (x1, _, _, _), _ in cache:  # every layer's input ends in its ones column
        np.testing.assert_array_equal(x1[..., -1], 1.0)


def test_unknown_activation_raises():
    with pytest.raises(ValueError, match="unknown activation"):
        nn.MLP((2, 3, 1), np.random.default_rng(0), activation="gelu")


# --- the fast paths agree with the reference path ---------------------------------------


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_forward_backward_leave_inputs_and_cache_intact(activation):
    """In-place work inside forward/backward never touches x, d_out or a reused cache."""
    rng = np.random.default_rng(14)
    net = nn.MLP((4, 8, 7, 3), rng, activation=activation, ensemble=2, dtype=F64)
    x, g = rng.standard_normal((5, 4)), rng.standard_normal((2, 5, 3))
    x0, g0 = x.copy(), g.copy()
    out, cache = net.forward(x)
    out0 = out.copy()
    first = net.input_grad(g, cache), net.param_grad(g, cache)
    second = net.input_grad(g, cache), net.param_grad(g, cache)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(g, g0)
    np.testing.assert_array_equal(out, out0)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_twin_q_predict_and_workspace_match_forward():
    """predict (no cache) and a reused Workspace give the numbers of a fresh forward."""
    rng = np.random.default_rng(15)
    q = nn.TwinQ(5, 3, (16, 16), rng, dtype=F64)
    s, a, g = rng.standard_normal((6, 5)), rng.standard_normal((6, 3)), rng.standard_normal((2, 6))
    q_out, cache = q.forward(s, a)
    np.testing.assert_array_equal(q.predict(s, a), q_out)
    work = Workspace()
    for _ in range(2):
        q_w, cache_w = q.forward(s, a, work)
        np.testing.assert_array_equal(q_w, q_out)
        out = np.empty_like(q.flat)
        assert q.param_grad(g, cache_w, out=out, work=work) is out
        np.testing.assert_array_equal(out, q.param_grad(g, cache))
        np.testing.assert_array_equal(q.action_grad(g, cache_w, work), q.action_grad(g, cache))
