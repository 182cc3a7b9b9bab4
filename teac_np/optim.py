"""Adam (Kingma & Ba, 2015, Algorithm 1) and polyak averaging (Eq. 43), on flat arrays.

Networks keep all parameters in one contiguous array (``MLP.flat``), so one Adam step is a
handful of vector operations whatever the number of layers.
"""

from __future__ import annotations

import numpy as np


class Adam:
    """Adam over one flat parameter array, updated in place.

    For step t = 1, 2, ...:
        m ← β1 m + (1 − β1) g
        v ← β2 v + (1 − β2) g²
        m̂ = m / (1 − β1^t),  v̂ = v / (1 − β2^t)
        θ ← θ − lr m̂ / (√v̂ + ε)
    """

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
        b1, b2, tmp = self.beta1, self.beta2, self._tmp
        self.m *= b1
        self.m += (1.0 - b1) * grad
        self.v *= b2
        np.multiply(grad, grad, out=tmp)
        tmp *= 1.0 - b2
        self.v += tmp
        bias1 = 1.0 - b1**self.t
        bias2 = 1.0 - b2**self.t
        # θ ← θ − lr (m/bias1) / (sqrt(v/bias2) + ε)
        np.sqrt(self.v, out=tmp)
        tmp *= 1.0 / np.sqrt(bias2)
        tmp += self.eps
        np.divide(self.m, tmp, out=tmp)
        tmp *= self.lr / bias1
        self.params -= tmp

    def state(self):
        """Arrays and counters for a checkpoint."""
        return {"m": self.m, "v": self.v, "t": np.array(self.t, dtype=np.int64)}

    def load_state(self, state):
        self.m[...] = state["m"]
        self.v[...] = state["v"]
        self.t = int(state["t"])


def polyak_update(target, source, kappa):
    """Eq. 43: φ̄ ← κ φ + (1 − κ) φ̄, in place on the flat target array."""
    target *= 1.0 - kappa
    target += kappa * source
    return target
