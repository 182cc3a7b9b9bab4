"""Adam (Kingma & Ba, 2015, Algorithm 1) and polyak averaging (Eq. 43), on flat arrays.

Both act on one flat parameter array (``MLP.flat``; performance.md, "Flat parameters").
"""

from __future__ import annotations

import math

import numpy as np


class Adam:
    """Adam over one flat parameter array, updated in place.

    For step t = 1, 2, ...:
        m ← β1 m + (1 − β1) g
        v ← β2 v + (1 − β2) g²
        m̂ = m / (1 − β1^t),  v̂ = v / (1 − β2^t)
        θ ← θ − lr m̂ / (√v̂ + ε)

    The last line is evaluated as θ ← θ − [lr √(1 − β2^t) / (1 − β1^t)] m / (√v + ε̂) with
    ε̂ = ε √(1 − β2^t): the same value up to rounding (performance.md, "Adam in five
    passes"). Scalars are Python floats, so float32 parameters stay float32.

    Every ``flush_every`` steps, entries of m and v below the smallest normal float are set
    to 0, which changes the update by less than lr·1e-30 (performance.md, "Subnormal
    floats").
    """

    flush_every = 64

    def __init__(self, params, lr, betas=(0.9, 0.999), eps=1e-8):
        if not lr > 0:
            raise ValueError(f"learning rate must be > 0, got {lr}")
        self.params = params
        self.lr = float(lr)
        self.beta1, self.beta2 = (float(b) for b in betas)
        self.eps = float(eps)
        self.m = np.zeros_like(params)
        self.v = np.zeros_like(params)
        self.t = 0
        self._tmp = np.empty_like(params)

    def step(self, grad):
        """Apply one update with gradient ``grad`` (same shape as the parameters)."""
        self.t += 1
        b1, b2, m, v, tmp = self.beta1, self.beta2, self.m, self.v, self._tmp
        np.multiply(grad, 1.0 - b1, out=tmp)  # m ← β1 m + (1 − β1) g
        m *= b1
        m += tmp
        np.multiply(grad, grad, out=tmp)  # v ← β2 v + (1 − β2) g²
        tmp *= 1.0 - b2
        v *= b2
        v += tmp
        root_bias2 = math.sqrt(1.0 - b2**self.t)
        np.sqrt(v, out=tmp)  # θ ← θ − lr m̂ / (√v̂ + ε)
        tmp += self.eps * root_bias2
        np.divide(m, tmp, out=tmp)
        tmp *= self.lr * root_bias2 / (1.0 - b1**self.t)
        self.params -= tmp
        if self.t % self.flush_every == 0:
            self._flush_subnormals()

    def _flush_subnormals(self):
        tiny = np.finfo(self.m.dtype).tiny
        for moment in (self.m, self.v):
            np.abs(moment, out=self._tmp)
            np.copyto(moment, 0.0, where=self._tmp < tiny)

    def state(self):
        """Arrays and counters for a checkpoint."""
        return {"m": self.m.copy(), "v": self.v.copy(), "t": np.array(self.t, dtype=np.int64)}

    def load_state(self, state):
        """Restore :meth:`state`; a ValueError, before anything changes, for a state no run
        of Adam reaches: t not a whole number >= 0 (t = -1 would divide by 1 − β1⁰ = 0 at
        the next step), m or v of another shape or not finite, or v < 0 (a mean of g²)."""
        m, v, t = (np.asarray(state[k]) for k in ("m", "v", "t"))
        if t.shape != () or t.dtype.kind not in "iu" or int(t) < 0:
            raise ValueError(f"Adam's step count t must be a whole number >= 0, got {t!r}")
        for name, value in (("m", m), ("v", v)):
            if value.shape != self.m.shape or not np.isfinite(value).all():
                raise ValueError(f"Adam's {name} must be finite with shape {self.m.shape}")
        if (v < 0).any():
            raise ValueError("Adam's v must be >= 0 (a running mean of squared gradients)")
        self.m[...] = m
        self.v[...] = v
        self.t = int(t)


def polyak_update(target, source, kappa):
    """Eq. 43: φ̄ ← κ φ + (1 − κ) φ̄, in place on the flat target array.

    Evaluated in place as φ̄ ← (1 − κ)(φ̄ − φ) + φ, the same value up to rounding
    (performance.md, "polyak in place").
    """
    target -= source
    target *= 1.0 - kappa
    target += source
    return target
