"""What the arrays of a checkpoint must be once read: shapes, dtypes, finite values, ranges.

``checkpoint`` reads a file without trusting it and re-exports these names; the loaders then
hold each array to the live object's (:func:`check_against`) and each counter and value to
its valid range (:func:`check_range`; the rules of a TEAC run are in ``state_ranges``).

The JSON and TOML text of any file teac-np reads (a checkpoint's metadata and generator
states, a run's ``config.json``, a sweep's spec and record) is parsed by :func:`parse_json`
and :func:`parse_toml`, whose one failure is a :class:`UnreadableText` the reader turns into
its own one-line error naming the file.
"""

from __future__ import annotations

import json
import sys
import tomllib

import numpy as np

# The deepest nesting of lists and objects (tables) a file read may hold. teac-np writes at
# most 5 levels (sweep.json: runs, a run, its config, hidden); deeper text is refused, so
# nothing that later walks a value read (its repr in a message, json.dumps) can recurse out.
MAX_DEPTH = 32


class UnreadableText(ValueError):
    """JSON or TOML text read from a file that cannot be used: malformed, nested too deeply,
    or holding an integer too long for Python to convert."""


def parse_json(text):
    """The value of the JSON ``text`` (str or bytes) of a file that is not trusted.

    Every way it can fail is an :class:`UnreadableText` with a one-line reason: malformed
    text, nesting deeper than :data:`MAX_DEPTH` (or so deep that the parser recurses out:
    50,000 ``[``), an integer of more digits than Python converts (4,300).
    """
    try:
        value = json.loads(text)
    except (RecursionError, ValueError) as exc:
        raise UnreadableText(_reason(exc)) from None
    return _within_depth(value)


def parse_toml(data):
    """The table of the TOML ``data`` (bytes) of a file that is not trusted, failing as
    :func:`parse_json` does."""
    try:
        value = tomllib.loads(data.decode())
    except (RecursionError, ValueError) as exc:
        raise UnreadableText(_reason(exc)) from None
    return _within_depth(value)


def _too_deep():
    return f"nested more than {MAX_DEPTH} levels deep"


def _reason(exc):
    """A parser's failure in one line: too deep (RecursionError), an integer beyond Python's
    digit limit, or the parser's (JSONDecodeError, TOMLDecodeError, UnicodeDecodeError)."""
    if isinstance(exc, RecursionError):
        return _too_deep()
    if str(exc).startswith("Exceeds the limit"):
        return f"holds an integer of more than {sys.get_int_max_str_digits()} digits"
    return " ".join(str(exc).split())


def _within_depth(value):
    """``value``, after checking (without recursion) that its lists and dicts nest at most
    :data:`MAX_DEPTH` deep."""
    stack = [(value, 1)] if isinstance(value, dict | list) else []
    while stack:
        item, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise UnreadableText(_too_deep())
        children = item.values() if isinstance(item, dict) else item
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return value


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: corrupt, hostile, incomplete or for another run."""


class Upto:
    """A dimension of an expected shape that may have any length from 0 to ``n``."""

    def __init__(self, n):
        self.n = int(n)

    def __repr__(self):
        return f"<={self.n}"


def shape_fits(shape, expected):
    """Whether a shape matches an expected one (``None``: any length; ``Upto(n)``: 0 to n)."""
    if len(shape) != len(expected):
        return False
    return all((0 <= g <= e.n) if isinstance(e, Upto) else (e is None or g == e)
               for g, e in zip(shape, expected, strict=True))


class Rows:
    """An expected member given by its shape and dtype rather than by a reference array:
    ``Rows((Upto(n), 3), np.float32)`` (the replay buffer's filled part)."""

    def __init__(self, shape, dtype):
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)

    def __repr__(self):
        return f"Rows({self.shape}, {self.dtype})"


def spec_shape(ref):
    """An expected shape from a reference array or a :class:`Rows`."""
    return ref.shape if isinstance(ref, Rows) else np.shape(ref)


def spec_dtype(ref):
    """The exact dtype a member must have: the reference array's or the :class:`Rows`'."""
    return ref.dtype if isinstance(ref, Rows) else np.asarray(ref).dtype


def check_dtype(dtype, ref, key, path="checkpoint"):
    """Refuse a member whose dtype is not exactly the one the run writes (text: any length).

    A float64 array in a float32 run, or an int32 counter, is not a cast away from valid: a
    wider dtype allocates more than the legitimate contents, and either shows the file was
    written by another run (another ``--dtype``) or by another hand.
    """
    want = spec_dtype(ref)
    if dtype == want or (dtype.kind == want.kind == "U"):
        return
    raise CheckpointError(f"{path}: {key} has dtype {dtype}, expected exactly {want}, the "
                          "dtype this run writes (the file is another run's, e.g. of another "
                          "--dtype, or was edited)")


