"""Evaluate a saved agent: deterministic episodes, optionally recorded to a video."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from teac_np.core.agent import TEACAgent
from teac_np.training import checkpoint
from teac_np.training.envs import ActionScaler, make_env


def load_agent(path):
    """The agent stored in a checkpoint, with its config; shapes are checked first."""
    arrays, meta = checkpoint.load(path)
    config = checkpoint.config_from_meta(meta, path)
    try:
        obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    except (KeyError, TypeError, ValueError) as exc:
        raise checkpoint.CheckpointError(f"{path} has invalid metadata: {exc}") from exc
    agent = TEACAgent(obs_dim, act_dim, config, np.random.default_rng(0))
    checkpoint.check_against(arrays, agent.state(), str(path))
    agent.load_state(checkpoint.agent_state(arrays, meta["format"], agent))
    return agent, config


def deterministic_returns(agent, env, episodes, seed=None, frames=None):
    """Returns of ``episodes`` episodes of the deterministic policy tanh(μ) on ``env``.

    ``seed`` seeds the first reset (None: the environment goes on from its own state);
    ``frames``, a list, receives the first episode's rendered frames.
    """
    scale, returns = ActionScaler(env.action_space), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        done, total = False, 0.0
        while not done:
            if frames is not None and episode == 0:
                frames.append(env.render())
            obs, r, terminated, truncated, _ = env.step(scale(agent.act(obs, deterministic=True)))
            total += float(r)
            done = terminated or truncated
        returns.append(total)
    return returns


def _render_env(env_id, max_steps):
    """An rgb_array environment, or ``(None, reason)`` when MuJoCo cannot render offscreen."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        env = make_env(env_id, max_steps, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        if frame is None:
            raise RuntimeError("render() returned nothing")
        return env, None
    except Exception as exc:  # any GL/driver failure: say so, do not crash the evaluation
        return None, (f"cannot record video: MuJoCo could not render offscreen "
                      f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {type(exc).__name__}: {exc}. "
                      "Install an offscreen GL (e.g. libegl1 or libosmesa6) and set MUJOCO_GL "
                      "to egl or osmesa.")


def evaluate_checkpoint(path, episodes=10, seed=12345, video=None):
    """Returns ``(mean, std, returns, note)``; ``note`` says what happened to the video."""
    agent, config = load_agent(path)
    note = None
    env = None
    if video:
        env, note = _render_env(config.env, config.max_episode_steps)
    record = env is not None
    if env is None:
        env = make_env(config.env, config.max_episode_steps)
    frames = [] if record else None
    returns = deterministic_returns(agent, env, episodes, seed, frames)
    env.close()
    if record:
        note = _write_video(video, frames)
    return float(np.mean(returns)), float(np.std(returns)), returns, note


def _write_video(path, frames):
    try:
        import imageio.v2 as imageio
    except ImportError:
        return "cannot record video: imageio is not installed (pip install imageio)"
    path = Path(path)
    try:
        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, frames[::2], duration=1 / 25)
        else:
            imageio.mimsave(path, frames, fps=50)
    except Exception as exc:
        return (f"cannot write {path}: {type(exc).__name__}: {exc} (a .gif path needs no "
                "ffmpeg; .mp4 needs pip install -e '.[video]')")
    return f"wrote {len(frames)} frames to {path}"
