"""PPO's documented configuration: one dataclass, a one-line docstring per field.

The defaults are the MuJoCo set of Huang et al., "The 37 implementation details of PPO"
(ICLR blog track, 2022), which CleanRL's ``ppo_continuous_action`` runs. Where
Stable-Baselines3's PPO computes something differently, a field chooses between the two;
the ``ppo-sb3`` variant sets every such field to SB3's choice
(``derivations/ppo_vs_sb3.md``). The command line builds ``teac-np train --algo ppo``'s
flags from these fields and their docstrings.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from teac_np.training.config import check_seed, check_types, field_docs

PPO_VARIANTS = ("ppo", "ppo-sb3")
# SB3's PPO (with VecNormalize) where it differs from the 37 details' MuJoCo set.
PPO_PRESETS = {
    "ppo": {},
    "ppo-sb3": {"value_clip": "none", "value_half": False, "lr_schedule": "linear-after-rollout"},
}
VALUE_CLIPS = ("max", "prediction", "none")
LR_SCHEDULES = ("linear", "linear-after-rollout", "constant")


@dataclass
class PPOConfig:
    """All hyperparameters of one PPO run. Build it with :func:`make_ppo_config`."""

    algo: str = "ppo"
    """The algorithm: always ppo for this config (teac's runs have no such field)."""
    variant: str = "ppo"
    """ppo (the 37 details' MuJoCo set, as CleanRL runs it) or ppo-sb3 (Stable-Baselines3's value loss and learning-rate timing)."""
    # --- rollouts and advantages ---------------------------------------------------------
    n_steps: int = 2048
    """Environment steps per rollout (one policy collects them, then the update)."""
    gamma: float = 0.99
    """Discount γ of the returns and of GAE."""
    gae_lambda: float = 0.95
    """GAE's λ: 0 is the one-step TD error, 1 the Monte Carlo return minus V."""
    norm_adv: bool = True
    """Normalise the advantages per minibatch to mean 0, std 1 (std with Bessel's correction, + 1e-8)."""
    # --- losses ---------------------------------------------------------------------------
    clip_eps: float = 0.2
    """ε of the clipped surrogate: the ratio's gradient is cut outside [1 − ε, 1 + ε]."""
    value_clip: str = "max"
    """max: max of the clipped and unclipped squared errors (CleanRL); prediction: the squared error of the clipped prediction (SB3's clip_range_vf); none: plain squared error (SB3's default)."""
    value_clip_eps: float = 0.2
    """How far the value prediction may move from the rollout's value before it is clipped."""
    value_half: bool = True
    """Put ½ in front of the squared error (CleanRL; SB3 has none)."""
    vf_coef: float = 0.5
    """Weight of the value loss in the total loss."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus (0 in the MuJoCo set)."""
    # --- optimisation ---------------------------------------------------------------------
    n_epochs: int = 10
    """Passes over each rollout."""
    n_minibatches: int = 32
    """Minibatches per pass (2,048 / 32 = 64 samples each)."""
    lr: float = 3e-4
    """Adam's initial learning rate."""
    lr_schedule: str = "linear"
    """linear: lr·(1 − k/K) at rollout k of K (CleanRL); linear-after-rollout: lr·(1 − (k+1)/K) (SB3 counts the rollout's steps first); constant."""
    adam_eps: float = 1e-5
    """Adam's ε (PyTorch's default is 1e-8; the MuJoCo set uses 1e-5)."""
    max_grad_norm: float = 0.5
    """Clip the gradient of all parameters together to this global norm."""
    # --- the policy and the networks ------------------------------------------------------
    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the policy and the value network (tanh, orthogonal initialisation)."""
    log_std_init: float = 0.0
    """Initial value of the state-independent log-std."""
    dtype: str = "float64"
    """Floating type of the networks: float64 (the SB3 check) or float32."""
    # --- normalisation --------------------------------------------------------------------
    norm_obs: bool = True
    """Normalise observations by a running mean and variance."""
    obs_clip: float = 10.0
    """Clip the normalised observations to ±this."""
    norm_reward: bool = True
    """Divide rewards by the running std of the discounted return."""
    reward_clip: float = 10.0
    """Clip the scaled rewards to ±this."""
    # --- the training loop ----------------------------------------------------------------
    env: str = "Hopper-v5"
    """Gymnasium environment id (a Box action space), also module:EnvName-v0."""
    total_steps: int = 1_000_000
    """Environment steps to train for."""
    seed: int = 0
    """One seed for everything: environments, networks, action noise, minibatch order."""
    eval_every: int = 10_000
    """Evaluate the deterministic policy every this many steps (and save a checkpoint)."""
    eval_episodes: int = 10
    """Episodes per evaluation."""
    max_episode_steps: int | None = None
    """Episode cut (a truncation: bootstraps from V(s')); None: the env's own limit."""
    blas_threads: int = 1
    """BLAS threads for the matmuls."""

    @property
    def batch_size(self):
        """Samples per minibatch."""
        return self.n_steps // self.n_minibatches

    def to_dict(self):
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d


LIMITS = {"n_steps": 1_000_000, "n_epochs": 10_000, "n_minibatches": 1_000_000,
          "total_steps": 10**12, "eval_every": 10**12, "eval_episodes": 100_000,
          "blas_threads": 256, "max_episode_steps": 10**12}
MAX_WIDTH, MAX_LAYERS = 8192, 16
# |log-std| of the policy, at initialisation and in every saved state (σ = e^±20; TEAC's
# log-std layer clamps at −20 too): the loop stops a run whose update leaves it.
LOG_STD_BOUND = 20.0


def ppo_field_docs():
    return field_docs(PPOConfig)


def make_ppo_config(variant="ppo", **overrides):
    """A validated PPO config: the variant's preset, then the explicit overrides."""
    if variant not in PPO_VARIANTS:
        raise ValueError(f"unknown PPO variant {variant!r}; choose from {', '.join(PPO_VARIANTS)}")
    values = {**PPO_PRESETS[variant], **overrides, "variant": variant}
    unknown = set(values) - {f.name for f in dataclasses.fields(PPOConfig)}
    if unknown:
        raise ValueError(f"unknown PPO config fields: {', '.join(sorted(unknown))}")
    if isinstance(values.get("hidden"), list | tuple):
        values["hidden"] = tuple(values["hidden"])
    return validate(PPOConfig(**values))


def ppo_from_dict(d):
    """Rebuild a config saved by ``to_dict`` (checkpoints, config.json)."""
    d = dict(d)
    return make_ppo_config(d.pop("variant", "ppo"), **d)


def _check_numbers(config):
    for name in ("n_steps", "n_epochs", "n_minibatches", "lr", "adam_eps", "max_grad_norm",
                 "obs_clip", "reward_clip", "total_steps", "eval_every", "eval_episodes",
                 "blas_threads", "clip_eps", "value_clip_eps"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    for name in ("vf_coef", "ent_coef"):
        if not (math.isfinite(getattr(config, name)) and getattr(config, name) >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {getattr(config, name)!r}")
    for name in ("gamma", "gae_lambda"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {getattr(config, name)}")
    if not math.isfinite(config.log_std_init) or abs(config.log_std_init) > LOG_STD_BOUND:
        raise ValueError(f"log_std_init must be in [-{LOG_STD_BOUND:g}, {LOG_STD_BOUND:g}], "
                         f"got {config.log_std_init}")
    if config.max_episode_steps is not None and config.max_episode_steps <= 0:
        raise ValueError(f"max_episode_steps must be > 0, got {config.max_episode_steps}")
    for name, bound in LIMITS.items():
        if getattr(config, name) is not None and getattr(config, name) > bound:
            raise ValueError(f"{name} must be at most {bound:,}, got {getattr(config, name)!r}")


def validate(config):
    """Reject impossible hyperparameters with a message that names the field."""
    check_types(config)
    check_seed(config.seed)
    if config.algo != "ppo":
        raise ValueError(f"algo must be 'ppo' in a PPO config, got {config.algo!r}")
    _check_numbers(config)
    choices = {"value_clip": VALUE_CLIPS, "lr_schedule": LR_SCHEDULES,
               "dtype": ("float32", "float64")}
    for name, allowed in choices.items():
        if getattr(config, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {getattr(config, name)!r}")
    if config.n_steps % config.n_minibatches or config.batch_size < 2:
        raise ValueError(f"n_steps ({config.n_steps}) must be a multiple of n_minibatches "
                         f"({config.n_minibatches}) with at least 2 samples per minibatch")
    if (not config.hidden or len(config.hidden) > MAX_LAYERS
            or any(not 0 < h <= MAX_WIDTH for h in config.hidden)):
        raise ValueError(f"hidden must be 1 to {MAX_LAYERS} widths in 1..{MAX_WIDTH}, got "
                         f"{config.hidden}")
    return config


def algo_of(d):
    """The algorithm of a config dict (config.json, a spec's values): "ppo" or "teac"."""
    return "ppo" if isinstance(d, dict) and d.get("algo") == "ppo" else "teac"


def algo_mismatch(d, algo):
    """Why the saved config ``d`` (a config.json's or a checkpoint's) is not one of ``algo``
    ("teac" or "ppo"), as the words after "the config", or None when it is: its ``algo``
    names another algorithm (TEAC's configs have none), or it has none while its variant
    is one only PPO has (a PPO config whose ``algo`` was removed)."""
    if not isinstance(d, dict):
        return None
    found = d.get("algo", "teac")
    if found == algo:
        if algo == "teac" and d.get("variant") in PPO_VARIANTS:
            return (f"has variant {d['variant']!r}, a PPO one, but no algo, which every PPO "
                    "config records as algo = 'ppo' (removed?)")
        return None
    if "algo" not in d:
        return f"has no algo, so is TEAC's, not {algo_name(algo)}'s"
    return f"is {algo_name(found)}'s (algo = {found!r}), not {algo_name(algo)}'s"


def algo_name(algo):
    """How messages name an algorithm: TEAC, PPO, or the peer's id as written."""
    return {"teac": "TEAC", "ppo": "PPO"}.get(algo, repr(algo))


def config_class(algo):
    """The config dataclass of an algorithm: PPOConfig for "ppo", TEACConfig for "teac",
    PeerConfig for a peer's ("sb3-sac", "sb3-ppo": a run of the peer runner)."""
    from teac_np.training.config import TEACConfig
    from teac_np.training.peer_config import PEER_ALGOS, PeerConfig, is_peer

    if is_peer(algo):
        return PeerConfig
    if algo not in ("teac", "ppo"):
        raise ValueError(f"algo must be teac, ppo, {', '.join(PEER_ALGOS)}, got {algo!r}")
    return PPOConfig if algo == "ppo" else TEACConfig


def any_from_dict(d):
    """A saved config of any algorithm (``algo`` picks which; none is TEAC)."""
    from teac_np.training.config import from_dict
    from teac_np.training.peer_config import is_peer, peer_from_dict

    if isinstance(d, dict) and is_peer(d.get("algo")):
        return peer_from_dict(d)
    return ppo_from_dict(d) if algo_of(d) == "ppo" else from_dict(d)


def check_ppo_memory(config, obs_dim, act_dim, available=None):
    """Refuse a PPO config whose networks and rollout would not fit in this machine's memory.

    An estimate made before anything is allocated: about eight copies of the parameters
    (themselves, Adam's m and v and its scratch, gradients, a cast copy) and the rollout's
    arrays (states, actions and six numbers per step).
    """
    item = 8 if config.dtype == "float64" else 4
    params = 0
    for out_dim in (act_dim, 1):
        widths = [obs_dim, *config.hidden, out_dim]
        params += sum(a * b + b for a, b in zip(widths[:-1], widths[1:], strict=True))
    need = 8 * params * item + config.n_steps * (obs_dim + act_dim + 6) * 8
    if available is None:
        available = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > available:
        raise ValueError(f"hidden={list(config.hidden)} and n_steps={config.n_steps:,} need "
                         f"about {need / 2**30:.1f} GiB, more than this machine's "
                         f"{available / 2**30:.1f} GiB")
