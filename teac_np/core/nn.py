"""Multilayer perceptrons and the twin critics, composed from the layers of ``core.layers``.

An MLP is ``Linear -> act -> ... -> Linear``; :meth:`MLP.forward` calls
``layers.linear_forward`` and the activation's forward per layer and returns
``(output, cache)``, and the backward passes walk the same calls in reverse. The cache is
*returned*, never stored, because one TEAC update runs the same critic on replay actions
(Eq. 42, parameter gradients) and on policy actions (Eq. 44-45, only the action gradient).

Shapes: ``B`` batch, ``I`` input width, ``O`` output width, ``K`` members of an ensemble
(twin critics are an ensemble of ``K = 2`` networks that share their input), ``P`` the
number of parameters. The layer inputs are carried as ``[x, 1]`` and each layer's ``W, b``
as one block ``[W; b]`` (``derivations/mlp_backprop.md``); a ``Workspace`` argument keeps
the activations in reused arrays (``derivations/performance.md``).
"""

from __future__ import annotations

import copy

import numpy as np

from teac_np.core import layers
from teac_np.core.layers import ACTIVATIONS
from teac_np.core.workspace import FRESH, ones

ALL = slice(None)  # every column


def _with_ones(x, work):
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

    def forward(self, x, work=FRESH):
        """x: (B, I) or (K, B, I) -> out: (B, O) or (K, B, O); and the cache.

        ``work``: a :class:`~teac_np.core.workspace.Workspace` that keeps the hidden
        activations (valid until its next use); the default allocates new arrays.
        """
        return self._forward(_with_ones(x, work), work, need_cache=True)

    def predict(self, x, work=FRESH):
        """The output of :meth:`forward` without a cache, for a network never differentiated."""
        return self._forward(_with_ones(x, work), work, need_cache=False)[0]

    def _forward(self, x1, work, need_cache):
        """The forward pass of an input ``[x, 1]`` that ends in a column of ones (B, I + 1).

        Hidden layer i: ``z = [h, 1] @ [W_i; b_i]``, then ``h = act(z)``, written into one
        workspace array ``[h, 1]`` that already holds the next layer's ones column. A cache
        entry is ``(linear cache, activation cache)``.
        """
        act_fwd, _ = ACTIVATIONS[self.activation]
        whole = self.activation == "relu"  # ReLU keeps the ones: performance.md, "Whole arrays"
        dtype = np.result_type(x1, self.flat)  # of every hidden activation
        caches, h = [], x1
        for i, (W, b, wb) in enumerate(self.layers[:-1]):
            lead = wb.shape[:-2] if wb.ndim > h.ndim else h.shape[:-2]
            h_next = work.get(("h", i), lead + (h.shape[-2], wb.shape[-1] + 1), dtype)
            h_next[..., -1] = 1.0  # (K, B, O + 1): [h, 1]
            _, lin_cache = layers.linear_forward(h, W, b, h_next[..., :-1], wb)
            z = h_next if whole else h_next[..., :-1]  # the activation runs in place on z
            mask = work.get(("mask", i), z.shape, dtype) if need_cache else None
            _, act_cache = act_fwd(z, z, mask, need_cache)
            caches.append((lin_cache, act_cache))
            h = h_next
        W, b, wb = self.layers[-1]
        # The head adds its bias: a narrow [h, 1] @ [W; b] (width 2A or 1) would sum it in
        # another order (performance.md, "The bias as a weight row").
        out, lin_cache = layers.linear_forward(h, W, b, wb=wb, add_bias=True)
        caches.append((lin_cache, None))
        return out, (caches if need_cache else None)

    def param_grad(self, d_out, cache, out=None, work=FRESH):
        """The gradient of the parameters, (P,) laid out as ``flat``: written into ``out``
        (a new array by default). d_out: (B, O) or (K, B, O), the gradient of the output."""
        if out is None:
            out = np.empty(self.flat.shape, np.result_type(self.flat, d_out))
        self._backward(d_out, cache, out, None, work)
        return out

    def input_grad(self, d_out, cache, cols=None, work=FRESH):
        """The gradient of the input's columns ``cols`` (a slice; all by default): (B, I), or
        (B, len(cols)), summed over the members for an ensemble on a shared input. No
        parameter gradient is computed."""
        cols = slice(0, self.sizes[0]) if cols is None else cols
        return self._backward(d_out, cache, None, cols, work)

    def _backward(self, d_out, cache, grad, input_cols, work):
        """Walk the forward lines in reverse: per layer, the activation's backward, then the
        linear layer's (its d_W, d_b into ``grad``, unless None; the gradient of its input
        ``[h, 1]`` into ``work``).
        Returns the first layer's d_x of the columns ``input_cols`` (None: not computed)."""
        _, act_bwd = ACTIVATIONS[self.activation]
        views = None if grad is None else work.views(grad, self._grad_layers)
        dtype = np.result_type(d_out, self.flat)  # of every d_h below the head
        d_h = d_out
        for i in reversed(range(self.n_layers)):
            lin_cache, act_cache = cache[i]
            if act_cache is not None:  # never the head: d_h is an array of this loop
                if d_h.shape[-1] != act_cache.shape[-1]:
                    d_h = d_h[..., : act_cache.shape[-1]]  # of [h, 1] (ReLU) or of h (tanh)
                d_h = act_bwd(d_h, act_cache, d_h)
                d_h = d_h[..., : lin_cache[1].shape[-1]]  # of h: the ones get no gradient
            cols, d_x_out = input_cols, None
            if i > 0:  # the gradient of [h, 1], all columns, into the workspace
                cols = ALL
                d_x_out = work.get(("d", i), d_h.shape[:-1] + (lin_cache[1].shape[-2] + 1,),
                                   dtype)
            d_W, d_b = (None, None) if views is None else views[i]
            d_h, _, _ = layers.linear_backward(d_h, lin_cache, views is not None, cols,
                                               (d_x_out, d_W, d_b))
        return d_h

    def _grad_layers(self, flat):
        """Per layer ``(d_W_i, d_b_i)``: views of a gradient laid out as ``flat``."""
        named = self.layout_views(flat)[0]
        return [(named[f"W{i}"], named[f"b{i}"]) for i in range(self.n_layers)]

    def named(self, flat):
        """The named views ``W0, b0, W1, ...`` of a flat array laid out as ``flat`` (a gradient
        from :meth:`param_grad`, say)."""
        return self.layout_views(flat)[0]

    def copy_from(self, other):
        """Set this network's parameters to another's of the same layout (θ̂ ← θ)."""
        if other.flat.shape != self.flat.shape:
            raise ValueError("cannot copy parameters between networks of different layouts")
        self.flat[...] = other.flat

    def astype(self, dtype):
        """A copy of this network, its parameters cast to ``dtype`` (float64 for checks)."""
        new = copy.copy(self)
        new.dtype = np.dtype(dtype)
        new._bind(self.flat.astype(new.dtype))  # always a new array
        return new

    def clone(self):
        """A new network with the same layout and a copy of the parameters."""
        return self.astype(self.dtype)


