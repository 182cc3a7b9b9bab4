"""Environment construction, action scaling and exact save/restore of an episode in progress.

Part of the training loop: with the command line, the only code that imports gymnasium.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from teac_np.training.checkpoint_checks import UnreadableText, parse_json


class EnvError(ValueError):
    """An environment id that cannot be used (unknown, or not a Box action space)."""


def trusted_env_id(recorded, typed=None, source="the checkpoint"):
    """The environment id to make for a run whose id was read from a file (``source``).

    Nothing read from a file may cause an import: a recorded id must be a registered
    Gymnasium id, looked up in ``gymnasium.envs.registry`` (a dict; nothing is imported),
    and may not be of the form ``module:Env-v0``. Such an id is used only when the user
    types it (``typed``, from ``--env``), and then it must equal the recorded one.
    """
    if typed is not None:
        if typed != recorded:
            raise EnvError(f"--env {typed!r} does not match the environment {recorded!r} "
                           f"recorded in {source}")
        return typed
    if not isinstance(recorded, str):
        raise EnvError(f"{source} records an environment id that is not text: {recorded!r}")
    if ":" in recorded:
        raise EnvError(f"{source} records environment {recorded!r}, which would import the "
                       f"module {recorded.split(':')[0]!r}; an id naming a module is only "
                       f"used when typed: pass --env {recorded} if you trust it")
    if recorded not in gym.envs.registry:
        raise EnvError(f"{source} records environment {recorded!r}, which is not a "
                       "registered Gymnasium id")
    return recorded


def make_env(env_id, max_episode_steps=None, render_mode=None, algo="TEAC"):
    """``gymnasium.make`` with clear errors, naming ``algo`` (the algorithm the environment
    is for) when its spaces do not fit; ids of the form ``module:EnvName-v0`` work too."""
    kwargs = {} if render_mode is None else {"render_mode": render_mode}
    try:
        env = gym.make(env_id, max_episode_steps=max_episode_steps, **kwargs)
    except (gym.error.Error, ModuleNotFoundError, ImportError, AttributeError) as exc:
        raise EnvError(f"cannot make environment {env_id!r}: {exc}") from exc
    if not isinstance(env.action_space, gym.spaces.Box):
        space = env.action_space
        env.close()
        raise EnvError(f"environment {env_id!r} has a {type(space).__name__} action space; "
                       f"{algo} needs a continuous (Box) action space")
    obs_space = env.observation_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        env.close()
        raise EnvError(f"environment {env_id!r} must have a flat Box observation space for "
                       f"{algo}")
    low, high = env.action_space.low, env.action_space.high
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        env.close()
        raise EnvError(f"environment {env_id!r} has an unbounded action space; {algo}'s "
                       "actions are scaled from [-1, 1] onto its bounds, which must be finite")
    return env


class ActionScaler:
    """Maps the policy's actions in [-1, 1]^A affinely onto the environment's [low, high]."""

    def __init__(self, action_space):
        self.low = action_space.low.astype(np.float64)
        self.high = action_space.high.astype(np.float64)
        self.center = (self.high + self.low) / 2.0
        self.half = (self.high - self.low) / 2.0
        self.dtype = action_space.dtype

    def __call__(self, a):
        return np.clip(self.center + self.half * a, self.low, self.high).astype(self.dtype)


def _time_limit(env):
    while True:
        if isinstance(env, TimeLimit):
            return env
        if not hasattr(env, "env"):
            return None
        env = env.env


def _mujoco(env):
    base = env.unwrapped
    if hasattr(base, "model") and hasattr(base, "data"):
        try:
            import mujoco
        except ImportError:
            return None
        return mujoco, base
    return None


def rng_state_json(gen):
    """A numpy Generator's state as JSON text (its 128-bit integers do not fit an int64)."""
    return json.dumps(gen.bit_generator.state)


def set_rng_state_json(gen, text):
    """Inverse of :func:`rng_state_json`; any malformed state is a ValueError."""
    try:
        state = parse_json(str(text))
    except UnreadableText as exc:
        raise ValueError(f"generator state is not JSON: {exc}") from None
    found = state.get("bit_generator") if isinstance(state, dict) else state
    if found != type(gen.bit_generator).__name__:
        raise ValueError(f"generator state is for {found!r}")
    try:
        gen.bit_generator.state = state
    except (TypeError, KeyError, ValueError, OverflowError) as exc:
        raise ValueError(f"generator state is malformed: {type(exc).__name__}: {exc}") from exc


def env_state(env):
    """Everything needed to continue the episode in progress exactly, or ``None``.

    For MuJoCo environments: the full integration state (time, qpos, qvel, activations,
    warm start, controls), the time-limit counter and the environment's generator. Other
    environments return ``None``: their episode is restarted on resume.
    """
    found = _mujoco(env)
    if found is None:
        return None
    mujoco, base = found
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(base.model, spec), dtype=np.float64)
    mujoco.mj_getState(base.model, base.data, state, spec)
    limit = _time_limit(env)
    return {
        "env.sim_state": state,
        "env.elapsed_steps": np.array(-1 if limit is None else limit._elapsed_steps, np.int64),
        "env.rng": np.array(rng_state_json(base.np_random)),
    }


def reset_observation(env):
    """The observation a reset leaving the simulator in its current state returns, or None.

    A MuJoCo environment's reset sets the state, runs ``mj_forward`` and returns
    ``_get_obs()``; restoring a state (:func:`restore_env_state`) runs ``mj_forward`` too, so
    the two are bit-identical right after a reset. Mid-episode they may not be: a step's
    observation can read quantities (contact forces, body positions) that ``mj_step`` left
    from before its integration. None for other environments.
    """
    base = env.unwrapped
    if _mujoco(env) is None or not callable(getattr(base, "_get_obs", None)):
        return None
    return np.asarray(base._get_obs(), np.float64)


def restore_env_state(env, state):
    """Inverse of :func:`env_state` on an environment that has been reset once."""
    mujoco, base = _mujoco(env)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    sim = np.ascontiguousarray(state["env.sim_state"], dtype=np.float64)
    if sim.shape != (mujoco.mj_stateSize(base.model, spec),):
        raise ValueError("checkpoint simulator state does not fit this environment's model")
    mujoco.mj_setState(base.model, base.data, sim, spec)
    mujoco.mj_forward(base.model, base.data)
    limit = _time_limit(env)
    if limit is not None:
        limit._elapsed_steps = int(state["env.elapsed_steps"])
    set_rng_state_json(base.np_random, state["env.rng"])
