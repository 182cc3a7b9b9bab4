"""Multilayer perceptrons and the twin critics, with explicit backward passes.

As for the layers of ``teac_np.core.layers``, every forward returns ``(output, cache)`` and
every backward takes ``(d_output, cache)``: the cache is *returned*, never stored, because
one TEAC update runs the same critic on replay actions and on policy actions, and needs the
critic's gradient with respect to its input action without its parameter gradients.

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble
(twin critics are an ensemble of ``K = 2`` networks that share their input).

The layer functions are pure and written for reading. The MLP methods do their arithmetic
faster: they overwrite only arrays they allocated (ReLU in place, gradients written
straight into a flat buffer), add a hidden layer's bias as the weight row of a
column of ones (``derivations/mlp_backprop.md``), skip what the caller does not need, and,
given a :class:`teac_np.core.workspace.Workspace`, reuse its arrays instead of allocating new ones.
"""

from __future__ import annotations

import numpy as np

from teac_np.core.layers import ACTIVATIONS
from teac_np.core.workspace import FRESH, ones

# --- hot-path helpers -------------------------------------------------------------------


def _relu_into(h, work, key):
    """ReLU in place on ``h``, an array the caller allocated; returns the cache, the mask as
    0/1 in h's type (float-by-float products run twice as fast here as float-by-bool)."""
    mask = np.greater(h, 0, out=work.get(key, h.shape, h.dtype))
    h *= mask  # the same numbers as h * (h > 0)
    return mask


def with_ones(x, work):
    """``[x, 1]``: x (..., B, I) with a column of ones appended, in ``work``. (..., B, I + 1)"""
    out = work.get(("x1",), x.shape[:-1] + (x.shape[-1] + 1,), x.dtype)
    out[..., :-1] = x
    out[..., -1] = 1.0
    return out


