"""``teac-np eval`` of a PPO checkpoint: the deterministic policy clip(μ(normalised s)), with
the observation statistics of the checkpoint (frozen), on the project's protocol."""

from __future__ import annotations

import numpy as np

from teac_np.ppo import state_ranges
from teac_np.ppo.agent import PolicyError, PPOAgent
from teac_np.training import checkpoint
from teac_np.training.envs import trusted_env_id
from teac_np.training.evaluate import check_eval_args, evaluate_loaded
from teac_np.training.ppo_config import check_ppo_memory, ppo_from_dict

NOT_THE_AGENT = ("rollout.", "loop.", "rng.", "env.", "ppo.ret_rms.")
MAX_DIM = 100_000


def load_agent(path, env=None):
    """The PPO agent of a checkpoint, with its config; every member checked first."""
    meta = checkpoint.read_meta(path)
    checkpoint.check_algo(meta, "ppo", path)
    try:
        config = ppo_from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise checkpoint.CheckpointError(f"{path} has an invalid PPO config: {exc}") from exc
    trusted_env_id(config.env, env, str(path))
    checkpoint.check_recorded_env(meta, config, path)
    dims = meta.get("obs_dim"), meta.get("act_dim")
    if not all(type(d) is int and 0 < d <= MAX_DIM for d in dims):
        raise checkpoint.CheckpointError(f"{path} has invalid metadata: obs_dim, act_dim = "
                                         f"{dims!r}")
    check_ppo_memory(config, *dims)
    agent = PPOAgent(*dims, config, np.random.default_rng(0))
    expected = agent.state()
    arrays, _ = checkpoint.load(path, expected, skip=NOT_THE_AGENT)
    checkpoint.check_against(arrays, expected, str(path))
    state_ranges.check_agent(arrays, agent, str(path))
    agent.load_state(arrays, str(path))
    return agent, config


def evaluate_checkpoint(path, episodes=10, seed=12345, video=None, env_id=None):
    """Returns ``(mean, std, returns, note)`` as ``training.evaluate.evaluate_checkpoint``."""
    check_eval_args(episodes, video, seed)
    agent, config = load_agent(path, env_id)
    try:
        return evaluate_loaded(path, agent, config, episodes, seed, video)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None
