"""Sweep specs: the runs a TOML spec names, and one clear error for each kind of bad spec."""

from __future__ import annotations

import dataclasses
import re

import pytest
from helpers_sweep import cli, write_spec

from teac_np.training.config import TEACConfig
from teac_np.training.runner import config_flags
from teac_np.training.sweep_spec import SpecError, expand, load_spec

DEFAULTS = {f.name: f.default for f in dataclasses.fields(TEACConfig)}

BASE = {"base": {"env": "Hopper-v5", "total_steps": 2000}}


def test_grid_is_the_product_seed_major_and_named_by_swept_values():
    runs = expand({**BASE, "grid": {"variant": ["teac", "sac"], "tau": [0.01, 0.1],
                                    "seed": [0, 1]}})
    assert [r.name for r in runs[:4]] == ["variant=teac/tau=0.01/seed=0",
                                          "variant=teac/tau=0.1/seed=0",
                                          "variant=sac/tau=0.01/seed=0",
                                          "variant=sac/tau=0.1/seed=0"]
    assert len(runs) == 8 and runs[4].name.endswith("seed=1")
    sac = runs[2].config
    assert (sac.variant, sac.alpha_init, sac.learn_alpha, sac.tau, sac.total_steps) == \
        ("sac", 0.0, False, 0.01, 2000)  # the variant's preset, then the swept values


def test_zip_values_go_together_and_a_label_names_them():
    spec = {**BASE, "grid": {"seed": [3]},
            "zip": [{"label": ["small", "large"], "tau": [0.005, 0.1], "lr_alpha": [1e-4, 1e-3]}]}
    runs = expand(spec)
    assert [r.name for r in runs] == ["label=small/seed=3", "label=large/seed=3"]
    assert [(r.config.tau, r.config.lr_alpha) for r in runs] == [(0.005, 1e-4), (0.1, 1e-3)]


def test_none_leaves_an_optional_field_to_its_rule_and_is_refused_elsewhere():
    runs = expand({**BASE, "grid": {"eta": ["none", -2.0], "max_episode_steps": ["none", 500]}})
    assert [(r.config.eta, r.config.max_episode_steps) for r in runs] == \
        [(None, None), (None, 500), (-2.0, None), (-2.0, 500)]
    with pytest.raises(SpecError, match="tau must be float, got 'none'"):
        expand({**BASE, "grid": {"tau": ["none"]}})


@pytest.mark.parametrize(("spec", "message"), [
    ({**BASE, "grid": {"taux": [1]}}, "unknown config field 'taux'"),
    ({"base": {"hiden": [8]}}, "unknown config field 'hiden'"),
    ({**BASE, "grids": {}}, "unknown section 'grids'"),
    ({**BASE, "grid": {"seed": []}}, "seed: an empty list"),
    ({**BASE, "grid": {"seed": 3}}, "seed: must be a list"),
    ({**BASE, "grid": {"tau": [0.1, -1.0]}}, "run tau=-1.0: tau must be a finite number > 0"),
    ({**BASE, "grid": {"variant": ["teac", "ppo"]}}, "run variant=ppo: unknown variant 'ppo'"),
    ({**BASE, "grid": {"seed": [1, 1]}}, "have the same config (a duplicate run)"),
    ({**BASE, "grid": {"seed": [1.5]}}, "seed must be int"),
    ({**BASE, "grid": {"hidden": [[64, "x"]]}}, "hidden must be a list of integer widths"),
    ({**BASE, "grid": {"tau": [0.1]}, "zip": [{"tau": [0.2]}]}, "tau is set in more than one"),
    ({"base": {"seed": 1}, "grid": {"seed": [2]}}, "seed is set in more than one"),
    ({**BASE, "zip": [{"tau": [0.1, 0.2], "seed": [1]}]}, "must have one length"),
    ({**BASE, "zip": [{"label": ["a/b"], "tau": [0.1]}]}, "label 'a/b' must be"),
    ({**BASE, "zip": [{"label": ["a", "a"], "tau": [0.1, 0.2]}]}, "labels repeat"),
    ({"grid": {"env": ["../x"]}}, "cannot name a directory"),
    ({"grid": {"env": ["os:Hopper-v5"]}}, "which would import the module 'os'"),
    ({"grid": {"env": ["NoSuchEnv-v9"]}}, "not a registered Gymnasium id"),
])
def test_each_spec_error_names_the_field(spec, message):
    with pytest.raises(SpecError, match=message.replace("(", r"\(").replace(")", r"\)")):
        expand(spec, "spec.toml")


def test_a_grid_of_more_runs_than_a_sweep_holds_is_refused_before_any_config(monkeypatch):
    """Six lists of ten values (a few lines) made 10^6 configs: teac-np sweep was still
    building them a minute later. The product is refused first, and no config is built."""
    import teac_np.training.sweep_spec as sweep_spec

    built = []
    monkeypatch.setattr(sweep_spec, "_config", lambda *a: built.append(a))
    grid = {name: [0.001 * (i + 1) for i in range(10)]
            for name in ("tau", "lr_actor", "lr_critic", "kappa", "lr_alpha")}
    with pytest.raises(SpecError, match=r"spec.toml: the grid and zip groups make 1,000,000 "
                                        r"runs \(10 seed × 10 tau × .*\), more than 10,000"):
        expand({**BASE, "grid": {"seed": list(range(10)), **grid}}, "spec.toml")
    assert built == []