def _per_layer(params, blocks):
    return [(params[f"W{i}"], params[f"b{i}"], block) for i, block in enumerate(blocks)]


def cache_rows(cache, rows):
    """An MLP cache restricted to the batch rows ``rows`` (a slice): views, nothing copied.

    The actor runs once on ``s`` and ``s'`` stacked; only the ``s`` rows receive gradient,
    so the backward pass runs on those rows alone.
    """
    out = []
    for (x, W, b, wb), act_cache in cache:
        if act_cache is not None:
            act_cache = act_cache[..., rows, :]
        out.append(((x[..., rows, :], W, b, wb), act_cache))
    return out


def _state_action_ones(s, a):
    """The critics' input ``[s, a, 1]`` (with the ones column of the biases). (B, S + A + 1)"""
    return np.concatenate([s, a, ones(s.shape[0], s.dtype)[:, None]], axis=-1)


class Wrapper:
    """What the actor and the critics share: one :class:`MLP` ``net`` holds the parameters."""

    @property
    def params(self):
        return self.net.params

    @property
    def flat(self):
        return self.net.flat

    def astype(self, dtype):
        """A copy, its parameters cast to ``dtype``."""
        new = copy.copy(self)
        new.net = self.net.astype(dtype)
        return new

    def clone(self):
        """A copy with its own parameters (θ̂ and φ̄ start as clones)."""
        return self.astype(self.net.dtype)


