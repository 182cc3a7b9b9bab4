"""The training loop: the configured schedule around Algorithm 1 (the published code's, or
Stable-Baselines3's in the teac and sac presets), with exact resume.

Run directory: ``config.json`` (resolved config and package version), ``progress.csv``
(one row per evaluation, columns in :data:`teac_np.training.progress.CSV_COLUMNS`) and
``checkpoint.npz``.
One seed fixes everything: it is split (``numpy.random.SeedSequence.spawn``) into the
generators for network initialisation (and the agent's policy noise), minibatches, random
actions, the training environment and the evaluation environment.
"""

from __future__ import annotations

import signal
import time
from collections import deque
from pathlib import Path

import numpy as np

from teac_np import __version__
from teac_np.core.agent import TEACAgent
from teac_np.training import checkpoint, rundir, state_ranges
from teac_np.training.checkpoint import Rows, Upto
from teac_np.training.config import check_memory
from teac_np.training.envs import (
    ActionScaler,
    env_state,
    make_env,
    reset_observation,
    restore_env_state,
    rng_state_json,
    trusted_env_id,
)
from teac_np.training.envs import set_rng_state_json as set_rng
from teac_np.training.evaluate import deterministic_returns
from teac_np.training.progress import (
    CSV_COLUMNS,
    DIAG_KEYS,
    INTERVAL_KEYS,
    LINE_EVERY,
    ProgressLines,
    append_row,
    count_update,
    install_sigint,
    interval_columns,
    progress_bar,
)
from teac_np.training.provenance import write_run_config
from teac_np.training.replay import ReplayBuffer

# The loop's floats in a checkpoint (``loop.floats``), in order. The last evaluation's return
# is NaN until the first evaluation, so a checkpoint taken before it holds a NaN there, and
# only there (``checkpoint.check_against`` refuses NaN everywhere else).
LOOP_FLOATS = ("ep_return", "elapsed", "last_eval")
NAN_BEFORE_FIRST_EVAL = {"loop.floats": [LOOP_FLOATS.index("last_eval")]}


class TrainingError(RuntimeError):
    """Training cannot go on (a NaN or inf); the message says which checkpoint, if any, is
    kept."""


