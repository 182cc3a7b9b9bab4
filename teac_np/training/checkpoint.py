"""Checkpoints as plain ``.npz`` archives: written atomically, read without trusting them.

A checkpoint holds numeric arrays and JSON text only, one uncompressed ``.npy`` member per
array (what ``numpy.savez`` writes). Reading never unpickles and never decompresses, and
it looks at every member's declared name, dtype and shape before reading a byte of its
data, so a hostile file can neither run code nor make teac-np allocate more memory than
its legitimate contents take:

- the zip directory is read first: every member must be a stored (uncompressed) ``.npy``,
  their declared sizes must add up to no more than the file's size, and, when the caller
  says what it expects, every name must be expected (unknown members are refused unread);
- each member's ``.npy`` header is parsed alone (numpy's header reader evaluates a literal,
  bounded to 10,000 characters); an object, structured or unknown dtype is refused, the
  dtype must be exactly the one the run writes (a float64 member in a float32 run is not
  cast), and the shape must be the expected one and account exactly for the member's size;
- only then is the data read, into an array of exactly that size, and the zip CRC checked.

Why not ``safetensors``? It gives the same guarantees by construction (no code, no
compression, offsets checked against the file size) and would be a fine format to write.
But format-2 ``.npz`` checkpoints are being written by runs in progress and must stay
resumable, so a safe ``.npz`` reader is needed whatever the format; once it exists, a
second format adds a second parser, a compiled dependency and a migration, and removes no
risk. The reader below keeps one format, with the uncompressed-member rule making the
file's size an upper bound on what loading it can allocate.

What the arrays read must then be (shapes, dtypes, finite values, each value in its range) is
checked by ``checkpoint_checks``, whose names this module re-exports.

:func:`read_arrays` reads any other plain ``.npz`` of numbers and text (a reference file of
``scripts/reference_arrays.py``, a trace of ``scripts/trace_target_terms.py``) the same way:
it needs no metadata, and its messages call the file what its caller reads it as.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

from teac_np.training.checkpoint_checks import (
    CheckpointError,
    UnreadableText,
    check_dtype,
    parse_json,
    shape_fits,
    spec_shape,
)
from teac_np.training.checkpoint_checks import Rows as Rows
from teac_np.training.checkpoint_checks import Upto as Upto
from teac_np.training.checkpoint_checks import check_against as check_against
from teac_np.training.checkpoint_checks import check_range as check_range
from teac_np.training.config import from_dict
from teac_np.training.ppo_config import algo_mismatch, algo_name

FORMAT = "teac-np-checkpoint-2"
# Format 1 differs only in the order of the twin critics' flat parameters (both members' W_i,
# then both b_i); :func:`agent_state` rearranges it.
FORMAT_1 = "teac-np-checkpoint-1"
MAX_MEMBERS = 256
MAX_META_CHARS = 1_000_000  # the metadata JSON (config, diagnostics)
MAX_TEXT_CHARS = 100_000  # any other text member (a generator state's JSON)


def check_algo(meta, algo, path="checkpoint", context=""):
    """Refuse a checkpoint whose metadata is of another algorithm than ``algo`` ("teac",
    "ppo"), in one line saying which: the metadata's ``algo`` (PPO's records "ppo",
    TEAC's none), then its config's (``ppo_config.algo_mismatch``). ``context`` ends the
    message ("the run's config.json is TEAC's")."""
    recorded = meta.get("algo", "teac")
    records = (f"records algo = {meta['algo']!r}" if "algo" in meta else
               "records no algo (a TEAC checkpoint's has none)")
    tail = f"; {context}" if context else ""
    if recorded != algo:
        raise CheckpointError(f"{path} is not a {algo_name(algo)} checkpoint: its metadata "
                              f"{records}{tail}")
    why = algo_mismatch(meta.get("config"), algo)
    if why:
        missing = "; a PPO checkpoint's metadata records algo = 'ppo' (removed?)" if (
            algo == "teac" and meta["config"].get("algo") == "ppo") else ""
        raise CheckpointError(f"{path}: its metadata {records}, but its config {why}"
                              f"{missing}{tail}")


def check_recorded_env(meta, config, path="checkpoint"):
    """Refuse metadata whose ``env`` contradicts its own config's (a file without one, of
    an older teac-np, is not refused for that)."""
    if "env" in meta and meta["env"] != config.env:
        raise CheckpointError(f"{path}: env = {meta['env']!r} in its metadata, but its config "
                              f"has env {config.env!r}")


def config_from_meta(meta, path="checkpoint", **overrides):
    """The :class:`~teac_np.training.config.TEACConfig` a checkpoint's metadata holds, with
    ``overrides`` applied; a :class:`CheckpointError` if it is missing, of another
    algorithm (:func:`check_algo`) or invalid."""
    check_algo(meta, "teac", path)
    try:
        return from_dict({**dict(meta["config"]), **overrides})
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} has an invalid config: {exc}") from exc


def agent_state(arrays, fmt, agent):
    """The agent's arrays of a checkpoint of format ``fmt``, in format 2's layout (what
    ``TEACAgent.load_state`` takes): a format-1 file's critic arrays are rearranged."""
    return upgrade_format_1(arrays, agent.critic.net) if fmt == FORMAT_1 else arrays


