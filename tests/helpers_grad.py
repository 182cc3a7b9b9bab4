"""Element-wise gradient checks of several arrays at once, shared by the layer and network
tests."""

from __future__ import annotations

from teac_np.checks.gradcheck import assert_grad, check_grad


def check_all(tag, f, arrays, grads):
    """Assert each array's analytic gradient against centred differences of ``f``."""
    for name, x in arrays.items():
        assert_grad(check_grad(f"{tag} d_{name}", f, x, grads[name]))
