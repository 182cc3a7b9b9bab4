"""Reading run directories: progress, config, the values a sweep gave them, and groups.

A run directory holds ``progress.csv`` and ``config.json``; a sweep's run directories sit
under its directory as ``key=value/…/seed=K`` (``teac_np.training.sweep_spec``), and those
components are the run's *swept values*. Groups are the runs that share a setting and
differ only in their seed; statistics are over a group's seeds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from teac_np.analysis.progress_csv import read_progress
from teac_np.training.checkpoint_checks import UnreadableText, parse_json

PER_RUN_FIELDS = ("seed", "total_steps", "blas_threads")  # differ between seeds, not setups


def read_config(run_dir):
    """The ``config`` object of a run's ``config.json`` ({} when the run has none)."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        return {}
    try:
        data = parse_json(path.read_bytes())
    except UnreadableText as exc:
        raise ValueError(f"{path} is not readable JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise ValueError(f"{path} has no \"config\" object")
    for key, value in data["config"].items():
        _check_config_value(path, key, value)
    return data["config"]


# The fields the tables and figures read by name, and their types (a whole count > 0).
CONFIG_TYPES = {"env": str, "variant": str, "peer": str, "algo": str, "total_steps": int,
                "eval_every": int, "seed": int}


def _check_config_value(path, key, value):
    """A config value the tables can group and label by: a string, a finite number, a
    bool, null, or a list of those (``hidden``); the fields of CONFIG_TYPES of their type."""
    kind = CONFIG_TYPES.get(key)
    if kind is int:
        ok = type(value) is int and (value >= 0 if key == "seed" else value > 0)
    elif kind is str:
        ok = isinstance(value, str)
    else:
        ok = _scalar(value) or (isinstance(value, list) and all(map(_scalar, value)))
    if not ok:
        want = {int: "a whole number" + (" >= 0" if key == "seed" else " > 0"),
                str: "a string"}.get(kind, "a string, finite number, bool, null or a list "
                                           "of those")
        raise ValueError(f"{path}: config.{key} = {value!r:.80} is not {want}")


def _scalar(value):
    if isinstance(value, float):
        return math.isfinite(value)
    return value is None or isinstance(value, str | int | bool)


def find_runs(paths):
    """Run directories named by ``paths``: a run itself, or every run below a directory."""
    runs = []
    for path in map(Path, paths):
        if (path / "progress.csv").exists():
            runs.append(path)
            continue
        below = sorted(p.parent for p in path.rglob("progress.csv")) if path.is_dir() else []
        if not below:
            raise FileNotFoundError(f"{path} holds no run (no progress.csv in or below it)")
        runs.extend(below)
    return runs


def swept_values(run_dir):
    """``{key: value}`` from the run's ``key=value`` path components (a sweep's naming)."""
    values = {}
    for part in Path(run_dir).parts:
        key, sep, value = part.partition("=")
        if sep and key:
            values[key] = value
    return values


def sweep_state(run_dir):
    """The run's state in the ``sweep.json`` of the sweep holding it, or None."""
    run_dir = Path(run_dir).resolve()
    for parent in run_dir.parents:
        record = parent / "sweep.json"
        if record.is_file():
            try:
                runs = parse_json(record.read_bytes()).get("runs", {})
                entry = runs.get(run_dir.relative_to(parent).as_posix(), {})
            except (OSError, ValueError, AttributeError):
                return None
            return entry.get("state") if isinstance(entry, dict) else None
    return None


def run_variant(config):
    """A run's variant; for a peer's run (``python -m teac_np.bench.peer_train``, whose
    config has ``peer`` and ``algo`` and no variant) the peer and algorithm, e.g.
    ``sb3-ppo``; ``unknown`` for a run that names neither."""
    if "variant" in config:
        return config["variant"]
    if "peer" in config:
        return f"{config['peer']}-{config.get('algo', 'unknown')}"
    return "unknown"


def field_value(run_dir, config, key):
    """The run's value of ``key``: its swept value, else its config field (``variant``:
    :func:`run_variant`, so a peer's run has one); None when it has neither."""
    swept = swept_values(run_dir)
    if key in swept:
        return swept[key]
    if key == "variant" and ("variant" in config or "peer" in config):
        return run_variant(config)
    return config.get(key)


def run_labels(configs):
    """Each run's group: its variant (:func:`run_variant`), plus every setting in which runs
    of that variant differ (seeds, step budgets and thread counts aside), e.g. ``teac,
    dual_optimizer=sgd`` and ``teac, dual_optimizer=adam``; runs of one setup on several
    seeds share a label."""
    by_variant = {}
    for config in configs:
        by_variant.setdefault(run_variant(config), []).append(config)
    varying = {}
    for variant, group in by_variant.items():
        keys = set().union(*group) - {"variant", *PER_RUN_FIELDS}
        varying[variant] = sorted(k for k in keys if len({json.dumps(c.get(k), sort_keys=True)
                                                          for c in group}) > 1)
    return [", ".join([variant := run_variant(c),
                       *(f"{k}={c.get(k)}" for k in varying[variant])]) for c in configs]