class Trainer:
    """Owns the environments, the agent, the buffer and the generators of one run."""

    def __init__(self, config, out_dir):
        self.config, self.out = config, Path(out_dir)
        self.env = make_env(config.env, config.max_episode_steps)
        self.eval_env = make_env(config.env, config.max_episode_steps)
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
        check_memory(config, obs_dim, act_dim)
        self.scale = ActionScaler(self.env.action_space)
        seeds = np.random.SeedSequence(config.seed).spawn(5)
        init_rng, self.batch_rng, self.action_rng = (np.random.default_rng(s) for s in seeds[:3])
        env_seed, eval_seed = (int(s.generate_state(1)[0]) for s in seeds[3:])
        self.agent = TEACAgent(obs_dim, act_dim, config, init_rng)
        self.buffer = ReplayBuffer(obs_dim, act_dim, config.buffer_size, np.dtype(config.dtype))
        self.env.action_space.seed(env_seed)
        self.obs, _ = self.env.reset(seed=env_seed)
        self.eval_env.reset(seed=eval_seed)
        self.t, self.ep_return, self.ep_len, self.episodes = 0, 0.0, 0, 0
        self.recent = deque(maxlen=10)
        self.last_info, self.last_eval = {}, float("nan")
        self.elapsed, self._stop = 0.0, False
        self.saved_step, self._lock = None, None

    # --- the loop --------------------------------------------------------------------------

    def run(self, progress=True):
        """Train until ``config.total_steps``; saves on a clean stop and on Ctrl-C.

        The run directory is locked (:class:`rundir.RunLock`) until this returns.
        """
        from threadpoolctl import threadpool_limits

        lock, self._lock = self._lock or rundir.RunLock(self.out), None
        # An overflow stops the run in one line (the checks of each action and each update),
        # without NumPy's warnings before it; the values are unchanged.
        with lock, threadpool_limits(limits=self.config.blas_threads, user_api="blas"), \
                np.errstate(over="ignore", invalid="ignore"):
            return self._run(progress)

    def _run(self, progress):
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        self._write_config()
        bar = progress_bar(progress, cfg.total_steps, self.t)
        lines = ProgressLines(self.t) if progress == "lines" else None
        old_handler = install_sigint(self._on_sigint)
        start = time.perf_counter() - self.elapsed
        try:
            while self.t < cfg.total_steps and not self._stop:
                self._env_step()
                self.t += 1
                if self.t >= cfg.update_after and self.t % cfg.update_every == 0:
                    self._update_block()
                if self.t % cfg.eval_every == 0:
                    self.elapsed = time.perf_counter() - start
                    self._evaluate_and_log()
                    self.save()
                if bar is not None:
                    bar.update(1)
                    if self.t % 200 == 0:
                        bar.set_postfix(self._postfix(), refresh=False)
                elif lines is not None and self.t % LINE_EVERY == 0:
                    lines.report(self.t, cfg.total_steps)
            self.elapsed = time.perf_counter() - start
            self.save()
        finally:
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
            if bar is not None:
                bar.close()
        return self

    def _on_sigint(self, signum, frame):
        self._stop = True  # finish the current step, then save and return

    def _env_step(self):
        cfg = self.config
        if self.t < cfg.start_steps:
            a = self.action_rng.uniform(-1.0, 1.0, self.agent.act_dim)
        else:
            a = self.agent.act(self.obs)
            if not np.isfinite(a).all():  # never hand the simulator a NaN control
                raise TrainingError(f"the policy's action is not finite at step {self.t} "
                                    f"(its actor's outputs overflow: huge or broken weights); "
                                    f"{self._kept()}")
        obs2, r, terminated, truncated, _ = self.env.step(self.scale(a))
        self.buffer.add(self.obs, a, r, obs2, terminated or (truncated and cfg.cut_is_terminal))
        self.ep_return += float(r)
        self.ep_len += 1
        self.obs = obs2
        if terminated or truncated:
            self.recent.append(self.ep_return)
            self.episodes += 1
            self.obs, _ = self.env.reset()
            self.ep_return, self.ep_len = 0.0, 0

    def _update_block(self):
        cfg = self.config
        n_updates = int(round(cfg.update_every * cfg.updates_per_step))
        sums = dict.fromkeys(DIAG_KEYS, 0.0)
        interval = {k: self.last_info.get(k, 0.0) for k in INTERVAL_KEYS}
        for _ in range(n_updates):
            info = self.agent.update(self.buffer.sample(cfg.batch_size, self.batch_rng))
            for key in DIAG_KEYS:
                value = info[key]
                if not np.isfinite(value):
                    raise TrainingError(f"{key} became {value} at step {self.t} (update "
                                        f"{self.agent.n_updates}); {self._kept()}")
                sums[key] += value
            count_update(interval, info, cfg.tau)
        self._check_parameters()
        self.last_info = {k: v / n_updates for k, v in sums.items()} | interval
        self.last_info["alpha"], self.last_info["beta"] = self.agent.alpha, self.agent.beta

    def _check_parameters(self):
        for name in ("actor", "critic", "critic_target", "old_actor"):
            if not np.isfinite(getattr(self.agent, name).flat.sum()):
                raise TrainingError(f"{name} parameters hold NaN or inf at step {self.t} "
                                    f"(update {self.agent.n_updates}); {self._kept()}")

    def _kept(self):
        return rundir.kept(self.out, self.saved_step, self.config.eval_every)

    def evaluate(self, episodes=None):
        """Mean and std of the return of the deterministic policy tanh(μ) on the eval env."""
        returns = deterministic_returns(self.agent, self.eval_env,
                                        episodes or self.config.eval_episodes)
        return float(np.mean(returns)), float(np.std(returns))

    def _evaluate_and_log(self):
        mean, std = self.evaluate()
        self.last_eval = mean
        info = self.last_info
        row = {"step": self.t, "wall_time": round(self.elapsed, 3), "eval_return_mean": mean,
               "eval_return_std": std,
               "train_return_recent": float(np.mean(self.recent)) if self.recent else float("nan"),
               "updates": self.agent.n_updates,
               **{k: info.get(k, float("nan")) for k in DIAG_KEYS}, **interval_columns(info)}
        append_row(self.out / "progress.csv", row)

    def _postfix(self):
        info = self.last_info
        return {"eval": f"{self.last_eval:.0f}", "alpha": f"{self.agent.alpha:.3g}",
                "beta": f"{self.agent.beta:.3g}", "kl": f"{info.get('kl_exact', float('nan')):.2e}"}

    def _write_config(self):
        """config.json (:func:`provenance.write_run_config`)."""
        write_run_config(self.out, self.config, resumed=self.t > 0)

    # --- checkpoints ---------------------------------------------------------------------

    def _state(self):
        arrays = {**self.agent.state(), **self.buffer.state()}
        arrays["loop.obs"] = np.asarray(self.obs, dtype=np.float64)
        arrays["loop.counters"] = np.array([self.t, self.ep_len, self.episodes], dtype=np.int64)
        arrays["loop.floats"] = np.array([getattr(self, name) for name in LOOP_FLOATS])
        arrays["loop.recent"] = np.array(self.recent, dtype=np.float64)
        for name in ("batch_rng", "action_rng"):
            arrays[f"rng.{name}"] = np.array(rng_state_json(getattr(self, name)))
        arrays["rng.agent"] = np.array(rng_state_json(self.agent.rng))
        arrays["rng.eval_env"] = np.array(rng_state_json(self.eval_env.unwrapped.np_random))
        arrays["rng.action_space"] = np.array(rng_state_json(self.env.action_space.np_random))
        sim = env_state(self.env)
        if sim is not None:
            arrays.update(sim)
        return arrays

    def save(self):
        """Write ``checkpoint.npz`` atomically (the previous one stays whole until replaced)."""
        arrays = self._state()
        meta = {"config": self.config.to_dict(), "teac_np_version": __version__,
                "env": self.config.env, "obs_dim": self.agent.obs_dim,
                "act_dim": self.agent.act_dim, "last_info": self.last_info,
                "exact_episode": "env.sim_state" in arrays}
        checkpoint.save(self.out / "checkpoint.npz", arrays, meta)
        self.saved_step = self.t

    def expected_state(self):
        """What a checkpoint of this run must hold: name -> reference array or
        :class:`~teac_np.training.checkpoint.Rows` (shape and exact dtype)."""
        expected = self._state()
        for key in [k for k in expected if k.startswith("buffer.") and k != "buffer.ptr"]:
            ref = expected[key]
            expected[key] = Rows((Upto(self.buffer.capacity), *ref.shape[1:]), ref.dtype)
        expected["loop.recent"] = Rows((Upto(self.recent.maxlen),), np.float64)
        return expected

    def load(self, arrays, path="checkpoint", fmt=checkpoint.FORMAT):
        """Restore from a checkpoint's arrays (checked first) of format ``fmt``."""
        expected = self.expected_state()
        checkpoint.check_against(arrays, expected, path, nan_at=NAN_BEFORE_FIRST_EVAL)
        state_ranges.check_run(arrays, self.config, self.env, path)
        self.agent.load_state(checkpoint.agent_state(arrays, fmt, self.agent))
        self.buffer.load_state(arrays)
        self.obs = arrays["loop.obs"].copy()
        self.t, self.ep_len, self.episodes = (int(v) for v in arrays["loop.counters"])
        for name, value in zip(LOOP_FLOATS, arrays["loop.floats"], strict=True):
            setattr(self, name, float(value))
        self.recent = deque(arrays["loop.recent"].tolist(), maxlen=10)
        gens = {"rng.batch_rng": self.batch_rng, "rng.action_rng": self.action_rng,
                "rng.agent": self.agent.rng, "rng.eval_env": self.eval_env.unwrapped.np_random,
                "rng.action_space": self.env.action_space.np_random}
        for key, gen in gens.items():
            _restore(set_rng, path, key, gen, arrays[key])
        if "env.sim_state" in expected:
            _restore(restore_env_state, path, "env.sim_state, env.rng", self.env, arrays)
            if self.ep_len == 0:
                state_ranges.check_reset_observation(self.obs, reset_observation(self.env),
                                                     "loop.obs", path)
        else:  # not MuJoCo: the episode in progress restarts
            self.obs, _ = self.env.reset()
            self.ep_return, self.ep_len = 0.0, 0
        self.saved_step = self.t
        rundir.truncate_progress(self.out / "progress.csv", self.t, CSV_COLUMNS)


