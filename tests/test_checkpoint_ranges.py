"""Every counter and value a checkpoint carries is checked against its valid range.

``checkpoint.check_range`` is the one rule; the tests below give it values on each side of
each kind of bound and read the one line it raises.
"""

from __future__ import annotations

import numpy as np
import pytest

from teac_np.training.checkpoint import CheckpointError, check_range


@pytest.mark.parametrize("value, bounds, words", [
    (np.array(-1), dict(low=0), "actor_opt.t = -1 is out of range: must be >= 0"),
    (np.array(0.0), dict(low=0, low_open=True), "must be > 0"),
    (np.array(2**62), dict(low=0, high=150), "= 4611686018427387904 is out of range: must be "
                                              "in [0, 150]"),
    (np.array(1.0), dict(high=1, high_open=True), "must be < 1"),
    (np.array([0.0, 1.0, 0.5]), dict(low=0, high=1, integral=True),
     "actor_opt.t[2] = 0.5 is out of range: must be a whole number in [0, 1]"),
    (np.array([[1.0, np.inf]]), dict(), "actor_opt.t[0, 1] = inf is out of range: must be "
                                        "finite"),
    (np.array([3.0, np.nan]), dict(low=0), "actor_opt.t[1] = nan"),
    (np.array(4), dict(low=3, high=3), "must be 3 (why)"),
])
def test_a_value_outside_its_range_is_one_line_naming_file_key_and_rule(value, bounds, words):
    why = "why" if "(why)" in words else None
    with pytest.raises(CheckpointError) as info:
        check_range(value, "actor_opt.t", "run/checkpoint.npz", why=why, **bounds)
    message = str(info.value)
    assert message.startswith("run/checkpoint.npz: actor_opt.t") and "\n" not in message
    assert words in message, message


@pytest.mark.parametrize("value, bounds", [
    (np.array(0), dict(low=0)), (np.array(150), dict(low=0, high=150)),
    (np.zeros((2, 3)), dict(low=0, high=1, integral=True)), (np.array(3), dict(low=3, high=3)),
    (np.array(1e-300), dict(low=0, low_open=True)), (np.array(-1e300), dict()),
    (np.array(2**63 - 1, dtype=np.int64), dict(low=0)), (np.zeros(0), dict(low=1, high=0)),
])
def test_a_value_inside_its_range_is_returned_unchanged(value, bounds):
    assert check_range(value, "key", "path", **bounds) is value
