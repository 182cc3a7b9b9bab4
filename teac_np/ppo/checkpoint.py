"""PPO's checkpoints and resume, on the project's pickle-free reader.

The file is written and read by ``teac_np.training.checkpoint`` (``save``, ``load``,
``check_against``): numeric arrays and JSON only, every member's name, dtype and shape
checked before its data is read, floats finite. On top of that every counter and value PPO
carries, and the metadata's ``last_info``, is range-checked, one line naming the key: the
rules are in ``ppo.state_ranges``. :func:`save` holds the loop's own state to the same
rules, so a run never writes a file its resume would refuse. The metadata says
``"algo": "ppo"``; ``config.json`` is the truth on resume, as for TEAC.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from teac_np import __version__
from teac_np.ppo import state_ranges
from teac_np.ppo.progress import PPO_COLUMNS
from teac_np.training import checkpoint, rundir
from teac_np.training.checkpoint import CheckpointError, Rows, Upto
from teac_np.training.envs import (
    env_state,
    reset_observation,
    restore_env_state,
    rng_state_json,
    set_rng_state_json,
)
from teac_np.training.loop import TrainingError
from teac_np.training.ppo_config import ppo_from_dict
from teac_np.training.provenance import write_run_config
from teac_np.training.state_ranges import check_reset_observation

FLOATS = ("ep_return", "elapsed", "last_eval")
NAN_BEFORE_FIRST_EVAL = {"loop.floats": [FLOATS.index("last_eval")]}
GENERATORS = ("batch_rng", "action_rng")


def write_config(trainer):
    """config.json (:func:`provenance.write_run_config`)."""
    write_run_config(trainer.out, trainer.config, resumed=trainer.t > 0)


def state(trainer):
    """Every array a resume needs: agent, normalisers, rollout, loop, generators, simulator."""
    arrays = {**trainer.agent.state(), **trainer.rollout.state(),
              **trainer.rewards.state("ppo.ret_rms")}
    arrays["loop.obs_n"] = np.asarray(trainer.obs_n, np.float64)
    arrays["loop.counters"] = np.array([trainer.t, trainer.ep_len, trainer.episodes,
                                        trainer.rollouts], np.int64)
    arrays["loop.floats"] = np.array([getattr(trainer, name) for name in FLOATS])
    arrays["loop.recent"] = np.array(trainer.recent, np.float64)
    for name in GENERATORS:
        arrays[f"rng.{name}"] = np.array(rng_state_json(getattr(trainer, name)))
    arrays["rng.eval_env"] = np.array(rng_state_json(trainer.eval_env.unwrapped.np_random))
    sim = env_state(trainer.env)
    if sim is not None:
        arrays.update(sim)
    return arrays


def save(trainer):
    """Write ``checkpoint.npz`` atomically, once the state passes the reader's checks (a
    :class:`~teac_np.training.loop.TrainingError` naming the key, and nothing written, if
    not)."""
    a = trainer.agent
    meta = {"algo": "ppo", "config": trainer.config.to_dict(), "teac_np_version": __version__,
            "env": trainer.config.env, "obs_dim": a.obs_dim, "act_dim": a.act_dim,
            "last_info": trainer.last_info, "exact_episode": trainer.env is not None
            and env_state(trainer.env) is not None}
    arrays, path = state(trainer), trainer.out / "checkpoint.npz"
    where = f"{path} (not written at step {trainer.t})"
    try:
        check(trainer, arrays, where)
        state_ranges.check_last_info(trainer.last_info, arrays, a, where)
    except CheckpointError as exc:
        raise TrainingError(f"{exc}; {trainer.kept()}") from None
    checkpoint.save(path, arrays, meta)
    trainer.saved_step = trainer.t


def expected_state(trainer):
    """What a checkpoint of this run must hold: name -> reference array or ``Rows`` (the
    recent returns, up to 10), each member of exactly the dtype the run writes."""
    expected = state(trainer)
    expected["loop.recent"] = Rows((Upto(trainer.recent.maxlen),), np.float64)
    return expected


def check(trainer, arrays, path):
    """Hold a checkpoint's arrays to ``trainer``'s: shapes, dtypes, finite floats (NaN only
    in last_eval before the first evaluation), then every range (``ppo.state_ranges``)."""
    checkpoint.check_against(arrays, expected_state(trainer), path, nan_at=NAN_BEFORE_FIRST_EVAL)
    state_ranges.check_run(arrays, trainer, path)


def load(trainer, arrays, path="checkpoint"):
    """Restore a trainer from a checkpoint's arrays, every one checked first."""
    check(trainer, arrays, path)
    trainer.rollout.load_state(arrays, path)
    trainer.agent.load_state(arrays, path)
    trainer.rewards.load_state(arrays, "ppo.ret_rms", path)
    trainer.obs_n = arrays["loop.obs_n"].copy()
    trainer.t, trainer.ep_len, trainer.episodes, trainer.rollouts = (
        int(v) for v in arrays["loop.counters"])
    for name, value in zip(FLOATS, arrays["loop.floats"], strict=True):
        setattr(trainer, name, float(value))
    trainer.recent = deque(arrays["loop.recent"].tolist(), maxlen=10)
    gens = {f"rng.{name}": getattr(trainer, name) for name in GENERATORS}
    gens["rng.eval_env"] = trainer.eval_env.unwrapped.np_random
    for key, gen in gens.items():
        _restore(set_rng_state_json, path, key, gen, arrays[key])
    if "env.sim_state" not in arrays:
        raise CheckpointError(f"{path}: exact resume of PPO needs a MuJoCo environment")
    _restore(restore_env_state, path, "env.sim_state, env.rng", trainer.env, arrays)
    if trainer.ep_len == 0:
        reset = reset_observation(trainer.env)
        check_reset_observation(trainer.obs_n, None if reset is None else
                                trainer.agent.obs_norm(reset), "loop.obs_n", path)
    trainer.saved_step = trainer.t
    rundir.truncate_progress(trainer.out / "progress.csv", trainer.t, PPO_COLUMNS)


def last_info(meta, arrays, trainer, path):
    """The metadata's diagnostics of the last update, each in its range."""
    info = rundir.last_info(meta, path)
    state_ranges.check_last_info(info, arrays, trainer.agent, path)
    return info


def _restore(setter, path, key, *args):
    try:
        setter(*args)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {key}: {exc}") from exc


def run_config(run_dir, total_steps=None):
    """The PPO run's validated config from its ``config.json``."""
    path, values = rundir.recorded_config(run_dir, total_steps)
    try:
        return ppo_from_dict(values)
    except (TypeError, ValueError) as exc:
        raise rundir.RunDirError(f"{path} holds an invalid PPO config: {exc}") from exc


