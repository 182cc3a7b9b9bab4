"""Hand-written layers with explicit backward passes: pure functions, written for reading.

Every forward function returns ``(output, cache)`` and every backward function takes
``(d_output, cache)``. The cache is *returned*, never stored on a layer: one TEAC update
runs the same critic on replay actions and on policy actions, and the actor step needs the
critic's gradient with respect to its input action while its parameter gradients are
discarded (see ``derivations/mlp_backprop.md``). ``teac_np.core.nn`` builds networks from them.

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble.
"""

from __future__ import annotations

import numpy as np


def linear_forward(x, W, b):
    """Affine map ``out = x @ W + b``.

    x: (B, I) or (K, B, I); W: (I, O) or (K, I, O); b: (O,) or (K, 1, O).
    Returns out: (B, O) or (K, B, O), and the cache ``(x, W, b)``.
    """
    out = x @ W
    out += b
    return out, (x, W, b)


def linear_backward(d_out, cache, need_param_grads=True):
    """Backward of :func:`linear_forward`.

    d_out: same shape as the forward output. Returns ``(d_x, d_W, d_b)`` with the shapes of
    ``x``, ``W`` and ``b``; ``d_W`` and ``d_b`` are ``None`` when ``need_param_grads`` is
    false. When a 2-D ``x`` was broadcast against an ensemble ``W``, ``d_x`` sums the
    members' contributions, as the chain rule requires for a shared input.
    """
    x, W, b = cache
    d_x = d_out @ np.swapaxes(W, -1, -2)
    if d_x.ndim > x.ndim:
        d_x = d_x.sum(axis=0)
    if not need_param_grads:
        return d_x, None, None
    d_W = np.swapaxes(x, -1, -2) @ d_out
    d_b = d_out.sum(axis=-2).reshape(b.shape)
    return d_x, d_W, d_b


def relu_forward(x):
    """ReLU, ``max(x, 0)``. Returns out (same shape as x) and the cache (the mask x > 0)."""
    mask = x > 0
    return x * mask, mask


def relu_backward(d_out, cache):
    """Backward of ReLU: the gradient passes where the input was positive."""
    return d_out * cache


def tanh_forward(x):
    """Hyperbolic tangent. Returns out and the cache (the output itself)."""
    out = np.tanh(x)
    return out, out


def tanh_backward(d_out, cache):
    """Backward of tanh: ``d_x = d_out * (1 - tanh(x)^2)``."""
    return d_out * (1.0 - cache * cache)


ACTIVATIONS = {
    "relu": (relu_forward, relu_backward),
    "tanh": (tanh_forward, tanh_backward),
}
