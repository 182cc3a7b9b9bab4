"""Evaluate a saved agent: deterministic episodes, optionally recorded to a video."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np

from teac_np.core.agent import TEACAgent
from teac_np.training import checkpoint, state_ranges
from teac_np.training.config import SEED_MAX, check_memory
from teac_np.training.envs import ActionScaler, EnvError, make_env, trusted_env_id
from teac_np.training.ppo_config import algo_name

# Checkpoint members an evaluation does not need: allowed in the file, never read.
NOT_THE_AGENT = ("buffer.", "loop.", "rng.", "env.")
VIDEO_FORMATS = {".gif": "imageio", ".mp4": "imageio_ffmpeg"}


class VideoError(ValueError):
    """A video that cannot be recorded: bad path, unknown format, missing writer or GL."""


class PolicyOutputError(ValueError):
    """The policy's outputs are not finite: its actor overflows (finite but huge weights)."""


def _dims(meta, path):
    dims = meta.get("obs_dim"), meta.get("act_dim")
    if not all(type(d) is int and 0 < d <= 100_000 for d in dims):
        raise checkpoint.CheckpointError(f"{path} has invalid metadata: obs_dim, act_dim = "
                                         f"{dims!r}")
    return dims


def load_agent(path, env=None):
    """The agent stored in a checkpoint, with its config; shapes are checked first.

    ``env`` is an environment id the user typed (``--env``); see ``trusted_env_id``.
    """
    meta = checkpoint.read_meta(path)
    config = checkpoint.config_from_meta(meta, path)
    trusted_env_id(config.env, env, str(path))
    checkpoint.check_recorded_env(meta, config, path)
    obs_dim, act_dim = _dims(meta, path)
    check_memory(config, obs_dim, act_dim, buffer=False)
    agent = TEACAgent(obs_dim, act_dim, config, np.random.default_rng(0))
    arrays, _ = checkpoint.load(path, agent.state(), skip=NOT_THE_AGENT)
    checkpoint.check_against(arrays, agent.state(), str(path))
    state_ranges.check_agent(arrays, config, str(path))
    agent.load_state(checkpoint.agent_state(arrays, meta["format"], agent))
    return agent, config


def check_video_path(video):
    """Refuse, before anything runs, a video path that cannot be written."""
    path = Path(video)
    writer = VIDEO_FORMATS.get(path.suffix.lower())
    if writer is None:
        raise VideoError(f"--video {path}: unknown format {path.suffix!r}; use .gif or .mp4")
    if path.is_dir():
        raise VideoError(f"--video {path} is a directory")
    parent = path.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise VideoError(f"--video {path}: directory {parent} does not exist or is not "
                         "writable")
    if importlib.util.find_spec(writer) is None:
        raise VideoError(f"--video {path}: {writer} is not installed (a .gif needs imageio; "
                         ".mp4 needs pip install -e '.[video]')")


def deterministic_returns(agent, env, episodes, seed=None, frames=None):
    """Returns of ``episodes`` episodes of the deterministic policy tanh(μ) on ``env``.

    ``seed`` seeds the first reset (None: the environment goes on from its own state);
    ``frames``, a list, receives the first episode's rendered frames.
    """
    scale, returns = ActionScaler(env.action_space), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        done, total, step = False, 0.0, 0
        while not done:
            if frames is not None and episode == 0:
                frames.append(env.render())
            action = _finite_action(agent, obs, f"step {step + 1} of episode {episode + 1}")
            obs, r, terminated, truncated, _ = env.step(scale(action))
            total += float(r)
            done, step = terminated or truncated, step + 1
        returns.append(total)
    return returns


def _finite_action(agent, obs, where):
    """The deterministic action at ``obs``, or a :class:`PolicyOutputError` (and no NumPy
    warning) when the actor's forward pass overflows or its action is not finite: a mean μ
    of ±inf would still give a finite tanh(μ), so the overflow itself is caught."""
    try:
        with np.errstate(over="raise", invalid="raise"):
            action = agent.act(obs, deterministic=True)
    except FloatingPointError as exc:
        raise PolicyOutputError(f"the policy's outputs are not finite ({exc} in the actor's "
                                f"forward pass at {where})") from None
    if not np.isfinite(action).all():
        raise PolicyOutputError(f"the policy's outputs are not finite (action {action} at "
                                f"{where})")
    return action


def _render_env(env_id, max_steps, algo="TEAC"):
    """An rgb_array environment; a VideoError when MuJoCo cannot render offscreen."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        env = make_env(env_id, max_steps, render_mode="rgb_array", algo=algo)
        env.reset(seed=0)
        frame = env.render()
        if frame is None:
            raise RuntimeError("render() returned nothing")
        return env
    except EnvError:
        raise
    except Exception as exc:  # any GL/driver failure: say so, do not crash the evaluation
        raise VideoError(f"cannot record video: MuJoCo could not render offscreen "
                         f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {type(exc).__name__}: "
                         f"{exc}. Install an offscreen GL (e.g. libegl1 or libosmesa6) and set "
                         "MUJOCO_GL to egl or osmesa.") from exc


def check_eval_args(episodes, video, seed=None):
    """Refuse, before any file is read, an episode count, a seed or a video path that cannot
    work."""
    if type(episodes) is not int or episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes!r}")
    if seed is not None and not (type(seed) is int and 0 <= seed <= SEED_MAX):
        raise ValueError(f"--seed must be in 0..{SEED_MAX:,}, got {seed!r}")
    if video:
        check_video_path(video)


def evaluate_loaded(path, agent, config, episodes, seed, video):
    """The episodes of an agent loaded from ``path`` (any algorithm's: it needs ``act``,
    ``obs_dim`` and ``act_dim``) on a new environment of its config, recording ``video``:
    ``(mean, std, returns, note)``. A policy that cannot act raises its own error."""
    algo = algo_name(getattr(config, "algo", "teac"))
    env = (_render_env if video else make_env)(config.env, config.max_episode_steps, algo=algo)
    env_dims = (env.observation_space.shape[0], env.action_space.shape[0])
    if env_dims != (agent.obs_dim, agent.act_dim):
        env.close()
        raise checkpoint.CheckpointError(
            f"{path} holds an agent for observation/action dimensions "
            f"{(agent.obs_dim, agent.act_dim)}, but {config.env} has {env_dims}")
    frames = [] if video else None
    try:
        returns = deterministic_returns(agent, env, episodes, seed, frames)
    finally:
        env.close()
    note = _write_video(video, frames) if video else None
    return float(np.mean(returns)), float(np.std(returns)), returns, note


def evaluate_checkpoint(path, episodes=10, seed=12345, video=None, env_id=None):
    """Returns ``(mean, std, returns, note)``; ``note`` says what happened to the video."""
    check_eval_args(episodes, video, seed)
    agent, config = load_agent(path, env_id)
    try:
        return evaluate_loaded(path, agent, config, episodes, seed, video)
    except PolicyOutputError as exc:
        largest = float(np.abs(agent.actor.flat).max())
        raise checkpoint.CheckpointError(f"{path}: {exc}; its actor's weights are finite, "
                                         f"the largest |weight| {largest:.3g}") from None


def _write_video(path, frames):
    import imageio.v2 as imageio

    path = Path(path)
    try:
        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, frames[::2], duration=1 / 25)
        else:
            imageio.mimsave(path, frames, fps=50)
    except Exception as exc:
        raise VideoError(f"cannot write {path}: {type(exc).__name__}: {exc}") from exc
    return f"wrote {len(frames)} frames to {path}"
