"""Hand-written layers and multilayer perceptrons with explicit backward passes.

Every forward function returns ``(output, cache)`` and every backward function takes
``(d_output, cache)``. The cache is *returned*, never stored on a layer: one TEAC update
runs the same critic on replay actions and on policy actions, and the actor step needs the
critic's gradient with respect to its input action while its parameter gradients are
discarded (see ``derivations/mlp_backprop.md``).

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble
(twin critics are an ensemble of ``K = 2`` networks that share their input).

The layer functions are pure and written for reading. The MLP methods do the same
arithmetic faster: they overwrite only arrays they allocated (ReLU in place, gradients
written straight into a flat buffer), skip what the caller does not need, and, given a
:class:`teac_np.workspace.Workspace`, reuse its arrays between calls instead of allocating new ones.
"""

from __future__ import annotations

import numpy as np

from .workspace import FRESH, ones, param_views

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


def _relu_into(h, work, key):
    """ReLU in place on ``h``, an array the caller allocated; returns the cache, the mask as
    0/1 in h's type (float-by-float products run twice as fast here as float-by-bool)."""
    mask = np.greater(h, 0, out=work.get(key, h.shape, h.dtype))
    h *= mask  # the same numbers as h * (h > 0)
    return mask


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
        return self.forward_in(x, FRESH)

    def predict(self, x, work=FRESH):
        """The output of :meth:`forward` without a cache, for a network never differentiated."""
        return self.forward_in(x, work, keep_cache=False)[0]

    def forward_in(self, x, work, keep_cache=True):
        """:meth:`forward` with the hidden activations (and ReLU masks) kept in ``work``."""
        caches, h = [], x
        for i in range(self.n_layers):
            W, b = self.params[f"W{i}"], self.params[f"b{i}"]
            out = None  # a hidden layer's x @ W + b goes into the workspace
            if i < self.n_layers - 1:
                lead = W.shape[:-2] if W.ndim > h.ndim else h.shape[:-2]
                out = work.get(("h", i), lead + (h.shape[-2], W.shape[-1]), np.result_type(h, W))
            h_in, h = h, np.matmul(h, W, out=out)
            h += b
            act_cache = None  # after the activation, h holds its output
            if i == self.n_layers - 1:
                pass
            elif self.activation == "tanh":
                act_cache = np.tanh(h, out=h)
            elif keep_cache:
                act_cache = _relu_into(h, work, ("mask", i))
            else:
                np.maximum(h, 0, out=h)
            if keep_cache:
                caches.append(((h_in, W, b), act_cache))
        return h, caches

    def backward(self, d_out, cache, need_param_grads=True):
        """Walk the forward lines in reverse.

        Returns ``(d_x, grads)`` where ``grads`` is a dict of parameter gradients named as
        ``params`` (``None`` when ``need_param_grads`` is false: the actor step only needs
        the critic's gradient with respect to its input).
        """
        grad = None
        if need_param_grads:
            grad = np.empty(self.flat.shape, np.result_type(self.flat, d_out, cache[0][0][0]))
        d_x = self.backward_into(d_out, cache, grad)
        return d_x, (None if grad is None else param_views(grad, self.params))

    def backward_into(self, d_out, cache, grad=None, input_cols=slice(None), work=FRESH):
        """:meth:`backward` writing the parameter gradients into ``grad`` (the layout of
        ``flat``; ``None``: not computed) and returning the gradient of the input columns
        ``input_cols`` only (``None``: not computed, which skips the first layer's d_x).
        """
        _, act_bwd = ACTIVATIONS[self.activation]
        views = None if grad is None else work.views(grad, self.params)
        row = ones(d_out.shape[-2], d_out.dtype)[None, :]  # batch sums by BLAS: (1, B)
        d_h = d_out
        for i in reversed(range(self.n_layers)):
            (x, W, _), act_cache = cache[i]
            if act_cache is not None and self.activation == "relu":
                d_h *= act_cache  # never the output layer: d_h is an array of this loop
            elif act_cache is not None:
                d_h = act_bwd(d_h, act_cache)
            if views is not None:
                np.matmul(x.swapaxes(-1, -2), d_h, out=views[f"W{i}"])  # (K, I, O)
                d_b = views[f"b{i}"]  # Σ_batch d_h = (1, B) @ (B, O)
                np.matmul(row, d_h, out=d_b.reshape(d_h.shape[:-2] + (1, d_b.shape[-1])))
            if i == 0:
                break
            d_h = _d_input(d_h, W, work.get(("d", i), d_h.shape[:-1] + W.shape[-2:-1],
                                              np.result_type(d_h, W)))
        if input_cols is None:
            return None
        d_x = _d_input(d_h, W[..., input_cols, :], None)
        return d_x.sum(axis=0) if d_x.ndim > x.ndim else d_x  # a shared input: Σ members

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
        new.params = param_views(new.flat, self.params)
        return new

    def astype(self, dtype):
        """A clone in another floating type (float64 for gradient checks)."""
        new = self.clone()
        new.dtype = np.dtype(dtype)
        new.flat = self.flat.astype(dtype)
        new.params = param_views(new.flat, self.params)
        return new


def _d_input(d_out, W, out):
    """d_x = d_out @ Wᵀ. A width-1 layer (the critics' head) makes it an outer product, which
    a broadcast multiply computes exactly, and faster than a matmul of inner size 1."""
    W_t = W.swapaxes(-1, -2)  # (K, O, I)
    return np.multiply(d_out, W_t, out=out) if W.shape[-1] == 1 else np.matmul(d_out, W_t, out=out)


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
        return self.forward_in(s, a, FRESH)

    def forward_in(self, s, a, work):
        """:meth:`forward` with the hidden activations kept in ``work``."""
        x = np.concatenate([s, a], axis=-1)  # (B, obs_dim + act_dim)
        out, cache = self.net.forward_in(x, work)  # (2, B, 1)
        return out[..., 0], cache

    def predict(self, s, a, work=FRESH):
        """q: (2, B) as :meth:`forward` gives it, without a cache (the target critics)."""
        return self.net.predict(np.concatenate([s, a], axis=-1), work)[..., 0]

    def backward(self, d_q, cache, need_param_grads=True):
        """d_q: (2, B). Returns ``(d_s, d_a, grads)``; d_a: (B, act_dim)."""
        d_x, grads = self.net.backward(d_q[..., None], cache, need_param_grads)
        return d_x[:, : self.obs_dim], d_x[:, self.obs_dim :], grads

    def grads_into(self, d_q, cache, grad, work=FRESH):
        """The parameter gradients of :meth:`backward`, written into ``grad`` (flat layout)."""
        self.net.backward_into(d_q[..., None], cache, grad, None, work)
        return grad

    def action_grad(self, d_q, cache, work=FRESH):
        """d_a: (B, act_dim) of :meth:`backward`, without parameter gradients or d_s."""
        return self.net.backward_into(d_q[..., None], cache, None, slice(self.obs_dim, None),
                                      work)

    def clone(self):
        new = TwinQ.__new__(TwinQ)
        new.obs_dim, new.act_dim = self.obs_dim, self.act_dim
        new.net = self.net.clone()
        return new

    def astype(self, dtype):
        new = self.clone()
        new.net = self.net.astype(dtype)
        return new