def test_a_bad_toml_file_is_one_line_naming_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[base\nenv = 1\n")
    with pytest.raises(SpecError, match="bad.toml: not valid TOML"):
        load_spec(path)
    done = cli("sweep", path, "--out", tmp_path / "sw")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "bad.toml: not valid TOML" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "sw").exists()  # nothing ran


def test_spec_errors_through_the_cli_exit_2_before_anything_runs(tmp_path):
    spec = write_spec(tmp_path, extra='[grid]\nseed = [0]\nlr_actor = [0.0]\n')
    done = cli("sweep", spec, "--out", tmp_path / "sw")
    assert done.returncode == 2 and "lr_actor must be a finite number > 0" in done.stderr
    assert not (tmp_path / "sw").exists()


def test_config_flags_rebuild_the_same_config():
    from teac_np.cli import _config_from_args, build_parser

    for run in expand({**BASE, "grid": {"variant": ["teac", "sac", "published-code"]},
                       "zip": [{"hidden": [[8, 8], [16]], "squash": [True, False]}]}):
        flags = config_flags(run.config)
        args = build_parser().parse_args(["train", "--out", "x", *flags])
        assert _config_from_args(args) == run.config


def test_every_committed_spec_expands_to_valid_runs():
    from pathlib import Path

    specs = sorted((Path(__file__).resolve().parents[1] / "results" / "specs").glob("*.toml"))
    assert specs, "results/specs holds the experiments' specs"
    for spec in specs:
        runs = expand(load_spec(spec), str(spec))
        # the figures' budget; PPO's Hopper runs are 1M steps (PPO needs far more samples),
        # and the runs on Tianshou's benchmark grid reach its step 100k, 10,000 later
        budget = {"ppo": 1_000_000, "sb3-ppo": 1_000_000}.get(
            getattr(runs[0].config, "algo", "teac"), 100_000)
        if spec.name.startswith("sac_tianshou_grid_"):
            budget = 110_000
        assert all(r.config.total_steps == budget for r in runs), spec


def test_every_committed_spec_still_makes_the_runs_its_committed_sweep_recorded():
    """A spec under results/specs and the sweep it made agree run for run: the same names and
    the same configs. A change of a variant's preset would otherwise make a spec silently
    describe other runs than the committed ones (the `teac` preset's log-std floor did).

    Bug caught: dropping `log_std_min = -20.0` from figure1_hopper.toml.
    """
    import json
    from pathlib import Path

    results = Path(__file__).resolve().parents[1] / "results"
    records = sorted(results.rglob("sweep.json"))
    assert records, "results holds the committed sweeps"
    for record_path in records:
        record = json.loads(record_path.read_text())
        spec = results / "specs" / Path(record["spec_file"]).name
        assert spec.is_file(), f"{record_path}: its spec {spec.name} is not in results/specs"
        runs = {r.name: r.config.to_dict() for r in expand(load_spec(spec), str(spec))}
        assert set(runs) == set(record["runs"]), f"{spec.name}: other runs than {record_path}"
        for name, config in runs.items():
            recorded = record["runs"][name]["config"]
            assert {k: config[k] for k in recorded} == recorded, (
                f"{spec.name}: run {name} now has another config than {record_path} records")
            added = {k: v for k, v in config.items() if k not in recorded}  # fields added since
            assert added == {k: DEFAULTS[k] for k in added}, (
                f"{spec.name}: run {name} sets fields its record does not have: {added}")


def test_variants_table_sets_fields_for_one_variant_only(tmp_path):
    """[variants.sac] applies to the sac runs and stays out of their paths."""
    spec = {"grid": {"variant": ["teac", "sac"], "seed": [0]},
            "variants": {"sac": {"dual_param": "direct", "dual_optimizer": "sgd"}}}
    runs = {r.name: r.config for r in expand(spec)}
    assert set(runs) == {"variant=teac/seed=0", "variant=sac/seed=0"}
    assert (runs["variant=sac/seed=0"].dual_param, runs["variant=sac/seed=0"].dual_optimizer) \
        == ("direct", "sgd")
    assert runs["variant=teac/seed=0"].dual_optimizer == "adam"


@pytest.mark.parametrize("variants, message", [
    ({"sca": {"tau": 0.1}}, "[variants.sca]: unknown variant"),
    ({"sac": {"tua": 0.1}}, "unknown config field 'tua'"),
    ({"sac": {"seed": 1}}, "seed is set in more than one place"),
    ({"sac": {"tau": "big"}}, "tau must be float"),
])
def test_variants_table_errors_name_the_table_and_key(variants, message):
    spec = {"grid": {"variant": ["teac", "sac"], "seed": [0]}, "variants": variants}
    with pytest.raises(SpecError, match=re.escape(message)):
        expand(spec, "s.toml")
