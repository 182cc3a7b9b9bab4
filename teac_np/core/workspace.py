"""Working memory of the networks: arrays reused from call to call, and vectors of ones.

Why a TEAC step allocates no large array: ``derivations/performance.md``, "Workspaces".
"""

from __future__ import annotations

import numpy as np


class Workspace:
    """Arrays that one call site reuses from call to call (the agent keeps one per call).

    ``get(key, shape, dtype)`` returns the same array for the same request. What a method
    writes into a workspace, such as the activations of a cache, is valid until the next
    call that uses it. ``FRESH``, a workspace that keeps nothing, hands out new arrays: it
    is the default of the networks' methods.
    """

    def __init__(self, keep=True):
        self.keep, self.arrays = keep, {}

    def get(self, key, shape, dtype):
        """An array of this shape and type; the same one for the same request, if kept."""
        if not self.keep:
            return np.empty(shape, dtype)
        arr = self.arrays.get((key, shape))
        if arr is None or arr.dtype != dtype:  # one call site asks for one type: no churn
            arr = self.arrays[(key, shape)] = np.empty(shape, dtype)
        return arr

    def views(self, flat, make):
        """``make(flat)``, views of a flat array; the same views for the same array, if kept."""
        if not self.keep:
            return make(flat)
        held = self.arrays.get(("views", id(flat)))
        if held is None or held[0] is not flat:  # held[0] keeps flat alive: ids stay unique
            held = self.arrays[("views", id(flat))] = (flat, make(flat))
        return held[1]


FRESH = Workspace(keep=False)
_ONES = {}


def ones(n, dtype):
    """A read-only vector of n ones (for sums by BLAS), made once per length and type."""
    key = (n, np.dtype(dtype))
    if key not in _ONES:
        _ONES[key] = np.ones(n, dtype)
        _ONES[key].setflags(write=False)
    return _ONES[key]