# --- the Q network ----------------------------------------------------------------------


class TwinQ(Wrapper):
    """Twin critics ``Q_φ1(s, a), Q_φ2(s, a)`` as one ensemble MLP on ``[s, a]``.

    Both critics always see the same input, so their weights are stacked (``K = 2``) and
    each layer is one batched matmul. ``forward`` returns q: (2, B).
    """

    def __init__(self, obs_dim, act_dim, hidden, rng, dtype=np.float32, n_critics=2):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        sizes = (self.obs_dim + self.act_dim, *hidden, 1)
        self.net = MLP(sizes, rng, activation="relu", ensemble=n_critics, dtype=dtype)

    def forward(self, s, a, work=FRESH):
        """s: (B, obs_dim), a: (B, act_dim) -> q: (2, B), and the cache."""
        out, cache = self.net._forward(_state_action_ones(s, a), work, need_cache=True)
        return out[..., 0], cache  # (2, B, 1) -> (2, B)

    def predict(self, s, a, work=FRESH):
        """q: (2, B) as :meth:`forward` gives it, without a cache (the target critics)."""
        return self.net._forward(_state_action_ones(s, a), work, need_cache=False)[0][..., 0]

    def param_grad(self, d_q, cache, out=None, work=FRESH):
        """d_q: (2, B), the gradient of q. The parameters' gradient (P,), laid out as ``flat``."""
        return self.net.param_grad(d_q[..., None], cache, out, work)

    def action_grad(self, d_q, cache, work=FRESH):
        """d_q: (2, B). The gradient of the action input, d_a: (B, act_dim), summed over
        both critics; no parameter gradient and no d_s are computed."""
        return self.net.input_grad(d_q[..., None], cache, slice(self.obs_dim, None), work)


# --- orthogonal initialisation (PPO's networks) -----------------------------------------


def orthogonal(shape, gain, rng):
    """A (rows, cols) matrix with orthonormal columns (rows ≥ cols) or rows, times ``gain``.

    The QR factorisation of a standard normal matrix, with the signs of R's diagonal moved
    into Q so that Q is drawn uniformly (Haar) among orthogonal matrices (Saxe et al., 2014;
    Mezzadri, 2007). For a layer ``x @ W`` with W (I, O): the O columns are orthonormal
    when I ≥ O, the I rows when I < O.
    """
    rows, cols = int(shape[0]), int(shape[1])
    a = rng.standard_normal((max(rows, cols), min(rows, cols)))
    q, r = np.linalg.qr(a)
    q *= np.sign(np.diag(r))  # (max, min): orthonormal columns
    return gain * (q if rows >= cols else q.T)


def orthogonal_init(net, gains, rng):
    """Re-initialise an MLP (no ensemble) in place: layer i's W from :func:`orthogonal` with
    ``gains[i]``, every bias 0. The layers are drawn in order W0, W1, ... from ``rng``."""
    if net.ensemble is not None or len(gains) != net.n_layers:
        raise ValueError(f"orthogonal_init needs a plain MLP and one gain per layer "
                         f"({net.n_layers}), got {len(gains)}")
    for i, gain in enumerate(gains):
        W = net.params[f"W{i}"]
        W[...] = orthogonal(W.shape, float(gain), rng)
        net.params[f"b{i}"][...] = 0.0
    return net
