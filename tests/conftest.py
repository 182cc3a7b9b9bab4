"""Shared test helpers: inputs that keep every ReLU pre-activation away from its kink.

A centred difference across a ReLU kink measures the average of two slopes, not the
derivative, so a gradient check is only meaningful when no hidden pre-activation is within
a perturbation of zero. These fixtures find such inputs and let a test assert the margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.core import layers


def hidden_preactivations(net, x):
    """The pre-activation of every hidden layer of ``net`` (an ``nn.MLP``) on input ``x``."""
    act_fwd, _ = layers.ACTIVATIONS[net.activation]
    pres, h = [], x
    for i in range(net.n_layers - 1):
        h, _ = layers.linear_forward(h, net.params[f"W{i}"], net.params[f"b{i}"])
        pres.append(h)
        h, _ = act_fwd(h)
    return pres


def relu_margin(net, x):
    """The smallest |pre-activation| over all hidden units, rows and members."""
    return min(float(np.min(np.abs(p))) for p in hidden_preactivations(net, x))


def find_safe_input(net, rng, shape, margin=1e-2, tries=500):
    """A standard-normal input whose hidden pre-activations all exceed ``margin`` in size."""
    for _ in range(tries):
        x = rng.standard_normal(shape)
        if relu_margin(net, x) > margin:
            return x
    raise RuntimeError(f"no input with ReLU margin {margin} in {tries} tries")


@pytest.fixture
def safe_input():
    """``safe_input(net, rng, shape, margin=1e-2)``: see :func:`find_safe_input`."""
    return find_safe_input


@pytest.fixture
def margin_of():
    """``margin_of(net, x)``: see :func:`relu_margin`."""
    return relu_margin
