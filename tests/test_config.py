"""The configuration: documented fields, variant presets, validation, dict round trips."""

from __future__ import annotations

import dataclasses
import json

import pytest

from teac_np.training.config import (
    SB3_BASE,
    VARIANTS,
    TEACConfig,
    field_docs,
    from_dict,
    make_config,
)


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


def test_teac_is_the_papers_equations_with_adams_duals_a_log_std_floor_on_sb3s_base():
    """`teac` (teac-floor-sb3) differs from `paper` (teac-paper) in the dual step (Adam on the
    projected α, log β by Adam), the log-std floor (−5) and SB3's base (its schedule and two
    numerical choices) only; `paper` keeps Eq. 49's plain step, the published −20, the
    published code's schedule and the exact numerics."""
    teac, paper = make_config("teac").to_dict(), make_config("paper").to_dict()
    differ = {k for k in teac if teac[k] != paper[k]}
    assert differ == {"variant", "dual_optimizer", "log_std_min", "beta_param", *SB3_BASE} - {
        "start_steps"}  # 10,000 random actions in both
    assert (teac["dual_optimizer"], paper["dual_optimizer"]) == ("adam", "sgd")
    assert (teac["dual_param"], teac["beta_param"], paper["beta_param"]) == (
        "direct", "log", None)
    assert (teac["log_std_min"], paper["log_std_min"]) == (-5.0, -20.0)
    assert (teac["update_after"], teac["update_every"]) == (10_001, 1)
    assert (paper["update_after"], paper["update_every"]) == (1_000, 50)
    assert (teac["critic_loss_half"], teac["tanh_eps"]) == (True, 1e-6)
    assert (paper["critic_loss_half"], paper["tanh_eps"]) == (False, 0.0)
    assert paper["target_kl"] == "sample" and paper["tau"] == 0.005


def test_sac_is_haarnojas_temperature_on_the_same_base_as_teac():
    """`sac` (sac-sb3) is TEAC's default with the trust region removed (α ≡ 0) and β learned
    as log β by Adam: the two presets differ in nothing else but the log-std floor, so a
    comparison of the defaults is a comparison of the algorithms."""
    teac, sac = make_config("teac").to_dict(), make_config("sac").to_dict()
    differ = {k for k in teac if teac[k] != sac[k]}
    assert differ == {"variant", "alpha_init", "learn_alpha", "dual_param", "beta_param",
                      "log_std_min"}
    assert (sac["alpha_init"], sac["learn_alpha"], sac["dual_param"]) == (0.0, False, "log")
    assert make_config("sac").resolved_beta_param() == "log"
    assert make_config("teac").resolved_beta_param() == "log"


@pytest.mark.parametrize("variant", ["teac", "sac"])
def test_a_saved_config_without_a_later_field_keeps_the_behaviour_from_before_it(variant):
    """A config.json saved before a field existed reads that field at its dataclass default,
    the behaviour it had, never at the preset's value: runs of the published code's schedule
    saved before `critic_loss_half`, `tanh_eps` and `beta_param` existed stay those runs.

    Bug caught: from_dict filling the missing fields from the variant's preset (it did, by
    passing the saved fields to make_config as overrides of the preset).
    """
    saved = make_config(variant, update_after=1_000, update_every=50, critic_loss_half=False,
                        tanh_eps=0.0, beta_param=None).to_dict()
    for later in ("critic_loss_half", "tanh_eps", "beta_param"):
        del saved[later]
    read = from_dict(saved)
    assert (read.critic_loss_half, read.tanh_eps, read.beta_param) == (False, 0.0, None)
    assert (read.update_after, read.update_every) == (1_000, 50)
    assert read.variant == variant and read.log_std_min == make_config(variant).log_std_min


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