def _rule(low, high, low_open, high_open, integral):
    """The words of a range: ``>= 0``, ``in (0, 1]``, ``5``, ``a whole number >= 0``."""
    lo, hi = "(" if low_open else "[", ")" if high_open else "]"
    whole = "a whole number " if integral else ""
    if low is not None and low == high and not (low_open or high_open):
        return f"{low}"
    if low is not None and high is not None:
        return f"{whole}in {lo}{low}, {high}{hi}"
    if low is not None:
        return f"{whole}{'>' if low_open else '>='} {low}"
    if high is not None:
        return f"{whole}{'<' if high_open else '<='} {high}"
    return f"{whole}finite".strip()


def check_range(value, key, path="checkpoint", low=None, high=None, *, low_open=False,
                high_open=False, integral=False, why=None):
    """Refuse a value read from a checkpoint that lies outside its valid range.

    ``value`` is a number (a Python int of any size) or an array (every element is
    checked); ``low`` and ``high`` are the bounds, ``None`` for none, closed unless
    ``low_open`` / ``high_open``; with ``integral`` every element must also be a whole
    number (a count kept as a float); ``low == high`` asks for that value exactly. NaN and
    inf are outside every range.
    ``why``, if given, says where the bound comes from ("Adam steps once per update").

    Raises :class:`CheckpointError` with one line naming the file, the key (and the first
    offending element of an array), the value and the rule, e.g. ``run/checkpoint.npz:
    actor_opt.t = -1 is out of range: must be >= 0 (Adam's step count)``. Returns
    ``value``, so a read can be wrapped: ``t = int(check_range(arrays["t"], "t", path, 0))``.
    """
    arr = np.asarray(value)  # a Python int beyond int64 (a 128-bit state) stays exact
    flat = arr.reshape(-1).astype(np.float64) if arr.dtype.kind == "b" else arr.reshape(-1)
    with np.errstate(invalid="ignore"):
        bad = np.zeros(flat.shape, bool) if arr.dtype == object else ~np.isfinite(flat)
        if low is not None:
            bad |= (flat <= low) if low_open else (flat < low)
        if high is not None:
            bad |= (flat >= high) if high_open else (flat > high)
        if integral:
            bad |= np.mod(flat, 1) != 0
    if bad.any():
        where = int(np.argmax(bad))
        index = ", ".join(str(int(i)) for i in np.unravel_index(where, arr.shape))
        name = key if arr.ndim == 0 else f"{key}[{index}]"
        rule, bad_value = _rule(low, high, low_open, high_open, integral), flat[where]
        bad_value = bad_value.item() if isinstance(bad_value, np.generic) else bad_value
        raise CheckpointError(f"{path}: {name} = {bad_value!r} is out of range: must be "
                              f"{rule}" + (f" ({why})" if why else ""))
    return value


def check_against(arrays, expected, path="checkpoint", nan_at=None):
    """Check that every expected key is present with the expected shape and exactly the
    expected dtype (:func:`check_dtype`), and that its floats are finite.

    ``expected`` maps key -> reference array (the live object's state). Arrays whose first
    axis may differ (the replay buffer's filled part) are given as :class:`Rows`, with a
    first dimension ``None`` or ``Upto(n)``. ``nan_at`` maps a key to the flat indices where
    its owner uses NaN as a value ("none yet"); NaN passes there, and inf still does not.
    """
    nan_at = nan_at or {}
    missing = [k for k in expected if k not in arrays]
    if missing:
        raise CheckpointError(f"{path} is missing {', '.join(sorted(missing))}")
    for key, ref in expected.items():
        got, shape = arrays[key], spec_shape(ref)
        if not shape_fits(got.shape, shape):
            raise CheckpointError(f"{path}: {key} has shape {got.shape}, expected "
                                  f"{tuple('N' if s is None else s for s in shape)} (another "
                                  "environment's dimensions or network sizes?)")
        if got.dtype.kind not in "fiub" and not (got.dtype.kind == "U" and got.ndim == 0):
            raise CheckpointError(f"{path}: {key} has unsupported dtype {got.dtype}")
        check_dtype(got.dtype, ref, key, path)
        if got.dtype.kind == "f":
            bad = ~np.isfinite(got).reshape(-1)
            allowed = np.asarray(nan_at.get(key, ()), dtype=np.intp)
            bad[allowed] &= ~np.isnan(got.reshape(-1)[allowed])
            if bad.any():
                raise CheckpointError(f"{path}: {key} contains NaN or inf")