def _restore(setter, path, key, *args):
    try:
        setter(*args)
    except ValueError as exc:
        raise checkpoint.CheckpointError(f"{path}: {key}: {exc}") from exc


def resume(run_dir, total_steps=None, env=None):
    """A Trainer restored from ``run_dir/checkpoint.npz`` (optionally with a new step budget).

    The run's ``config.json`` is the truth: the checkpoint must agree with it in everything
    but ``total_steps``. ``env`` is an environment id the user typed; only then may the id
    name a module (and it must equal the recorded one). The returned Trainer holds the run
    directory's lock, released when its :meth:`Trainer.run` returns.
    """
    run_dir = Path(run_dir)
    path = run_dir / "checkpoint.npz"
    if not path.is_file():
        raise checkpoint.CheckpointError(f"no checkpoint at {path}")
    lock = rundir.RunLock(run_dir).acquire()
    try:
        meta = checkpoint.read_meta(path)
        config = rundir.run_config(run_dir, total_steps)
        trusted_env_id(config.env, env, f"{run_dir / 'config.json'}")
        rundir.check_meta(meta, config, path, run_dir=run_dir)
        trainer = Trainer(config, run_dir)
        rundir.check_meta(meta, config, path, trainer.agent.obs_dim, trainer.agent.act_dim)
        arrays, _ = checkpoint.load(path, trainer.expected_state())
        trainer.load(arrays, str(path), meta["format"])
        trainer.last_info = rundir.last_info(meta, path, arrays, config)
    except BaseException:
        lock.release()
        raise
    trainer._lock = lock
    return trainer


def train(config, out_dir, progress=True):
    """Start a new run in ``out_dir`` (refuses a directory that already holds a run)."""
    out = Path(out_dir)
    trainer = Trainer(config, out)  # a bad environment or config fails before any file
    with rundir.RunLock(out) as lock:
        for name in ("checkpoint.npz", "progress.csv"):
            if (out / name).exists():
                raise FileExistsError(f"{out} already holds a run ({name}); use --resume {out} "
                                      "to continue it, or choose another --out")
        trainer._lock = lock
        return trainer.run(progress)
