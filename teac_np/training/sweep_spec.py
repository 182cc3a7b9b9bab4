"""Sweep specs: a TOML file that names a base config and the values to sweep.

    [base]                      # any train field, by its config name
    env = "Hopper-v5"
    total_steps = 100_000

    [grid]                      # the runs are the product of these lists
    variant = ["teac", "sac"]
    seed = [0, 1, 2]

    [[zip]]                     # optional groups of values that go together, index by index;
    label = ["small", "large"]  # ``label`` (optional) names the group's entry in run paths
    tau = [0.005, 0.1]

    [variants.sac]              # optional: values for the runs of one variant only, not in
    dual_param = "direct"       # their paths (a run whose variant's preset has since changed)

Every run is ``make_config`` of the base, then its grid and zip values (``algo = "ppo"`` in
[base] makes them PPO runs, of ``make_ppo_config`` and its fields; ``algo = "sb3-sac"`` or
``"sb3-ppo"`` makes them Stable-Baselines3 runs of the peer runner, of ``make_peer_config``
and its fields, which need the ``bench`` extra); a run's directory is
its swept values in spec order, ``seed`` last (``variant=teac/tau=0.01/seed=2``), or the
zip group's ``label`` in place of the group's other values. Runs are ordered seed-major, so
a sweep stopped half-way has the same seeds done for every setting.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import typing
from dataclasses import dataclass
from pathlib import Path

from teac_np.training.checkpoint_checks import UnreadableText, parse_toml
from teac_np.training.config import VARIANTS, TEACConfig, make_config
from teac_np.training.envs import EnvError, trusted_env_id
from teac_np.training.peer_config import is_peer, make_peer_config
from teac_np.training.ppo_config import config_class, make_ppo_config

SECTIONS = ("base", "grid", "zip", "variants")
MAX_RUNS = 10_000  # the largest committed spec has 35; a product beyond this is not a sweep
_SAFE = re.compile(r"^[A-Za-z0-9._+-]+$")


class SpecError(ValueError):
    """A spec that cannot be run; the message names the file and the key."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its directory name, the values it sets, and its config."""

    name: str
    values: dict
    config: TEACConfig


def _field_types(cls=TEACConfig):
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _check_value(where, name, value, kind):
    """TOML value ``value`` for config field ``name``, as the field's type, or a SpecError."""
    kinds = [t for t in typing.get_args(kind) if t is not type(None)] or [kind]
    if value == "none" and type(None) in typing.get_args(kind):
        return None  # TOML has no null: "none" leaves an optional field to its rule (eta)
    base = kinds[0]
    if name == "hidden":
        if not (isinstance(value, list) and value and all(type(v) is int for v in value)):
            raise SpecError(f"{where}: hidden must be a list of integer widths, got {value!r}")
        return tuple(value)
    if base is bool:
        ok = isinstance(value, bool)
    elif base is int:
        ok = type(value) is int
    elif base is float:
        ok = type(value) in (int, float) and math.isfinite(value)
        value = float(value) if ok else value
    else:
        ok = isinstance(value, str)
    if not ok:
        raise SpecError(f"{where}: {name} must be {base.__name__}, got {value!r}")
    return value


def _value_text(value):
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    return str(value)


def load_spec(path):
    """The parsed TOML of ``path`` (a dict), or a SpecError naming the file."""
    path = Path(path)
    try:
        return parse_toml(path.read_bytes())
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except OSError as exc:
        raise SpecError(f"{path}: cannot read: {exc}") from None
    except UnreadableText as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None


def expand(spec, where="spec"):
    """The runs of a parsed spec, validated: every config built before anything runs."""
    unknown = set(spec) - set(SECTIONS)
    if unknown:
        raise SpecError(f"{where}: unknown section {sorted(unknown)[0]!r}; sections are "
                        f"{', '.join(SECTIONS)}")
    base = _table(spec.get("base", {}), f"{where} [base]")
    try:
        types = _field_types(config_class(base.get("algo", "teac")))
    except ValueError as exc:
        raise SpecError(f"{where} [base]: {exc}") from None
    for name, value in base.items():
        _known(where + " [base]", name, types)
        base[name] = _check_value(f"{where} [base]", name, value, types[name])
    axes = []  # each axis: (keys, list of value tuples, label or None)
    for name, values in _table(spec.get("grid", {}), f"{where} [grid]").items():
        _known(where + " [grid]", name, types)
        values = _list(f"{where} [grid] {name}", values)
        axes.append(((name,), [(_check_value(f"{where} [grid] {name}", name, v, types[name]),)
                               for v in values], None))
    zips = spec.get("zip", [])
    if not isinstance(zips, list):
        raise SpecError(f"{where}: zip must be an array of tables ([[zip]])")
    labels = 0
    for k, group in enumerate(zips):
        group = _table(group, f"{where} [[zip]] #{k + 1}")
        axes.append(_zip_axis(f"{where} [[zip]] #{k + 1}", group, types))
        labels += "label" in group
    if labels > 1:
        raise SpecError(f"{where}: only one [[zip]] group may have a label")
    _check_size(where, axes)
    names = [key for keys, _, _ in axes for key in keys]
    repeated = {n for n in names if names.count(n) > 1} | (set(names) & set(base))
    if repeated:
        raise SpecError(f"{where}: {sorted(repeated)[0]} is set in more than one place")
    if spec.get("variants") and base.get("algo", "teac") != "teac":
        raise SpecError(f"{where}: [variants] tables are for TEAC's variants; a spec with "
                        f"algo {base['algo']!r} has none")
    per_variant = _variants(where, spec.get("variants", {}), types, set(names) | set(base))
    return _runs(where, base, axes, per_variant)


