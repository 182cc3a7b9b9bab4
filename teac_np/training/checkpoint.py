"""Checkpoints as plain ``.npz`` archives: written atomically, read without pickle.

A checkpoint holds numeric arrays and JSON text only. Loading uses
``numpy.load(..., allow_pickle=False)``, so an object array or a pickled payload is
refused and nothing in the file is executed; every key and shape is then checked against
what the run expects before anything is restored.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from teac_np.training.config import from_dict

FORMAT = "teac-np-checkpoint-2"
# Format 1 differs only in the order of the twin critics' flat parameters (both members' W_i,
# then both b_i); :func:`agent_state` rearranges it.
FORMAT_1 = "teac-np-checkpoint-1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: corrupt, hostile, incomplete or for another run."""


def config_from_meta(meta, path="checkpoint", **overrides):
    """The :class:`~teac_np.training.config.TEACConfig` a checkpoint's metadata holds, with
    ``overrides`` applied; a :class:`CheckpointError` if it is missing or invalid."""
    try:
        return from_dict({**dict(meta["config"]), **overrides})
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} has an invalid config: {exc}") from exc


def agent_state(arrays, fmt, agent):
    """The agent's arrays of a checkpoint of format ``fmt``, in today's layout (for
    ``TEACAgent.load_state``): a format-1 file's critic arrays are rearranged."""
    return upgrade_format_1(arrays, agent.critic.net) if fmt == FORMAT_1 else arrays


def upgrade_format_1(state, critic_net):
    """A format-1 checkpoint's state with the critics' arrays in today's layout.

    Format 1 laid each critic layer out as both members' W_i, then both b_i; now each
    member's ``[W_i; b_i]`` is one block (``MLP.layout_views``). Values are unchanged.
    """
    out = dict(state)
    for key in ("critic", "critic_target", "critic_opt.m", "critic_opt.v"):
        old, offset = np.asarray(state[key]), 0
        out[key] = np.empty_like(old)
        for view in critic_net.layout_views(out[key])[0].values():
            view[...] = old[offset : offset + view.size].reshape(view.shape)
            offset += view.size
    return out


def save(path, arrays, meta):
    """Write ``arrays`` (name -> ndarray) and ``meta`` (JSON-able dict) atomically.

    The archive goes to a temporary file in the same directory, is flushed to disk, and
    replaces ``path`` in one rename: a run killed mid-write leaves the previous file whole.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    payload = {"__meta__": np.array(json.dumps({"format": FORMAT, **meta}))}
    for key, value in arrays.items():
        value = np.asarray(value)
        if value.dtype == object:
            raise TypeError(f"checkpoint array {key!r} has dtype object")
        payload[key] = value
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load(path):
    """Read a checkpoint: returns ``(arrays, meta)`` or raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic[:1] == b"\x80":
        raise CheckpointError(f"{path} holds pickled data, which is never loaded")
    if magic != b"PK\x03\x04":
        raise CheckpointError(f"{path} is not an .npz archive (truncated or corrupt); nothing "
                              "in it was loaded")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except ValueError as exc:  # numpy refuses object arrays / pickles without allow_pickle
        if "pickle" not in str(exc).lower() and "object" not in str(exc).lower():
            raise CheckpointError(f"{path} is not a readable checkpoint (truncated or corrupt): "
                                  f"{exc}") from exc
        raise CheckpointError(f"{path} holds pickled or object data, which is never loaded: "
                              f"{exc}") from exc
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"{path} is not a readable checkpoint (truncated or corrupt): "
                              f"{exc}") from exc
    if "__meta__" not in arrays:
        raise CheckpointError(f"{path} has no metadata; it is not a teac-np checkpoint")
    try:
        meta = json.loads(str(arrays.pop("__meta__")))
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} has unreadable metadata: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") not in (FORMAT, FORMAT_1):
        raise CheckpointError(f"{path} is not a {FORMAT} (or {FORMAT_1}) file")
    return arrays, meta


def check_against(arrays, expected, path="checkpoint"):
    """Check that every expected key is present with the expected shape and a numeric dtype.

    ``expected`` maps key -> reference array (the live object's state). Arrays whose first
    axis may differ (the replay buffer's filled part) are given as ``(None, *rest)`` tuples.
    """
    missing = [k for k in expected if k not in arrays]
    if missing:
        raise CheckpointError(f"{path} is missing {', '.join(sorted(missing))}")
    for key, ref in expected.items():
        got = arrays[key]
        shape = ref if isinstance(ref, tuple) else np.shape(ref)
        if len(got.shape) != len(shape) or any(
                s is not None and g != s for g, s in zip(got.shape, shape, strict=True)):
            raise CheckpointError(f"{path}: {key} has shape {got.shape}, expected "
                                  f"{tuple('N' if s is None else s for s in shape)} (another "
                                  "environment's dimensions or network sizes?)")
        if got.dtype.kind not in "fiub" and not (got.dtype.kind == "U" and got.ndim == 0):
            raise CheckpointError(f"{path}: {key} has unsupported dtype {got.dtype}")
        if got.dtype.kind == "f" and not np.all(np.isfinite(got)):
            raise CheckpointError(f"{path}: {key} contains NaN or inf")