# --- parameters -------------------------------------------------------------------------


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
        self.n_layers = len(self.sizes) - 1
        self._bind(np.empty(sum(int(np.prod(s)) for s in self._block_shapes()), self.dtype))
        for i, fan_in in enumerate(self.sizes[:-1]):  # PyTorch's order: W0, b0, W1, ...
            bound = 1.0 / np.sqrt(fan_in)
            for view in (self.params[f"W{i}"], self.params[f"b{i}"]):
                view[...] = rng.uniform(-bound, bound, size=view.shape)

    def _bind(self, flat):
        """Make ``flat`` this network's parameters: ``params``, ``blocks`` and ``layers``
        (per layer ``(W_i, b_i, block_i)``, which the hot path reads by position)."""
        self.flat = flat
        self.params, self.blocks = self.layout_views(flat)
        self.layers = _per_layer(self.params, self.blocks)

    def _block_shapes(self):
        """Shape of each layer's ``[W_i; b_i]``: (I + 1, O), or (K, I + 1, O)."""
        lead = () if self.ensemble is None else (self.ensemble,)
        return [lead + (i + 1, o) for i, o in zip(self.sizes[:-1], self.sizes[1:], strict=True)]

    def layout_views(self, flat):
        """Views of a flat array laid out as ``self.flat``: ``(params, blocks)``.

        Layer i is one block ``[W_i; b_i]`` of shape (I + 1, O), or (K, I + 1, O) for an
        ensemble: the bias is the weight row of a constant input 1, so ``[x, 1] @ block``
        is ``x @ W + b`` in one matmul. ``params`` names the views ``W_i`` (the first I
        rows) and ``b_i`` (the last row: (O,), or (K, 1, O)).
        """
        params, blocks, offset = {}, [], 0
        for i, shape in enumerate(self._block_shapes()):
            fan_in = shape[-2] - 1
            block = flat[offset : offset + int(np.prod(shape))].reshape(shape)
            params[f"W{i}"] = block[..., :fan_in, :]
            params[f"b{i}"] = block[fan_in] if self.ensemble is None else block[:, fan_in:, :]
            blocks.append(block)
            offset += block.size
        return params, blocks

    def forward(self, x):
        """x: (B, I) or (K, B, I) -> out: (B, O) or (K, B, O); and the cache."""
        return self.forward_in(x, FRESH)

    def predict(self, x, work=FRESH):
        """The output of :meth:`forward` without a cache, for a network never differentiated."""
        return self.forward_in(x, work, keep_cache=False)[0]

    def forward_in(self, x, work, keep_cache=True):
        """:meth:`forward` with the hidden activations (and ReLU masks) kept in ``work``."""
        return self.forward_ones(with_ones(x, work), work, keep_cache)

    def forward_ones(self, x1, work, keep_cache=True):
        """:meth:`forward_in` of an input that already ends in a column of ones (B, I + 1).

        Each hidden layer writes ``[h, 1]`` into one workspace array: the next layer's input
        with its ones column, so no layer adds a bias. A cache entry is ``((x1, W, b),
        activation cache)`` with x1 the layer's input and its ones column.
        """
        caches, h = [], x1
        for i, (W, b, block) in enumerate(self.layers):
            h_in, width = h, block.shape[-1]
            if i == self.n_layers - 1:  # the head adds its bias: a narrow matmul (width 2A
                h = np.matmul(h_in[..., :-1], W)  # or 1) would sum it in another order
                h += b
                if keep_cache:
                    caches.append(((h_in, W, b), None))
                break
            lead = block.shape[:-2] if block.ndim > h_in.ndim else h_in.shape[:-2]
            h = work.get(("h", i), lead + (h_in.shape[-2], width + 1), np.result_type(h_in, block))
            h[..., width] = 1.0
            np.matmul(h_in, block, out=h[..., :width])
            act_cache = None  # after the activation, h holds its output (and the ones)
            if self.activation == "tanh":
                act_cache = h
                np.tanh(h[..., :width], out=h[..., :width])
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
        return d_x, (None if grad is None else self.layout_views(grad)[0])

    def backward_into(self, d_out, cache, grad=None, input_cols=slice(None), work=FRESH):
        """:meth:`backward` writing the parameter gradients into ``grad`` (the layout of
        ``flat``; ``None``: not computed) and returning the gradient of the input columns
        ``input_cols`` only (``None``: not computed, which skips the first layer's d_x).

        ``d_h @ blockᵀ`` is the gradient of a hidden layer's ``[h, 1]``; its last column,
        the ones', is never read. (``[x, 1]ᵀ @ d_h`` would give ``[d_W; d_b]`` in one matmul,
        but sums d_b in another order than ``1ᵀ d_h``: the two are kept apart.)
        """
        _, act_bwd = ACTIVATIONS[self.activation]
        views = None if grad is None else work.views(grad, self._grad_layers)
        row = ones(d_out.shape[-2], d_out.dtype)[None, :]  # batch sums by BLAS: (1, B)
        d_h = d_out
        for i in reversed(range(self.n_layers)):
            (x1, W, _), act_cache = cache[i]
            if act_cache is not None and self.activation == "relu":
                d_h *= act_cache  # never the output layer: d_h is an array of this loop
            elif act_cache is not None:
                d_h = act_bwd(d_h, act_cache)
            d_h = d_h[..., : W.shape[-1]]  # (K, B, O): without the ones column's gradient
            if views is not None:
                d_W, d_b, _ = views[i]
                np.matmul(x1[..., :-1].swapaxes(-1, -2), d_h, out=d_W)  # (K, I, O)
                # d_b = Σ_batch d_h = (1, B) @ (B, O)
                np.matmul(row, d_h, out=d_b.reshape(d_h.shape[:-2] + (1, d_b.shape[-1])))
            if i == 0:
                break
            block = self.layers[i][2]
            d_h = _d_input(d_h, block, work.get(("d", i), d_h.shape[:-1] + block.shape[-2:-1],
                                                  np.result_type(d_h, block)))
        if input_cols is None:
            return None
        d_x = _d_input(d_h, W[..., input_cols, :], None)
        return d_x.sum(axis=0) if d_x.ndim > x1.ndim else d_x  # a shared input: Σ members

    def _grad_layers(self, flat):
        """Per layer ``(d_W_i, d_b_i, d_block_i)``: views of a gradient laid out as ``flat``."""
        return _per_layer(*self.layout_views(flat))

    def flatten_grads(self, grads, out=None):
        """A gradient dict written in the layout of ``flat``: (P,)."""
        if out is None:
            out = np.empty_like(self.flat)
        for name, view in self.layout_views(out)[0].items():
            view[...] = grads[name]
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
        new._bind(self.flat.copy())
        return new

    def astype(self, dtype):
        """A clone in another floating type (float64 for gradient checks)."""
        new = self.clone()
        new.dtype = np.dtype(dtype)
        new._bind(self.flat.astype(dtype))
        return new


def _per_layer(params, blocks):
    return [(params[f"W{i}"], params[f"b{i}"], block) for i, block in enumerate(blocks)]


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


def _state_action_ones(s, a):
    """The critics' input ``[s, a, 1]`` (with the ones column of the biases). (B, S + A + 1)"""
    return np.concatenate([s, a, ones(s.shape[0], s.dtype)[:, None]], axis=-1)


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
        out, cache = self.net.forward_ones(_state_action_ones(s, a), work)  # (2, B, 1)
        return out[..., 0], cache

    def predict(self, s, a, work=FRESH):
        """q: (2, B) as :meth:`forward` gives it, without a cache (the target critics)."""
        return self.net.forward_ones(_state_action_ones(s, a), work, keep_cache=False)[0][..., 0]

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