def _any_algorithms_field(key):
    """Whether ``key`` is a config field of some algorithm (TEAC's, PPO's or a peer's)."""
    from dataclasses import fields

    from teac_np.training.config import TEACConfig
    from teac_np.training.peer_config import PeerConfig
    from teac_np.training.ppo_config import PPOConfig

    return any(key == f.name for cls in (TEACConfig, PPOConfig, PeerConfig)
               for f in fields(cls))


def _labels_by(loaded, by):
    """Each run's label from the fields ``by``. A field of another algorithm's config (PPO
    has no ``log_std_min``) is left out of a run's label; a field of no algorithm, neither
    swept nor in the run's config, is an error that names it, as is a field named twice."""
    twice = sorted({key for key in by if by.count(key) > 1})
    if twice:
        raise ValueError(f"--by {twice[0]}: the field is named twice")
    labels = []
    for run, _, config in loaded:
        parts = []
        for key in by:
            value = field_value(run, config, key)
            if value is None and key not in config:
                if _any_algorithms_field(key):
                    continue
                raise ValueError(f"--by {key}: run {run} has no swept value or config field "
                                 f"{key!r}")
            parts.append(f"{key}={value}")
        labels.append(", ".join(parts))
    return labels


def _value_order(run, by):
    """Sort key of a run by the fields ``by``: numbers by value (τ = 0.005 before 0.01),
    then text; the environment first, so each panel keeps the same order."""
    run_dir, _, config = run
    key = [(1, str(config.get("env")))]
    for field in by:
        value = field_value(run_dir, config, field)
        try:
            key.append((0, float(value)))
        except (TypeError, ValueError):
            key.append((1, str(value)))
    return key


def _named(labels, names):
    """``labels`` with each one that ``names`` maps replaced by its stable name; a label of
    ``names`` that is no group's, or a name given to two groups, is an error naming it."""
    present = set(labels)
    for label, name in names.items():
        if label not in present:
            raise ValueError(f"--name {label!r}: no such group; the groups are "
                             + "; ".join(sorted(present)))
        if name in present - {label}:
            raise ValueError(f"--name {label!r} {name!r}: {name!r} is another group's label")
    given = {}
    for label, name in names.items():
        if name in given:
            raise ValueError(f"--name {name!r}: given to two groups, {given[name]!r} and "
                             f"{label!r}")
        given[name] = label
    return [names.get(label, label) for label in labels]


def group_runs(run_dirs, by=None, names=None):
    """Runs grouped by the fields ``by`` (swept values or config fields), or by default by
    their swept values other than the seed (sweep runs) or :func:`run_labels`.

    ``names`` maps a group's label to the configuration's stable name, which then labels
    the group (``{"variant=teac, log_std_min=-20.0": "teac-dual-adam"}``): every label it
    names must be a group, and no two groups may get one name.

    Returns ``{label: [(run_dir, progress, config), …]}``: with ``by``, groups in the order
    of their values (numbers by value); otherwise in the order runs were given.
    """
    loaded = [(run, read_progress(run), read_config(run)) for run in run_dirs]
    if by:
        labels = _labels_by(loaded, by)
        order = sorted(range(len(loaded)), key=lambda i: _value_order(loaded[i], by))
        loaded, labels = [loaded[i] for i in order], [labels[i] for i in order]
    elif all(set(swept_values(run)) - {"seed"} for run, _, _ in loaded):
        labels = [", ".join(f"{k}={v}" for k, v in swept_values(run).items() if k != "seed")
                  for run, _, _ in loaded]
        if len({config.get("peer") for _, _, config in loaded}) > 1:
            # a peer's sweep beside ours, with the same paths: never one group
            labels = [label if "variant=" in label or run_variant(config) in label
                      else f"{run_variant(config)}, {label}"
                      for label, (_, _, config) in zip(labels, loaded, strict=True)]
    else:
        labels = run_labels([c for _, _, c in loaded])
    if names:
        labels = _named(labels, names)
    envs = {config.get("env") for _, _, config in loaded}
    if len(envs) > 1:
        labels = [f"{c.get('env')}: {label}" for label, (_, _, c) in zip(labels, loaded,
                                                                         strict=True)]
    groups = {}
    for label, run in zip(labels, loaded, strict=True):
        groups.setdefault(label, []).append(run)
    return groups


def aligned(runs, column):
    """Every evaluation step of any run, and the (runs, steps) matrix of ``column``.

    A run that has no row at a step (it stopped early, e.g. on a NaN) has NaN there, so
    statistics over seeds at that step use the runs that reached it.
    """
    steps = np.array(sorted(set().union(*(prog["step"].tolist() for _, prog, _ in runs))))
    values = np.full((len(runs), len(steps)), np.nan)
    index = {s: i for i, s in enumerate(steps.tolist())}
    for r, (_, prog, _) in enumerate(runs):
        if column not in prog:
            continue
        for s, v in zip(prog["step"].tolist(), prog[column], strict=True):
            values[r, index[s]] = v
    return steps, values
