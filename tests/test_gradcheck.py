"""The gradient-check machinery itself: the report passes, and a wrong gradient is caught."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from teac_np.checks import gradcheck, report
from teac_np.checks import suite as gradcheck_suite
from teac_np.checks.gradcheck import CheckResult, assert_grad, check_grad, vjp_check


def test_gradcheck_report_runs_and_every_component_passes():
    proc = subprocess.run([sys.executable, "-m", "teac_np.checks.report"], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    expected = [r.name for r in gradcheck_suite.run_all(seed=0)]
    table = proc.stdout.splitlines()[2 : 2 + len(expected)]  # after the header and rule
    assert len(expected) >= 38
    for name, row in zip(expected, table, strict=True):
        assert row.startswith(name), (name, row)
        assert row.rstrip().endswith("pass"), row
    assert f"{len(expected)} passed, 0 failed" in proc.stdout
    for component in ("linear d_W", "relu d_x", "tanh d_x", "mlp[relu] d_input", "twin Q d_action",
                      "tanh-Gaussian sample d_log_std", "old-policy log π d_u",
                      "Gaussian KL d_log_std_q", "actor 256x256 d_params"):
        assert component in proc.stdout


def _quadratic():
    x = np.arange(1.0, 7.0).reshape(2, 3)
    return x, (lambda: np.sum(x**3))  # gradient 3 x²


def test_check_grad_wrong_gradient_fails_naming_tensor_and_index():
    x, f = _quadratic()
    wrong = 3.0 * x**2
    wrong[1, 2] *= 1.001  # one element off by 0.1 %
    result = check_grad("W_demo", f, x, wrong)
    assert not result.passed and result.worst_index == (1, 2)
    # the index may print as (1, 2) or, from NumPy 2 scalars, (np.int64(1), np.int64(2))
    index = r"index \((np\.int64\()?1\)?, (np\.int64\()?2\)?\)"
    with pytest.raises(AssertionError, match=r"W_demo \(2, 3\).*" + index):
        assert_grad(result)
    assert assert_grad(check_grad("W_demo", f, x, 3.0 * x**2)).passed
    np.testing.assert_array_equal(x, np.arange(1.0, 7.0).reshape(2, 3))  # restored


def test_vjp_check_catches_wrong_gradient():
    x, f = _quadratic()
    rng = np.random.default_rng(60)
    assert vjp_check("x", f, x, 3.0 * x**2, rng).passed
    result = vjp_check("x", f, x, 3.0 * x**2 * 1.01, rng)
    with pytest.raises(AssertionError, match=r"x \(random direction\)"):
        assert_grad(result)


def test_gradient_checks_refuse_float32():
    x = np.ones(3, dtype=np.float32)
    with pytest.raises(TypeError, match="float64"):
        check_grad("x", lambda: float(np.sum(x)), x, np.ones(3))
    with pytest.raises(TypeError, match="float64"):
        vjp_check("x", lambda: float(np.sum(x)), x, np.ones(3), np.random.default_rng(0))


def test_relative_error_of_two_zeros_is_zero():
    assert gradcheck.relative_error(0.0, 0.0) == 0.0
    assert gradcheck.relative_error(1.0, -1.0) == 1.0


def test_report_exit_status_is_one_when_a_check_fails(monkeypatch, capsys):
    bad = CheckResult("broken d_W", (2, 2), 3e-2, (0, 1), 1e-6)
    good = CheckResult("fine d_b", (2,), 1e-9, (0,), 1e-6)
    monkeypatch.setattr(gradcheck_suite, "run_all", lambda seed=0: [good, bad])
    assert report.main([]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "1 passed, 1 failed" in out
