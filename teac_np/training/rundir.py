"""A run directory's integrity: one process at a time, and a resume that trusts the run.

- :class:`RunLock`: the process training a run holds an exclusive ``flock`` on
  ``run.lock`` for its whole life; the kernel drops it if the process dies, so a stale lock
  never blocks a later resume. A second process is refused with the holder's PID.
- :func:`run_config`: the run's own ``config.json``, validated, is the truth on resume; the
  checkpoint must agree with it (:func:`check_meta`) in everything but ``total_steps``.
- :func:`last_info`: the metadata's diagnostics, each in its range (``state_ranges``).
- :func:`kept`: what a run stopped by an error leaves behind, for its message.
- :func:`truncate_progress`: ``progress.csv`` is cut back to its last complete row at or
  before the checkpoint's step (a last line without its newline was cut mid-write).
"""

from __future__ import annotations

import csv
import fcntl
import os
from pathlib import Path

from teac_np.training import state_ranges
from teac_np.training.checkpoint import FORMAT, CheckpointError, check_algo
from teac_np.training.checkpoint_checks import UnreadableText, parse_json
from teac_np.training.config import from_dict
from teac_np.training.ppo_config import algo_mismatch, algo_name, any_from_dict
from teac_np.training.provenance import recorded_checkpoint_format

LOCK_NAME = "run.lock"
MAY_CHANGE_ON_RESUME = ("total_steps",)


class RunDirError(ValueError):
    """A run directory that cannot be used: locked by another process, unwritable, edited."""


def make_run_dir(path):
    """Create ``path`` (and parents), with an error naming it when that is impossible."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise RunDirError(f"cannot use {path} as a run directory: a file is in the way "
                          f"({exc.strerror})") from exc
    except OSError as exc:
        raise RunDirError(f"cannot create run directory {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise RunDirError(f"run directory {path} is not writable")
    return path


class RunLock:
    """Exclusive lock on a run directory, as a context manager (re-entering is a no-op).

    An OS ``flock`` on ``DIR/name``, released by the kernel if the process dies; a second
    holder gets an error naming the first one's PID. A sweep's directory uses the same lock
    under another name (``sweep.lock``, ``holder="sweep"``).
    """

    def __init__(self, run_dir, name=LOCK_NAME, holder="teac-np process"):
        self.path = Path(run_dir) / name
        self.holder = holder
        self._fd = None

    def acquire(self):
        if self._fd is not None:
            return self
        make_run_dir(self.path.parent)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(f"{self.path.parent} is in use by another {self.holder} "
                              f"(PID {holder}); wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self):
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    @property
    def held(self):
        return self._fd is not None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def recorded_config(run_dir, total_steps=None):
    """``(path, values)``: the path of the run's ``config.json`` and its ``config`` object
    (with a new step budget, if given), read without trusting the file: a missing,
    unreadable (malformed, too deeply nested, an integer too long) or shapeless file is a
    one-line RunDirError naming it. The values are not validated yet."""
    path = Path(run_dir) / "config.json"
    try:
        data = parse_json(path.read_bytes())
    except FileNotFoundError:
        raise RunDirError(f"{path} is missing; it is the run's record of its config, so "
                          "the run cannot be resumed without it") from None
    except (OSError, UnreadableText) as exc:
        raise RunDirError(f"{path} is not readable JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise RunDirError(f"{path} has no \"config\" object")
    values = dict(data["config"])
    if total_steps is not None:
        values["total_steps"] = int(total_steps)
    return path, values


def run_config(run_dir, total_steps=None):
    """The run's validated config from ``config.json`` (with a new step budget, if given)."""
    path, values = recorded_config(run_dir, total_steps)
    why = algo_mismatch(values, "teac")
    if why:
        raise RunDirError(f"{path} does not hold a TEAC config: the config {why}")
    try:
        return from_dict(values)
    except (TypeError, ValueError) as exc:
        raise RunDirError(f"{path} holds an invalid config: {exc}") from exc


