"""A peer's run as a sweep's run: the settings of one ``python -m teac_np.bench.peer_train``.

A spec whose ``[base]`` says ``algo = "sb3-sac"`` (or ``"sb3-ppo"``) makes each of its runs a
Stable-Baselines3 run through the peer runner, evaluated by teac-np's protocol, beside
teac-np's own runs and under the same sweep engine (local workers or Ray). The fields are
the peer runner's flags; the algorithm's own settings are the runner's fixed ones
(``SAC_SETTINGS``, ``PPO_SETTINGS`` in ``peer_train.py``). This module imports no peer, so
a spec is checked without the ``bench`` extra; the run itself then needs it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from teac_np.training.config import MAX_LAYERS, MAX_WIDTH, check_seed, check_types

PEER_ALGOS = {"sb3-sac": "sac", "sb3-ppo": "ppo"}  # the spec's algo -> peer_train's --algo
LIMITS = {"total_steps": 10**12, "eval_every": 10**12, "eval_episodes": 100_000,
          "threads": 256, "learning_starts": 10**12}


@dataclass
class PeerConfig:
    """One peer run. Build it with :func:`make_peer_config`."""

    algo: str = "sb3-sac"
    """The peer: sb3-sac (SB3's SAC at Table 1's lr and batch) or sb3-ppo (SB3's PPO)."""
    env: str = "Hopper-v5"
    """Gymnasium environment id (a Box action space)."""
    seed: int = 0
    """The peer's seed; the evaluation environment is seeded as teac-np's run of this seed."""
    total_steps: int = 100_000
    """Environment steps to train for."""
    eval_every: int = 4_000
    """Evaluate every this many environment steps."""
    eval_episodes: int = 10
    """Deterministic episodes per evaluation."""
    threads: int = 1
    """torch's intra-op threads."""
    learning_starts: int | None = None
    """SAC's learning_starts; None keeps the runner's (10,000)."""
    hidden: tuple[int, ...] | None = None
    """Hidden widths; None keeps the runner's (SAC 256×256, PPO 64×64)."""

    @property
    def variant(self):
        """The name its runs group under in the analysis commands (sb3-sac, sb3-ppo)."""
        return self.algo

    def to_dict(self):
        d = dataclasses.asdict(self)
        if self.hidden is not None:
            d["hidden"] = list(self.hidden)
        return d

    def flags(self):
        """peer_train's flags for this run: every field, and learning_starts and hidden
        only when set (None leaves the runner's own)."""
        flags = ["--algo", PEER_ALGOS[self.algo], "--env", self.env, "--seed", str(self.seed),
                 "--steps", str(self.total_steps), "--eval-every", str(self.eval_every),
                 "--eval-episodes", str(self.eval_episodes), "--threads", str(self.threads)]
        if self.learning_starts is not None:
            flags += ["--learning-starts", str(self.learning_starts)]
        if self.hidden is not None:
            flags += ["--net-arch", *(str(h) for h in self.hidden)]
        return flags


def is_peer(algo):
    """Whether an ``algo`` value (from a spec or a saved config, any type) names a peer."""
    return isinstance(algo, str) and algo in PEER_ALGOS


def make_peer_config(variant=None, **values):
    """A validated peer config; ``variant``, if given, must name the same peer as ``algo``."""
    unknown = set(values) - {f.name for f in dataclasses.fields(PeerConfig)}
    if unknown:
        raise ValueError(f"unknown peer config fields: {', '.join(sorted(unknown))}")
    if isinstance(values.get("hidden"), list | tuple):
        values["hidden"] = tuple(values["hidden"])
    config = validate(PeerConfig(**values))
    if variant is not None and variant != config.algo:
        raise ValueError(f"variant {variant!r} is not a peer's; a peer run's variant is its "
                         f"algo ({config.algo})")
    return config


def peer_from_dict(d):
    """Rebuild a config saved by ``to_dict`` (a sweep's record)."""
    return make_peer_config(**dict(d))


def validate(config):
    """Reject impossible settings with a message that names the field."""
    check_types(config)
    check_seed(config.seed)
    if config.algo not in PEER_ALGOS:
        raise ValueError(f"algo must be one of {', '.join(PEER_ALGOS)}, got {config.algo!r}")
    for name in ("total_steps", "eval_every", "eval_episodes", "threads"):
        if getattr(config, name) <= 0:
            raise ValueError(f"{name} must be > 0, got {getattr(config, name)}")
    if config.learning_starts is not None:
        if config.algo != "sb3-sac":
            raise ValueError(f"learning_starts is a setting of sb3-sac, not {config.algo}")
        if config.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {config.learning_starts}")
    for name, bound in LIMITS.items():
        value = getattr(config, name)
        if value is not None and value > bound:
            raise ValueError(f"{name} must be at most {bound:,}, got {value!r}")
    if config.hidden is not None and (not config.hidden or len(config.hidden) > MAX_LAYERS or any(
            not 0 < h <= MAX_WIDTH for h in config.hidden)):
        raise ValueError(f"hidden must be 1 to {MAX_LAYERS} widths in 1..{MAX_WIDTH}, got "
                         f"{config.hidden}")
    return config