def _check_size(where, axes):
    """Refuse, before any run's config is built, a product of more than MAX_RUNS runs: a
    few lines of lists would otherwise expand to millions of configs (time and memory)."""
    n = math.prod(len(rows) for _, rows, _ in axes)
    if n > MAX_RUNS:
        sizes = " × ".join(f"{len(rows)} {'/'.join(keys)}" for keys, rows, _ in axes)
        raise SpecError(f"{where}: the grid and zip groups make {n:,} runs ({sizes}), more "
                        f"than {MAX_RUNS:,}; split the sweep")


def _variants(where, table, types, taken):
    """``[variants.NAME]`` tables: ``{variant: {field: value}}``, checked like [base]."""
    out = {}
    for variant, fields in _table(table, f"{where} [variants]").items():
        here = f"{where} [variants.{variant}]"
        if variant not in VARIANTS:
            raise SpecError(f"{here}: unknown variant; choose from {', '.join(VARIANTS)}")
        fields = _table(fields, here)
        for name, value in fields.items():
            _known(here, name, types)
            if name in taken or name == "variant":
                raise SpecError(f"{here}: {name} is set in more than one place")
            fields[name] = _check_value(here, name, value, types[name])
        out[variant] = fields
    return out


def _runs(where, base, axes, per_variant=None):
    axes = sorted(axes, key=lambda ax: ax[0] == ("seed",))  # seed last in the path
    seed_axis = [ax for ax in axes if ax[0] == ("seed",)]
    other = [ax for ax in axes if ax[0] != ("seed",)]
    runs, seen = [], {}
    outer = seed_axis[0][1] if seed_axis else [()]
    for seed_values in outer:
        for combo in itertools.product(*(ax[1] for ax in other)):
            values, parts = dict(base), []
            for (keys, _, label), entry in zip(other, combo, strict=True):
                if label is not None:
                    parts.append(f"label={entry[0]}")
                    entry = entry[1:]
                    keys = keys[1:]
                for key, value in zip(keys, entry, strict=True):
                    values[key] = value
                    if label is None:
                        parts.append(f"{key}={_value_text(value)}")
            if seed_axis:
                values["seed"] = seed_values[0]
                parts.append(f"seed={seed_values[0]}")
            values.update((per_variant or {}).get(values.get("variant", "teac"), {}))
            name = "/".join(parts) or "run"
            runs.append(Run(name, values, _config(where, name, values)))
    for run in runs:
        key = tuple(sorted(run.config.to_dict().items(), key=lambda kv: kv[0]))
        key = repr(key)
        if key in seen:
            raise SpecError(f"{where}: runs {seen[key]} and {run.name} have the same config "
                            "(a duplicate run)")
        seen[key] = run.name
    return runs


def _zip_axis(where, group, types):
    if not group:
        raise SpecError(f"{where}: an empty zip group")
    lengths = set()
    columns = {}
    for name, values in group.items():
        if name != "label":
            _known(where, name, types)
        columns[name] = _list(f"{where} {name}", values)
        lengths.add(len(columns[name]))
    if len(lengths) != 1:
        raise SpecError(f"{where}: the lists of a zip group must have one length, got "
                        f"{', '.join(f'{k}: {len(v)}' for k, v in columns.items())}")
    keys = (["label"] if "label" in columns else []) + [k for k in columns if k != "label"]
    if "label" in columns:
        for value in columns["label"]:
            if not (isinstance(value, str) and _SAFE.match(value)):
                raise SpecError(f"{where}: label {value!r} must be letters, digits, . _ + -")
        if len(set(columns["label"])) != len(columns["label"]):
            raise SpecError(f"{where}: labels repeat")
    rows = []
    for i in range(lengths.pop()):
        rows.append(tuple(columns[k][i] if k == "label" else
                          _check_value(f"{where} {k}", k, columns[k][i], types[k])
                          for k in keys))
    return tuple(keys), rows, "label" if "label" in columns else None


def _config(where, name, values):
    values = dict(values)
    ppo = values.get("algo") == "ppo"
    peer = is_peer(values.get("algo"))
    variant = values.pop("variant", "ppo" if ppo else None if peer else "teac")
    for key, value in values.items():
        if isinstance(value, str) and not _SAFE.match(value) and key != "env":
            raise SpecError(f"{where}: run {name}: {key} {value!r} has characters a run "
                            "directory cannot carry")
    if "/" in str(values.get("env", "")) or ".." in str(values.get("env", "")):
        raise SpecError(f"{where}: run {name}: env {values['env']!r} cannot name a directory")
    if "env" in values:  # a spec is a file: its ids are looked up, never imported
        try:
            trusted_env_id(values["env"], source=where)
        except EnvError as exc:
            raise SpecError(str(exc)) from None
    try:
        make = make_peer_config if peer else make_ppo_config if ppo else make_config
        return make(variant, **values)
    except ValueError as exc:
        raise SpecError(f"{where}: run {name}: {exc}") from None


def _known(where, name, types):
    if name not in types:
        raise SpecError(f"{where}: unknown config field {name!r}")


def _table(value, where):
    if not isinstance(value, dict):
        raise SpecError(f"{where} must be a table")
    return dict(value)


def _list(where, values):
    if not isinstance(values, list):
        raise SpecError(f"{where}: must be a list of values, got {values!r}")
    if not values:
        raise SpecError(f"{where}: an empty list (a sweep needs at least one value)")
    return values
