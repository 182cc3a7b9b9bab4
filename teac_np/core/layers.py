"""Hand-written layers with explicit backward passes: pure functions, with returned caches.

Every forward function returns ``(output, cache)`` and every backward function takes
``(d_output, cache)``. The cache is *returned*, never stored on a layer: one TEAC update
runs the same critic on replay actions and on policy actions, and the actor step needs the
critic's gradient with respect to its input action while its parameter gradients are
discarded (see ``derivations/mlp_backprop.md``). ``teac_np.core.nn`` builds its networks
from these functions.

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble.
The optional arguments (``out``, ``mask``, ``wb``, ``need_cache``, ``input_cols``) are the
networks' fast path: where to write a result, and what to skip. Each is explained where it
is used, and ``derivations/performance.md`` says why.
"""

from __future__ import annotations

import numpy as np

from teac_np.core.workspace import ones


def linear_forward(x, W, b, out=None, wb=None, add_bias=False):
    """Affine map ``out = x @ W + b``.

    x: (B, I) or (K, B, I); W: (I, O) or (K, I, O); b: (O,) or (K, 1, O).
    Returns out: (B, O) or (K, B, O), and the cache ``(x, W, b, wb)``.

    With ``wb = [W; b]``, (I + 1, O) or (K, I + 1, O), of which W and b are views, ``x`` is
    ``[x, 1]``, (..., B, I + 1), the input with a column of ones; then ``out = [x, 1] @ wb``
    in one matmul, the bias being the weight row of the ones (performance.md, "The bias as
    a weight row"), unless ``add_bias`` asks for ``x @ W + b``. ``out``: write it there.
    """
    if wb is not None and not add_bias:
        return np.matmul(x, wb, out=out), (x, W, b, wb)
    out = np.matmul(x if wb is None else x[..., :-1], W, out=out)
    out += b
    return out, (x, W, b, wb)


def linear_backward(d_out, cache, need_param_grads=True, input_cols=slice(None), out=None):
    """Backward of :func:`linear_forward`: d_x = d_out Wᵀ, d_W = xᵀ d_out, d_b = Σ_batch d_out.

    d_out: same shape as the forward output. Returns ``(d_x, d_W, d_b)`` with the shapes of
    ``x``, ``W`` and ``b``. When a 2-D ``x`` was broadcast against an ensemble ``W``, d_x
    sums the members' contributions, as the chain rule requires for a shared input.

    What to skip: ``need_param_grads`` false gives ``d_W = d_b = None``; ``input_cols`` (a
    slice of x's columns) gives d_x of those columns only, and ``None`` skips d_x (a
    network's first layer, whose input gradient nobody uses). ``out``: ``(d_x, d_W, d_b)``
    arrays to write into, any of them ``None``. With ``[x, 1]`` and ``wb`` in the cache,
    d_x of all columns is the gradient of the input ``[x, 1]``, ``d_out @ wbᵀ`` of width
    I + 1 in one matmul: its last column, the ones', is for the caller to drop.
    """
    x, W, b, wb = cache
    out_x, out_W, out_b = out or (None, None, None)
    d_x = d_W = d_b = None
    if need_param_grads:
        x_in = x if wb is None else x[..., :-1]  # the ones column is no input of the layer
        d_W = np.matmul(x_in.swapaxes(-1, -2), d_out, out=out_W)  # (K, I, O)
        d_b = _batch_sum(d_out, b.shape, out_b)
    if input_cols is None:
        return d_x, d_W, d_b
    if wb is not None and input_cols == slice(None):
        d_x = _times_transpose(d_out, wb, out_x)  # (K, B, I + 1)
    else:
        d_x = _times_transpose(d_out, W[..., input_cols, :], out_x)
    if d_x.ndim > x.ndim:
        d_x = d_x.sum(axis=0)  # a shared input: Σ over members
    return d_x, d_W, d_b


def _batch_sum(d_out, shape, out=None):
    """Σ_b d_out[..., b, :] as the matmul (1, B) @ (B, O) (performance.md, "Sums by BLAS"),
    of the bias's ``shape``, (O,) or (K, 1, O); written into ``out`` if given."""
    row = ones(d_out.shape[-2], d_out.dtype)[None, :]  # (1, B)
    if out is None:
        return np.matmul(row, d_out).reshape(shape)
    np.matmul(row, d_out, out=out.reshape(d_out.shape[:-2] + (1, d_out.shape[-1])))
    return out


def _times_transpose(d_out, W, out=None):
    """d_out @ Wᵀ. For a width-1 layer (the critics' head) this is an outer product, which a
    broadcast multiply computes exactly (performance.md, "Width-1 heads")."""
    W_t = W.swapaxes(-1, -2)  # (K, O, I)
    if W.shape[-1] == 1:
        return np.multiply(d_out, W_t, out=out)
    return np.matmul(d_out, W_t, out=out)


def relu_forward(x, out=None, mask=None, need_cache=True):
    """ReLU, ``max(x, 0) = x · 1[x > 0]``. Returns out (same shape as x) and the cache, the
    mask 1[x > 0] as 0/1 in x's type.

    ``out=x`` works in place; ``mask``: an array to write the mask into. With ``need_cache``
    false (a network that is never differentiated) out is ``max(x, 0)`` and the cache None.
    """
    if not need_cache:
        return np.maximum(x, 0, out=out), None
    mask = np.greater(x, 0, out=np.empty(x.shape, x.dtype) if mask is None else mask)
    return np.multiply(x, mask, out=out), mask  # performance.md, "ReLU masks in float"


def relu_backward(d_out, cache, out=None):
    """Backward of ReLU: the gradient passes where the input was positive, d_out · mask."""
    return np.multiply(d_out, cache, out=out)


def tanh_forward(x, out=None, mask=None, need_cache=True):
    """Hyperbolic tangent. Returns out and the cache (the output itself); ``out=x`` works in
    place (``mask`` and ``need_cache`` are ReLU's and unused here)."""
    out = np.tanh(x, out=out)
    return out, out


def tanh_backward(d_out, cache, out=None):
    """Backward of tanh: ``d_x = d_out * (1 - tanh(x)^2)``."""
    return np.multiply(d_out, 1.0 - cache * cache, out=out)


ACTIVATIONS = {
    "relu": (relu_forward, relu_backward),
    "tanh": (tanh_forward, tanh_backward),
}
