"""The configuration: documented fields, variant presets, validation, dict round trips."""

from __future__ import annotations

import dataclasses
import json

import pytest

from teac_np.training.config import VARIANTS, TEACConfig, field_docs, from_dict, make_config


def test_every_field_has_a_one_line_docstring():
    docs = field_docs(TEACConfig)
    names = [f.name for f in dataclasses.fields(TEACConfig)]
    assert sorted(docs) == sorted(names)
    for name in names:
        assert docs[name] and "\n" not in docs[name], name


def test_teac_defaults_follow_table_1():
    c = make_config()
    assert (c.gamma, c.tau, c.kappa, c.batch_size, c.buffer_size) == (0.99, 0.005, 0.005, 100,
                                                                       1_000_000)
    assert (c.lr_actor, c.lr_critic, c.lr_alpha, c.lr_beta) == (1e-3, 1e-3, 1e-4, 1e-3)
    assert c.hidden == (256, 256) and c.learn_alpha and c.learn_beta
    assert c.resolved_eta(3) == -3.0
    assert make_config(eta=0.5).resolved_eta(3) == 0.5


def test_sac_variant_fixes_alpha_at_zero():
    c = make_config("sac")
    assert (c.alpha_init, c.learn_alpha) == (0.0, False)
    assert (c.beta_init, c.learn_beta) == (1.0, True)


def test_trust_region_variant_fixes_beta_at_zero():
    c = make_config("trust-region")
    assert (c.beta_init, c.learn_beta) == (0.0, False)
    assert (c.alpha_init, c.learn_alpha) == (1.0, True)


def test_published_code_variant_sets_its_departures():
    c = make_config("published-code")
    assert c.old_logp_source == "independent-sample"
    assert c.actor_old_term is False
    assert c.dual_param == "log" and c.dual_optimizer == "adam"
    for name in ("teac", "paper"):
        c = make_config(name)
        assert (c.old_logp_source, c.actor_old_term, c.dual_param) == (
            "same-action", True, "direct")


def test_teac_is_the_papers_equations_with_adam_on_the_duals_and_a_log_std_floor():
    """`teac` (teac-floor) differs from `paper` (teac-paper) in the dual step (Adam on the
    projected duals) and the log-std floor (−5) only; `paper` keeps Eq. 49's plain step and
    the published −20."""
    teac, paper = make_config("teac").to_dict(), make_config("paper").to_dict()
    differ = {k for k in teac if teac[k] != paper[k]}
    assert differ == {"variant", "dual_optimizer", "log_std_min"}
    assert (teac["dual_optimizer"], paper["dual_optimizer"]) == ("adam", "sgd")
    assert (teac["log_std_min"], paper["log_std_min"]) == (-5.0, -20.0)
    assert paper["target_kl"] == "sample" and paper["tau"] == 0.005


def test_explicit_values_override_the_preset():
    c = make_config("sac", beta_init=0.2, tau=0.01)
    assert (c.alpha_init, c.learn_alpha, c.beta_init, c.tau) == (0.0, False, 0.2, 0.01)


@pytest.mark.parametrize("variant", VARIANTS)
def test_from_dict_to_dict_round_trip(variant):
    c = make_config(variant, hidden=[64, 32], eta=-2.5, seed=7, env="Pendulum-v1")
    d = c.to_dict()
    assert d["hidden"] == [64, 32] and d["variant"] == variant
    again = from_dict(json.loads(json.dumps(d)))
    assert again == c
    assert again.hidden == (64, 32)


@pytest.mark.parametrize("overrides, field", [
    ({"tau": 0.0}, "tau"),
    ({"tau": -0.01}, "tau"),
    ({"lr_actor": -1e-3}, "lr_actor"),
    ({"lr_critic": 0.0}, "lr_critic"),
    ({"lr_alpha": -1.0}, "lr_alpha"),
    ({"lr_beta": float("nan")}, "lr_beta"),
    ({"batch_size": 2000, "buffer_size": 1000}, "batch_size"),
    ({"batch_size": 2000, "update_after": 1000}, "update_after"),
    ({"gamma": 1.0}, "gamma"),
    ({"kappa": 0.0}, "kappa"),
    ({"alpha_init": -1.0}, "alpha_init"),
    ({"hidden": (64, 0)}, "hidden"),
    ({"dtype": "float16"}, "dtype"),
    ({"eta_rule": "fixed"}, "eta_rule"),
    ({"log_std_min": 3.0}, "log_std_min"),
    ({"total_steps": 0}, "total_steps"),
    ({"no_such_field": 1}, "no_such_field"),
])
def test_impossible_values_are_refused_naming_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        make_config(**overrides)


def test_log_duals_must_start_positive():
    with pytest.raises(ValueError, match="beta_init must be > 0 when learned as a logarithm"):
        make_config("published-code", beta_init=0.0)
    make_config("published-code", beta_init=0.0, learn_beta=False)


def test_unknown_variant_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="unknown variant 'ppo'"):
        make_config("ppo")
    with pytest.raises(ValueError, match="variant"):
        from_dict({**make_config().to_dict(), "variant": "ppo"})
