"""Finite-difference gradient checks: the primitives the registered checks are built from.

Two checks, both in float64 with centred differences:

* element-wise: every entry of a (small) tensor is perturbed by ±h, and the numerical
  derivative is compared to the analytic one with the relative error
  |a − n| / max(|a| + |n|, tiny);
* vector-Jacobian along a random direction v: (f(x + hv) − f(x − hv)) / 2h against ⟨∇f, v⟩,
  two evaluations whatever the size of x (for full-size networks).

A failure names the tensor, the worst index and the error. The registered checks are in
``checks.suite`` and ``checks.loss_checks``; ``python -m teac_np.checks.report`` runs them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TINY = 1e-12


def relative_error(analytic, numeric):
    """Element-wise |a − n| / max(|a| + |n|, tiny)."""
    analytic = np.asarray(analytic, dtype=np.float64)
    numeric = np.asarray(numeric, dtype=np.float64)
    return np.abs(analytic - numeric) / np.maximum(np.abs(analytic) + np.abs(numeric), TINY)


def numerical_grad(f, x, h=1e-6):
    """Centred differences of the scalar function ``f()`` with respect to array ``x``.

    ``x`` is perturbed in place (and restored), so ``f`` may close over it; it may be a
    non-contiguous view (a network's weights inside its ``[W; b]`` block), so elements are
    addressed by index, never through a reshaped copy.
    """
    if x.dtype != np.float64:
        raise TypeError(f"gradient checks run in float64, got {x.dtype}")
    grad = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        old = x[idx]
        x[idx] = old + h
        f_plus = float(f())
        x[idx] = old - h
        f_minus = float(f())
        x[idx] = old
        grad[idx] = (f_plus - f_minus) / (2.0 * h)
    return grad


@dataclass
class CheckResult:
    """One row of a gradient-check report."""

    name: str
    shape: tuple
    max_rel_error: float
    worst_index: tuple
    tol: float

    @property
    def passed(self):
        return bool(self.max_rel_error < self.tol)

    def message(self):
        return (
            f"gradient check failed for {self.name} {self.shape}: max relative error "
            f"{self.max_rel_error:.3e} at index {self.worst_index} (tolerance {self.tol:.0e})"
        )


def check_grad(name, f, x, analytic, tol=1e-6, h=1e-6):
    """Element-wise check of ``analytic`` (the gradient of f w.r.t. x) against differences."""
    numeric = numerical_grad(f, x, h)
    analytic = np.asarray(analytic, dtype=np.float64).reshape(x.shape)
    err = relative_error(analytic, numeric)
    worst = np.unravel_index(int(np.argmax(err)), err.shape) if err.size else ()
    worst = tuple(int(i) for i in worst)
    return CheckResult(name, tuple(x.shape), float(err.max(initial=0.0)), tuple(worst), tol)


def vjp_check(name, f, x, analytic, rng, tol=1e-6, h=1e-6):
    """Directional check along a random unit direction v: one relative error."""
    if x.dtype != np.float64:
        raise TypeError(f"gradient checks run in float64, got {x.dtype}")
    v = rng.standard_normal(x.shape)
    v /= np.linalg.norm(v)
    x0 = x.copy()
    x[...] = x0 + h * v
    f_plus = float(f())
    x[...] = x0 - h * v
    f_minus = float(f())
    x[...] = x0
    numeric = (f_plus - f_minus) / (2.0 * h)
    predicted = float(np.sum(np.asarray(analytic, dtype=np.float64) * v))
    err = float(relative_error(predicted, numeric))
    return CheckResult(f"{name} (random direction)", tuple(x.shape), err, (), tol)


def assert_grad(result):
    """Raise an AssertionError naming the tensor and its worst element on failure."""
    if not result.passed:
        raise AssertionError(result.message())
    return result


def format_report(results):
    """A plain-text table: component, shape, max relative error, pass/fail."""
    rows = [("component", "shape", "max rel. error", "result")]
    for r in results:
        rows.append((r.name, "x".join(map(str, r.shape)) or "scalar",
                     f"{r.max_rel_error:.2e}", "pass" if r.passed else "FAIL"))
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