def check_meta(meta, config, path, obs_dim=None, act_dim=None, run_dir=None):
    """Refuse a checkpoint whose metadata contradicts the run's config.json (``config``, a
    TEAC or PPO config): its algorithm, its config in all but ``total_steps``, its env, its
    dimensions (those given) and its format. ``run_dir`` given, the format must be the one
    that run's config.json records (:func:`provenance.recorded_checkpoint_format`; one
    written before the record began allows either format TEAC has written); a PPO
    checkpoint is always of the current format."""
    algo = getattr(config, "algo", "teac")
    check_algo(meta, algo, path, f"the run's config.json is {algo_name(algo)}'s")
    try:
        recorded = any_from_dict(meta["config"]).to_dict()
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} has an invalid config: {exc}") from exc
    mine = config.to_dict()
    for key in [k for k in mine if k not in MAY_CHANGE_ON_RESUME]:
        if recorded[key] != mine[key]:
            raise CheckpointError(f"{path} was written with {key}={recorded[key]!r}, but the "
                                  f"run's config.json has {key}={mine[key]!r}; it belongs to "
                                  "another run")
    if meta.get("env") != config.env:
        raise CheckpointError(f"{path}: env = {meta.get('env')!r} in its metadata, but the "
                              f"run's config.json has env {config.env!r}")
    check_dims(meta, path, config.env, obs_dim, act_dim)
    want = FORMAT if algo == "ppo" else recorded_checkpoint_format(run_dir) if run_dir else None
    if want is not None and meta.get("format") != want:
        source = ("every PPO checkpoint's" if algo == "ppo" else
                  f"what {Path(run_dir) / 'config.json'} records as checkpoint_format")
        raise CheckpointError(f"{path}: format = {meta.get('format')!r} in its metadata, but "
                              f"{want!r} is {source}: the file is another run's, or edited")


def check_dims(meta, path, env, obs_dim=None, act_dim=None):
    """Refuse a checkpoint whose recorded dimensions differ from the environment's (a
    dimension given as None is not checked)."""
    for key, want in (("obs_dim", obs_dim), ("act_dim", act_dim)):
        if want is not None and meta.get(key) != want:
            raise CheckpointError(f"{path} was written for {key}={meta.get(key)!r}, but "
                                  f"{env} has {key}={want}")


def last_info(meta, path, arrays=None, config=None):
    """The diagnostics of the last update block, and the counts of the updates since the last
    evaluation (``progress.INTERVAL_KEYS``), recorded in the metadata, as floats; given the
    checkpoint's (checked) ``arrays`` and the run's ``config``, each in its valid range
    (``state_ranges.check_last_info``)."""
    raw = meta.get("last_info", {})
    if not isinstance(raw, dict):
        raise CheckpointError(f"{path} has malformed last_info metadata: {raw!r:.60} is not "
                              "an object")
    for key, value in raw.items():
        if type(value) not in (int, float):  # a JSON true is not a count or a loss
            raise CheckpointError(f"{path}: last_info.{key} = {value!r:.60} is not a number")
    info = {str(k): float(v) for k, v in raw.items()}
    if arrays is not None:
        state_ranges.check_last_info(info, arrays, config, path)
    return info


def kept(out, saved_step, first_save=None):
    """What a run stopped by an error leaves in ``out``, for its one-line message: the
    checkpoint of ``saved_step``, or none yet (saved first at step ``first_save``, if
    given)."""
    path = Path(out) / "checkpoint.npz"
    if saved_step is None:
        first = "" if first_save is None else f"; the first is saved at step {first_save}"
        return f"no checkpoint was written ({path} does not exist{first})"
    return f"the checkpoint of step {saved_step} in {path} is kept"


def truncate_progress(path, step, columns):
    """Keep the header and the complete rows with ``step`` <= the checkpoint's step."""
    path = Path(path)
    if not path.exists():
        return
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    header = next(csv.reader([lines[0]])) if lines else []
    if header and header == list(columns)[:len(header)] and len(header) < len(columns):
        raise RunDirError(f"{path} was written by an older teac-np (its header lacks "
                          f"{', '.join(columns[len(header):])}); resume it with that version")
    if header != list(columns):
        raise RunDirError(f"{path} does not start with the header {','.join(columns)}")
    keep = [lines[0] if lines[0].endswith("\n") else lines[0] + "\n"]
    for number, line in enumerate(lines[1:], start=2):
        if not line.endswith("\n"):
            break  # cut mid-write: dropped, never glued to
        row = next(csv.reader([line]))
        try:
            row_step = int(row[0])
        except (IndexError, ValueError):
            raise RunDirError(f"{path} line {number} has no step: {line.strip()!r}") from None
        if row_step <= step:
            keep.append(line)
    if "".join(keep) != text:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(keep))
        os.replace(tmp, path)
