"""One documented configuration for the agent and the training loop (Hopper defaults).

Every field carries a one-line docstring (the string under it); the command line reads
those strings as its help text, so the documentation lives in one place. Values come from
Table 1 of the paper and, where marked, from the authors' published code
(``derivations/hyperparameters.md``).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import os
import typing
from dataclasses import dataclass

VARIANTS = ("teac", "paper", "sac", "trust-region", "published-code")
ETA_RULES = ("constant", "more", "gac")

# The base the teac and sac presets train on, which the SAC baseline's screen chose on
# Hopper-v5 and which makes SB3's SAC exactly (sac-sb3 in results/README.md;
# derivations/sac_baseline.md):
# Stable-Baselines3's schedule at learning_starts 10,000 (10,000 uniform random actions, then
# one update per step from step 10,001: Table 1's one gradient step per environment step,
# where the published code runs 50 every 50 from step 1,000) and SB3's two numerical choices
# (the critic loss halved, 1e-6 inside the tanh correction). The dataclass's defaults stay
# the published code's schedule and the paper's exact numerics, which paper, trust-region and
# published-code keep.
SB3_BASE = {"start_steps": 10_000, "update_after": 10_001, "update_every": 1,
            "critic_loss_half": True, "tanh_eps": 1e-6}

# Settings each variant implies. A variant is a preset: fields named here are set by it.
VARIANT_PRESETS = {
    # teac-floor-sb3: the paper's equations, with Adam on the projected α (Eq. 47 and 49's
    # gradient, a step that does not scale with one batch's KL), the policy's log-std floored
    # at -5, which stops the per-state collapse that still reached the critic's target under
    # Adam (derivations/divergence.md), and β learned as log β by Adam, SAC's temperature rule,
    # on SB3_BASE. teac-floor is this update on the published code's schedule with β projected
    # as α is (--beta-param direct --update-after 1000 --update-every 50
    # --no-critic-loss-half --tanh-eps 0); --log-std-min -20 on teac-floor gives teac-dual-adam
    "teac": {"dual_optimizer": "adam", "log_std_min": -5.0, "beta_param": "log", **SB3_BASE},
    "paper": {},  # the paper exactly as written: Eq. 41 with one sample, Eq. 49's plain step
    # sac-sb3: SAC with Haarnoja et al. (2018c)'s automatic temperature, the paper's SAC
    # baseline (α ≡ 0, log β learned by Adam against the target entropy −dim A), on SB3_BASE.
    # sac-haarnoja is it on the published code's schedule with the exact numerics; Eq. 48's
    # direct projected step on β there (sac-eq48) adds --dual-param direct --dual-optimizer sgd.
    "sac": {"alpha_init": 0.0, "learn_alpha": False, "dual_param": "log",
            "dual_optimizer": "adam", **SB3_BASE},
    "trust-region": {"beta_init": 0.0, "learn_beta": False},
    "published-code": {
        "old_logp_source": "independent-sample",
        "actor_old_term": False,
        "dual_param": "log",
        "dual_optimizer": "adam",
    },
}


@dataclass
class TEACConfig:
    """All hyperparameters of one run. Build it with :func:`make_config`."""

    # --- the algorithm -------------------------------------------------------------------
    variant: str = "teac"
    """Which algorithm: teac (the paper's equations, Adam on α, log β by Adam, log-std ≥ −5, SB3's schedule), paper (exactly as written), sac (α ≡ 0, log β by Adam, SB3's schedule), trust-region or published-code."""
    gamma: float = 0.99
    """Discount γ (Table 1)."""
    tau: float = 0.005
    """KL bound τ of the trust region, KL(π_θ‖π_θ̂) ≤ τ (Table 1)."""
    eta: float | None = None
    """Entropy bound η, H(π) ≥ η; None means −dim(A) (Table 1)."""
    eta_rule: str = "constant"
    """How η is set: constant, more (Eq. 38) or gac (Eq. 39)."""
    eta_gamma: float = 0.99
    """The factor γ of the MORE and GAC rules (Eq. 38, 39); the paper gives no value, 0.99 is a project choice."""
    alpha_init: float = 1.0
    """Initial KL dual variable α (published code: 1.0)."""
    beta_init: float = 1.0
    """Initial entropy dual variable β (published code: 1.0)."""
    learn_alpha: bool = True
    """Learn α by Eq. 47 and 49; false keeps it fixed at alpha_init."""
    learn_beta: bool = True
    """Learn β by Eq. 48 and 49; false keeps it fixed at beta_init."""
    dual_param: str = "direct"
    """direct: step α, β and project onto [0, ∞) (Eq. 49); log: step log α, log β (published code)."""
    beta_param: str | None = None
    """How β alone is parameterised, direct or log; None: as dual_param (the teac preset: log, SAC's log β beside the projected α)."""
    dual_optimizer: str = "sgd"
    """sgd: the plain gradient step of Eq. 49 (the paper's); adam: Adam on the duals (the teac, sac and published-code presets)."""
    lr_alpha: float = 1e-4
    """Learning rate ω_α of α (Table 1)."""
    lr_beta: float = 1e-3
    """Learning rate ω_β of β (Table 1)."""
    old_logp_source: str = "same-action"
    """same-action: log π_θ̂ at the action drawn from π_θ (paper); independent-sample: at a fresh sample of π_θ̂ (published code)."""
    target_kl: str = "sample"
    """How Eq. 41's KL term enters the critic target: sample (the paper's log-ratio at one a') or exact (the closed-form KL at s', the same in expectation)."""
    actor_old_term: bool = True
    """Keep the −α log π_θ̂(ã|s) term in the actor loss (Eq. 45); the published code drops it."""
    old_policy_refresh: int = 1
    """θ̂ ← θ every this many updates; 1 is Algorithm 1, more is an extension not in the paper."""
    squash: bool = True
    """tanh-squash the Gaussian policy; false gives an unsquashed Gaussian."""
    log_std_min: float = -20.0
    """Lower clamp of the policy's log-std (published code: −20; the teac variant: −5)."""
    log_std_max: float = 2.0
    """Upper clamp of the policy's log-std (published code)."""
    tanh_eps: float = 0.0
    """ε in the tanh correction Σ log(1 − tanh² u + ε) of log π; 0 is exact (the paper's), 1e-6 is Stable-Baselines3's (the teac and sac presets)."""
    critic_loss_half: bool = False
    """Halve Eq. 42's critic loss, as Stable-Baselines3 and the teac and sac presets do; the paper's loss has no ½ (it reaches Adam's step only through ε)."""
    # --- networks and optimisation -------------------------------------------------------
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and the critics (Table 1: two layers of 256)."""
    lr_actor: float = 1e-3
    """Adam learning rate of the actor (Table 1)."""
    lr_critic: float = 1e-3
    """Adam learning rate of the critics (Table 1)."""
    kappa: float = 0.005
    """Target smoothing κ of Eq. 43 (Table 1)."""
    batch_size: int = 100
    """Minibatch size N (Table 1)."""
    dtype: str = "float32"
    """Floating type of networks and buffer: float32 (speed) or float64 (gradient checks)."""
    # --- the training loop (the published code's schedule; the teac and sac presets: SB3's) ---
    env: str = "Hopper-v5"
    """Gymnasium environment id (a Box action space), also module:EnvName-v0."""
    total_steps: int = 100_000
    """Environment steps to train for."""
    seed: int = 0
    """One seed for everything: environments, action sampling, networks, minibatches, noise."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (Table 1: 1e6)."""
    start_steps: int = 10_000
    """Uniform random actions for this many first steps (published code)."""
    update_after: int = 1_000
    """No updates before this many steps (published code: 1,000; the teac and sac presets: 10,001); Stable-Baselines3's learning_starts L is start_steps L with update_after L + 1 and update_every 1."""
    update_every: int = 50
    """Run the updates in blocks every this many steps (published code: 50; the teac and sac presets: 1)."""
    updates_per_step: float = 1.0
    """Update-to-data ratio: gradient steps per environment step (Table 1: 1)."""
    eval_every: int = 4_000
    """Evaluate every this many steps (published code)."""
    eval_episodes: int = 10
    """Deterministic episodes per evaluation (published code)."""
    max_episode_steps: int | None = None
    """Episode cut (cut episodes bootstrap); None: the env's own limit (Hopper-v5: 1,000, as published)."""
    cut_is_terminal: bool = False
    """Store an episode cut by the time limit as a terminal (no bootstrap from s'), as replay buffers did while Gym's ``done`` joined the two endings; false bootstraps through a cut, as the published code, Stable-Baselines3 and Tianshou's later code do."""
    blas_threads: int = 1
    """BLAS threads for the small matmuls (bench measures 1 against 2)."""

    def resolved_eta(self, act_dim):
        """η for the constant rule: the given value, or −dim(A)."""
        return -float(act_dim) if self.eta is None else float(self.eta)

    def resolved_beta_param(self):
        """β's parameterisation: beta_param, or dual_param when that is None."""
        return self.dual_param if self.beta_param is None else self.beta_param

    def to_dict(self):
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d


def field_docs(cls=TEACConfig):
    """The docstring under each field of a dataclass, read from its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = nxt.value.value.strip()
    return docs


def make_config(variant="teac", **overrides):
    """A validated config: the variant's preset, then the explicit overrides."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    values = {**VARIANT_PRESETS[variant], **overrides, "variant": variant}
    names = {f.name for f in dataclasses.fields(TEACConfig)}
    unknown = set(values) - names
    if unknown:
        raise ValueError(f"unknown config fields: {', '.join(sorted(unknown))}")
    if isinstance(values.get("hidden"), list | tuple):
        values["hidden"] = tuple(values["hidden"])
    config = TEACConfig(**values)
    validate(config)
    return config


def from_dict(d):
    """Rebuild a config saved by ``to_dict`` (checkpoints, config.json).

    A saved config holds every field it had. A field it lacks was added after it was saved,
    and takes its dataclass default, the value that keeps the behaviour from before the field
    existed, never a preset's: a preset that moves must not change what an old run was.
    """
    d = dict(d)
    variant = d.pop("variant", "teac")
    absent = {f.name: f.default for f in dataclasses.fields(TEACConfig)
              if f.name not in d and f.name != "variant"}
    return make_config(variant, **absent, **d)


def _positive(config, *names):
    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


# Upper bounds on the values that size an allocation or a loop, far above any sensible run:
# a config read from a file is checked against them before anything is allocated.
LIMITS = {"buffer_size": 10_000_000, "batch_size": 100_000, "eval_episodes": 100_000,
          "blas_threads": 256, "old_policy_refresh": 10**9, "total_steps": 10**12,
          "update_every": 10**7, "eval_every": 10**12, "start_steps": 10**12,
          "update_after": 10**12, "max_episode_steps": 10**12,
          "updates_per_step": 1000}  # 50 times REDQ's update-to-data ratio of 20
MAX_WIDTH, MAX_LAYERS = 8192, 16


def check_types(config):
    """Every field of a config dataclass (TEAC's, PPO's, a peer's) holds a value of its
    annotated type, or a ValueError naming the field: ``hidden`` a tuple of integer widths
    (or None where its annotation allows), a bool only where a bool is asked for, an int
    where an int or a float is."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value, kinds = getattr(config, f.name), typing.get_args(hints[f.name]) or (hints[f.name],)
        if value is None:
            ok = type(None) in kinds
        elif f.name == "hidden":
            ok = isinstance(value, tuple) and all(type(h) is int for h in value)
        elif isinstance(value, bool):
            ok = bool in kinds
        else:
            ok = (type(value) is int and int in kinds) or (
                isinstance(value, int | float) and float in kinds) or (
                isinstance(value, str) and str in kinds)
        if not ok:
            raise ValueError(f"{f.name} must be of type {hints[f.name]}, got {value!r}")


def _check_bounds(config):
    for name, bound in LIMITS.items():
        if getattr(config, name) is not None and getattr(config, name) > bound:
            raise ValueError(f"{name} must be at most {bound:,}, got {getattr(config, name)!r}")
    if len(config.hidden) > MAX_LAYERS or any(h > MAX_WIDTH for h in config.hidden):
        raise ValueError(f"hidden must be at most {MAX_LAYERS} layers of at most {MAX_WIDTH} "
                         f"units, got {config.hidden}")
    if round(config.update_every * config.updates_per_step) < 1:
        raise ValueError(f"updates_per_step ({config.updates_per_step}) times update_every "
                         f"({config.update_every}) must round to at least one update per block")


def check_memory(config, obs_dim, act_dim, available=None, buffer=True):
    """Refuse a config whose buffer and networks would not fit in this machine's memory.

    An estimate made before anything is allocated: the buffer's five arrays, and about ten
    copies of each network's parameters (live, old or target, Adam's m and v, gradients).
    """
    item = 8 if config.dtype == "float64" else 4
    buffer_bytes = buffer * config.buffer_size * (2 * obs_dim + act_dim + 2) * item
    widths = list(config.hidden)
    actor = sum(a * b + b for a, b in zip([obs_dim, *widths], [*widths, 2 * act_dim],
                                          strict=True))
    critic = 2 * sum(a * b + b for a, b in zip([obs_dim + act_dim, *widths], [*widths, 1],
                                               strict=True))
    need = buffer_bytes + 10 * (actor + critic) * item
    if available is None:
        available = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > available:
        what = f"buffer_size={config.buffer_size:,} and " if buffer else ""
        raise ValueError(f"{what}hidden={list(config.hidden)} need about {need / 2**30:.1f} "
                         f"GiB, more than this machine's {available / 2**30:.1f} GiB")


SEED_MAX = 2**32 - 1  # the seeds every algorithm here takes (SB3's too): 0 .. 2^32 - 1


def check_seed(seed):
    """A seed in 0 .. 2^32 − 1, or a ValueError that names the field."""
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"seed must be in 0..{SEED_MAX:,}, got {seed}")


def validate(config):
    """Reject impossible hyperparameters with a message that names the field."""
    check_types(config)
    check_seed(config.seed)
    _positive(config, "tau", "lr_actor", "lr_critic", "lr_alpha", "lr_beta", "batch_size",
              "buffer_size", "total_steps", "update_every", "eval_every", "eval_episodes",
              "updates_per_step", "old_policy_refresh", "blas_threads")
    if config.max_episode_steps is not None:
        _positive(config, "max_episode_steps")
    if not 0.0 <= config.gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {config.gamma}")
    if not 0.0 < config.kappa <= 1.0:
        raise ValueError(f"kappa must be in (0, 1], got {config.kappa}")
    if not 0.0 < config.eta_gamma <= 1.0:
        raise ValueError(f"eta_gamma must be in (0, 1], got {config.eta_gamma}")
    for name in ("alpha_init", "beta_init"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be finite and >= 0 (a Lagrange multiplier), got {value}")
    params = {"alpha_init": (config.dual_param, config.learn_alpha),
              "beta_init": (config.resolved_beta_param(), config.learn_beta)}
    for name, (param, learn) in params.items():
        if param == "log" and learn and getattr(config, name) <= 0:
            raise ValueError(f"{name} must be > 0 when learned as a logarithm")
    choices = {"eta_rule": ETA_RULES, "dual_param": ("direct", "log"),
               "beta_param": (None, "direct", "log"),
               "dual_optimizer": ("sgd", "adam"), "dtype": ("float32", "float64"),
               "old_logp_source": ("same-action", "independent-sample"),
               "target_kl": ("sample", "exact")}
    for name, allowed in choices.items():
        if getattr(config, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {getattr(config, name)!r}")
    if config.target_kl == "exact" and config.old_logp_source != "same-action":
        raise ValueError("target_kl 'exact' replaces the log-ratio at the same action; it needs "
                         "old_logp_source 'same-action'")
    if not (math.isfinite(config.tanh_eps) and 0.0 <= config.tanh_eps <= 0.01):
        raise ValueError(f"tanh_eps must be in [0, 0.01], got {config.tanh_eps}")
    if config.log_std_min >= config.log_std_max:
        raise ValueError("log_std_min must be below log_std_max")
    if not config.hidden or any(h <= 0 for h in config.hidden):
        raise ValueError(f"hidden must be positive widths, got {config.hidden}")
    if config.batch_size > config.buffer_size:
        raise ValueError(f"batch_size ({config.batch_size}) cannot exceed buffer_size "
                         f"({config.buffer_size})")
    if config.batch_size > config.update_after:
        raise ValueError(f"batch_size ({config.batch_size}) exceeds update_after "
                         f"({config.update_after}): the first update would sample from a buffer "
                         "smaller than the batch")
    if config.start_steps < 0 or config.update_after < 0:
        raise ValueError("start_steps and update_after must be >= 0")
    _check_bounds(config)
    return config


__all__ = ["TEACConfig", "make_config", "from_dict", "validate", "field_docs", "VARIANTS"]