def upgrade_format_1(state, critic_net):
    """A format-1 checkpoint's state with the critics' arrays in format 2's layout.

    Format 1 lays each critic layer out as both members' W_i, then both b_i; format 2 makes
    each member's ``[W_i; b_i]`` one block (``MLP.layout_views``). Values are unchanged.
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


class _Unreadable(Exception):
    """Why an archive is broken; :func:`_reading` makes it a :class:`CheckpointError` that
    calls the file what its caller reads it as."""


def _corrupt(path, why, what):
    return CheckpointError(f"{path} is not a readable {what} (truncated or corrupt): {why}")


def _directory(zf, path, size, max_members=MAX_MEMBERS):
    """The archive's members by array name, after the checks that need no data."""
    infos = zf.infolist()
    if len(infos) > max_members:
        raise _Unreadable(f"{len(infos)} members (at most {max_members})")
    members, total = {}, 0
    for info in infos:
        name = info.filename
        if not name.endswith(".npy") or info.is_dir() or info.flag_bits & 0x1:
            raise _Unreadable(f"member {name!r} is not a plain .npy array")
        if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
            raise CheckpointError(f"{path}: member {name!r} is compressed; teac-np writes "
                                  "uncompressed members, and a compressed one could expand "
                                  "without bound, so it is not read")
        if name[:-4] in members:
            raise _Unreadable(f"member {name!r} appears twice")
        members[name[:-4]] = info
        total += info.file_size
    if total > size:
        raise _Unreadable(f"members declare {total} bytes in a {size}-byte file")
    return {key: (info, *_header(zf, info, path, key)) for key, info in members.items()}


def _header(zf, info, path, key):
    """A member's ``(shape, fortran_order, dtype, data_offset)``, its data left unread."""
    with zf.open(info) as fh:
        version = npy.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = npy.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = npy.read_array_header_2_0(fh)
        else:
            raise _Unreadable(f"{key} has .npy version {version}")
        offset = fh.tell()
    if dtype.hasobject:
        raise CheckpointError(f"{path} holds pickled or object data, which is never loaded "
                              f"({key} has dtype {dtype})")
    text = dtype.kind == "U" and shape == ()
    if dtype.fields is not None or dtype.subdtype is not None or not (
            (dtype.kind in "fiub" and dtype.itemsize <= 8) or text):
        raise CheckpointError(f"{path}: {key} has unsupported dtype {dtype} {shape}")
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if nbytes != info.file_size - offset:
        raise _Unreadable(f"{key} declares {shape} {dtype} ({nbytes} bytes) but holds "
                          f"{info.file_size - offset}")
    return shape, fortran, dtype, offset


def _read_member(zf, member, path, key, expected=None, max_chars=MAX_TEXT_CHARS, ref=None):
    """One array, its header checked (``expected`` shape, exactly ``ref``'s dtype if given,
    size) before its data."""
    info, shape, fortran, dtype, offset = member
    with zf.open(info) as fh:
        fh.read(offset)
        if ref is not None:
            check_dtype(dtype, ref, key, path)
        if expected is not None and not shape_fits(shape, expected):
            raise CheckpointError(f"{path}: {key} has shape {shape}, expected "
                                  f"{tuple('N' if s is None else s for s in expected)} "
                                  "(another environment's dimensions or network sizes?)")
        if dtype.kind == "U" and dtype.itemsize > 4 * max_chars:
            raise CheckpointError(f"{path}: {key} is text of {dtype.itemsize // 4} characters "
                                  f"(at most {max_chars})")
        nbytes = info.file_size - offset
        raw = np.empty(nbytes, dtype=np.uint8)
        view, done = memoryview(raw), 0
        while done < nbytes:
            got = fh.readinto(view[done:done + (1 << 20)])
            if not got:
                raise _Unreadable(f"{key} ends early")
            done += got
        if fh.read(1):  # also makes zipfile check the member's CRC
            raise _Unreadable(f"{key} has trailing data")
    data = raw.view(dtype)
    return data.reshape(shape[::-1]).T if fortran else data.reshape(shape)


