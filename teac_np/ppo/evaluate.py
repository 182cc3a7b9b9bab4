"""``teac-np eval`` of a PPO checkpoint: the deterministic policy clip(μ(normalised s)), with
the observation statistics of the checkpoint (frozen), on the project's protocol."""

from __future__ import annotations

import numpy as np

from teac_np.ppo.agent import PolicyError, PPOAgent
from teac_np.training import checkpoint
from teac_np.training.envs import make_env, trusted_env_id
from teac_np.training.evaluate import (
    _render_env,
    _write_video,
    check_video_path,
    deterministic_returns,
)
from teac_np.training.ppo_config import check_ppo_memory, ppo_from_dict

NOT_THE_AGENT = ("rollout.", "loop.", "rng.", "env.", "ppo.ret_rms.")
MAX_DIM = 100_000


def load_agent(path, env=None):
    """The PPO agent of a checkpoint, with its config; every member checked first."""
    meta = checkpoint.read_meta(path)
    try:
        config = ppo_from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise checkpoint.CheckpointError(f"{path} has an invalid PPO config: {exc}") from exc
    trusted_env_id(config.env, env, str(path))
    dims = meta.get("obs_dim"), meta.get("act_dim")
    if not all(type(d) is int and 0 < d <= MAX_DIM for d in dims):
        raise checkpoint.CheckpointError(f"{path} has invalid metadata: obs_dim, act_dim = "
                                         f"{dims!r}")
    check_ppo_memory(config, *dims)
    agent = PPOAgent(*dims, config, np.random.default_rng(0))
    expected = agent.state()
    arrays, _ = checkpoint.load(path, expected, skip=NOT_THE_AGENT)
    checkpoint.check_against(arrays, expected, str(path))
    agent.load_state(arrays, str(path))
    return agent, config


def evaluate_checkpoint(path, episodes=10, seed=12345, video=None, env_id=None):
    """Returns ``(mean, std, returns, note)`` as ``training.evaluate.evaluate_checkpoint``."""
    if type(episodes) is not int or episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes!r}")
    if video:
        check_video_path(video)
    agent, config = load_agent(path, env_id)
    env = (_render_env if video else make_env)(config.env, config.max_episode_steps)
    dims = (env.observation_space.shape[0], env.action_space.shape[0])
    if dims != (agent.obs_dim, agent.act_dim):
        env.close()
        raise checkpoint.CheckpointError(f"{path} holds an agent for observation/action "
                                         f"dimensions {(agent.obs_dim, agent.act_dim)}, but "
                                         f"{config.env} has {dims}")
    frames = [] if video else None
    try:
        returns = deterministic_returns(agent, env, episodes, seed, frames)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None
    finally:
        env.close()
    note = _write_video(video, frames) if video else None
    return float(np.mean(returns)), float(np.std(returns)), returns, note
