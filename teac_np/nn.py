"""Hand-written layers and multilayer perceptrons with explicit backward passes.

Every forward function returns ``(output, cache)`` and every backward function takes
``(d_output, cache)``. The cache is *returned*, never stored on a layer: one TEAC update
runs the same critic on replay actions and on policy actions, and the actor step needs the
critic's gradient with respect to its input action while its parameter gradients are
discarded (see ``derivations/mlp_backprop.md``).

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble
(twin critics are an ensemble of ``K = 2`` networks that share their input).
"""

from __future__ import annotations

import numpy as np

# --- layers -----------------------------------------------------------------------------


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


# --- parameters -------------------------------------------------------------------------


def _layer_shapes(sizes, ensemble):
    shapes = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        lead = () if ensemble is None else (ensemble,)
        b_shape = (fan_out,) if ensemble is None else (ensemble, 1, fan_out)
        shapes.append((f"W{i}", lead + (fan_in, fan_out), fan_in))
        shapes.append((f"b{i}", b_shape, fan_in))
    return shapes


class MLP:
    """A multilayer perceptron ``Linear -> act -> ... -> Linear`` with named parameters.

    All parameters live in one contiguous 1-D array ``flat``; ``params`` maps names
    (``W0, b0, W1, ...``) to views of it. Optimisers, polyak averaging, copies and
    checkpoints then act on one array. With ``ensemble=K`` every weight gets a leading axis
    of size ``K``: the members run in one batched matmul on a shared input.

    Initialisation follows PyTorch's default ``nn.Linear``: weights and biases uniform in
    ``±1/sqrt(fan_in)``, drawn from the given ``numpy.random.Generator``.
    """

    def __init__(self, sizes, rng, activation="relu", ensemble=None, dtype=np.float32):
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; choose from {list(ACTIVATIONS)}")
        self.sizes = tuple(int(s) for s in sizes)
        self.activation = activation
        self.ensemble = ensemble
        self.dtype = np.dtype(dtype)
        layout = _layer_shapes(self.sizes, ensemble)
        total = sum(int(np.prod(shape)) for _, shape, _ in layout)
        self.flat = np.empty(total, dtype=self.dtype)
        self.params = {}
        offset = 0
        for name, shape, fan_in in layout:
            size = int(np.prod(shape))
            view = self.flat[offset : offset + size].reshape(shape)
            bound = 1.0 / np.sqrt(fan_in)
            view[...] = rng.uniform(-bound, bound, size=shape)
            self.params[name] = view
            offset += size
        self.n_layers = len(self.sizes) - 1

    def forward(self, x):
        """x: (B, I) or (K, B, I) -> out: (B, O) or (K, B, O); and the cache."""
        act_fwd, _ = ACTIVATIONS[self.activation]
        caches = []
        h = x
        for i in range(self.n_layers):
            h, lin_cache = linear_forward(h, self.params[f"W{i}"], self.params[f"b{i}"])
            act_cache = None
            if i < self.n_layers - 1:
                h, act_cache = act_fwd(h)
            caches.append((lin_cache, act_cache))
        return h, caches

    def backward(self, d_out, cache, need_param_grads=True):
        """Walk the forward lines in reverse.

        Returns ``(d_x, grads)`` where ``grads`` is a dict of parameter gradients named as
        ``params`` (``None`` when ``need_param_grads`` is false: the actor step only needs
        the critic's gradient with respect to its input).
        """
        _, act_bwd = ACTIVATIONS[self.activation]
        grads = {} if need_param_grads else None
        d_h = d_out
        for i in reversed(range(self.n_layers)):
            lin_cache, act_cache = cache[i]
            if act_cache is not None:
                d_h = act_bwd(d_h, act_cache)
            d_h, d_W, d_b = linear_backward(d_h, lin_cache, need_param_grads)
            if need_param_grads:
                grads[f"W{i}"] = d_W
                grads[f"b{i}"] = d_b
        return d_h, grads

    def flatten_grads(self, grads, out=None):
        """Concatenate a gradient dict in the order of ``flat``: (P,)."""
        if out is None:
            out = np.empty_like(self.flat)
        offset = 0
        for name, p in self.params.items():
            out[offset : offset + p.size] = grads[name].reshape(-1)
            offset += p.size
        return out

    def copy_from(self, other):
        """Set this network's parameters to another's of the same layout (θ̂ ← θ)."""
        if other.flat.shape != self.flat.shape:
            raise ValueError("cannot copy parameters between networks of different layouts")
        self.flat[...] = other.flat

    def clone(self):
        """A new network with the same layout and a copy of the parameters."""
        new = MLP.__new__(MLP)
        new.sizes, new.activation, new.ensemble = self.sizes, self.activation, self.ensemble
        new.dtype, new.n_layers = self.dtype, self.n_layers
        new.flat = self.flat.copy()
        new.params = {}
        offset = 0
        for name, p in self.params.items():
            new.params[name] = new.flat[offset : offset + p.size].reshape(p.shape)
            offset += p.size
        return new

    def astype(self, dtype):
        """A clone in another floating type (float64 for gradient checks)."""
        new = self.clone()
        new.dtype = np.dtype(dtype)
        new.flat = self.flat.astype(dtype)
        offset = 0
        for name, p in self.params.items():
            new.params[name] = new.flat[offset : offset + p.size].reshape(p.shape)
            offset += p.size
        return new


def cache_rows(cache, start, stop):
    """Restrict an MLP cache to batch rows ``start:stop``.

    The actor runs once on ``s'`` and ``s`` stacked; only the ``s`` rows receive gradient,
    so the backward pass runs on those rows alone. Views only: nothing is copied.
    """
    rows = slice(start, stop)
    out = []
    for (x, W, b), act_cache in cache:
        x = x[..., rows, :]
        if act_cache is not None:
            act_cache = act_cache[..., rows, :]
        out.append(((x, W, b), act_cache))
    return out


# --- the Q network ----------------------------------------------------------------------


class TwinQ:
    """Twin critics ``Q_φ1(s, a), Q_φ2(s, a)`` as one ensemble MLP on ``[s, a]``.

    Both critics always see the same input, so their weights are stacked (``K = 2``) and
    each layer is one batched matmul. ``forward`` returns q: (2, B).
    """

    def __init__(self, obs_dim, act_dim, hidden, rng, dtype=np.float32, n_critics=2):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        sizes = (self.obs_dim + self.act_dim, *hidden, 1)
        self.net = MLP(sizes, rng, activation="relu", ensemble=n_critics, dtype=dtype)

    @property
    def params(self):
        return self.net.params

    @property
    def flat(self):
        return self.net.flat

    def forward(self, s, a):
        """s: (B, obs_dim), a: (B, act_dim) -> q: (2, B), cache."""
        x = np.concatenate([s, a], axis=-1)  # (B, obs_dim + act_dim)
        out, cache = self.net.forward(x)  # (2, B, 1)
        return out[..., 0], cache

    def backward(self, d_q, cache, need_param_grads=True):
        """d_q: (2, B). Returns ``(d_s, d_a, grads)``; d_a: (B, act_dim)."""
        d_x, grads = self.net.backward(d_q[..., None], cache, need_param_grads)
        return d_x[:, : self.obs_dim], d_x[:, self.obs_dim :], grads

    def clone(self):
        new = TwinQ.__new__(TwinQ)
        new.obs_dim, new.act_dim = self.obs_dim, self.act_dim
        new.net = self.net.clone()
        return new

    def astype(self, dtype):
        new = self.clone()
        new.net = self.net.astype(dtype)
        return new