def _open(path, what):
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no {what} at {path}")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic[:1] == b"\x80":
        raise CheckpointError(f"{path} holds pickled data, which is never loaded")
    if magic != b"PK\x03\x04":
        raise CheckpointError(f"{path} is not an .npz archive (truncated or corrupt); nothing "
                              "in it was loaded")
    return path


def _reading(path, what, read, *args, **kwargs):
    """``read(path, zipfile, ...)`` on the archive at ``path``; a missing, pickled or broken
    file is a one-line CheckpointError calling it a ``what`` ("checkpoint", "trace file")."""
    path = _open(path, what)
    try:
        with zipfile.ZipFile(path) as zf:
            return read(path, zf, *args, **kwargs)
    except _Unreadable as exc:
        raise _corrupt(path, str(exc), what) from None
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, OverflowError) as exc:
        if isinstance(exc, CheckpointError):
            raise
        raise _corrupt(path, f"{type(exc).__name__}: {exc}", what) from exc


def _guarded(fn):
    """``fn(path, zipfile, ...)`` as ``f(path, ...)``, reading a checkpoint (:func:`_reading`)."""
    def wrapper(path, *args, **kwargs):
        return _reading(path, "checkpoint", fn, *args, **kwargs)
    wrapper.__doc__ = fn.__doc__
    return wrapper


def _meta(path, zf, members):
    if "__meta__" not in members:
        raise CheckpointError(f"{path} has no metadata; it is not a teac-np checkpoint")
    text = _read_member(zf, members["__meta__"], path, "__meta__", (), MAX_META_CHARS)
    if text.dtype.kind != "U":
        raise CheckpointError(f"{path} has unreadable metadata (not text)")
    try:
        meta = parse_json(str(text))
    except UnreadableText as exc:
        raise CheckpointError(f"{path} has unreadable metadata (__meta__): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") not in (FORMAT, FORMAT_1):
        raise CheckpointError(f"{path} is not a {FORMAT} (or {FORMAT_1}) file")
    return meta


@_guarded
def read_meta(path, zf):
    """A checkpoint's metadata alone (no array is read): to validate before :func:`load`."""
    return _meta(path, zf, _directory(zf, path, os.path.getsize(path)))


@_guarded
def load(path, zf, expected=None, skip=()):
    """Read a checkpoint: returns ``(arrays, meta)`` or raises :class:`CheckpointError`.

    ``expected`` maps each allowed name to its reference array or :class:`Rows` (a dimension
    may be ``Upto(n)``); a member it does not name, or whose header declares another shape
    or dtype, is refused before its data is read, unless its name starts with a prefix in
    ``skip`` (then it is left unread). Without ``expected`` every member is read, each still
    checked against its own declared size.
    """
    members = _directory(zf, path, os.path.getsize(path))
    meta = _meta(path, zf, members)
    names = [k for k in members if k != "__meta__"]
    if expected is not None:
        names = [k for k in names if not k.startswith(tuple(skip)) or k in expected]
        unknown = sorted(k for k in names if k not in expected)
        if unknown:
            raise CheckpointError(f"{path} has unexpected members {', '.join(unknown)}; "
                                  "nothing was loaded")
    arrays = {}
    for key in names:
        ref = None if expected is None else expected[key]
        shape = None if ref is None else spec_shape(ref)
        arrays[key] = _read_member(zf, members[key], path, key, shape, ref=ref)
    return arrays, meta


def _every_member(path, zf, max_members):
    members = _directory(zf, path, os.path.getsize(path), max_members)
    return {key: _read_member(zf, member, path, key) for key, member in members.items()}


def read_arrays(path, what=".npz file", max_members=MAX_MEMBERS):
    """Every array of a plain ``.npz`` (what ``numpy.savez`` writes; no metadata needed), as
    ``{name: array}``, read with a checkpoint's checks: no pickle, no compressed member, each
    member a number array or a text scalar whose declared size is the size it holds.

    ``what`` names the file in messages ("no trace file at PATH", "PATH is not a readable
    trace file (truncated or corrupt): ..."); ``max_members`` bounds how many arrays it may
    hold. Raises :class:`CheckpointError`, one line naming the file.
    """
    return _reading(path, what, _every_member, max_members)
