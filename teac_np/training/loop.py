"""The training loop: the published code's schedule around Algorithm 1, with exact resume.

Run directory: ``config.json`` (resolved config and package version), ``progress.csv``
(one row per evaluation, columns in :data:`CSV_COLUMNS`) and ``checkpoint.npz``.
One seed fixes everything: it is split (``numpy.random.SeedSequence.spawn``) into the
generators for network initialisation (and the agent's policy noise), minibatches, random
actions, the training environment and the evaluation environment.
"""

from __future__ import annotations

import csv
import json
import signal
import time
from collections import deque
from pathlib import Path

import numpy as np

from teac_np import __version__
from teac_np.core.agent import TEACAgent
from teac_np.training import checkpoint
from teac_np.training.envs import (
    ActionScaler,
    env_state,
    make_env,
    restore_env_state,
    rng_state_json,
)
from teac_np.training.envs import set_rng_state_json as set_rng
from teac_np.training.evaluate import deterministic_returns
from teac_np.training.replay import ReplayBuffer

CSV_COLUMNS = ("step", "wall_time", "eval_return_mean", "eval_return_std", "train_return_recent",
               "critic_loss", "actor_loss", "alpha", "beta", "kl_estimate", "kl_exact",
               "entropy", "eta", "q_mean", "v_mean", "dual_g", "updates")
DIAG_KEYS = ("critic_loss", "actor_loss", "alpha", "beta", "kl_estimate", "kl_exact", "entropy",
             "eta", "q_mean", "v_mean", "dual_g")


class TrainingError(RuntimeError):
    """Training cannot go on (a NaN or inf); the last good checkpoint is kept."""


class Trainer:
    """Owns the environments, the agent, the buffer and the generators of one run."""

    def __init__(self, config, out_dir):
        self.config, self.out = config, Path(out_dir)
        self.env = make_env(config.env, config.max_episode_steps)
        self.eval_env = make_env(config.env, config.max_episode_steps)
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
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

    # --- the loop --------------------------------------------------------------------------

    def run(self, progress=True):
        """Train until ``config.total_steps``; saves on a clean stop and on Ctrl-C."""
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=self.config.blas_threads, user_api="blas"):
            return self._run(progress)

    def _run(self, progress):
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        self._write_config()
        bar = _progress_bar(progress, cfg.total_steps, self.t)
        old_handler = _install_sigint(self._on_sigint)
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
        obs2, r, terminated, truncated, _ = self.env.step(self.scale(a))
        self.buffer.add(self.obs, a, r, obs2, terminated)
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
        for _ in range(n_updates):
            info = self.agent.update(self.buffer.sample(cfg.batch_size, self.batch_rng))
            for key in DIAG_KEYS:
                value = info[key]
                if not np.isfinite(value):
                    raise TrainingError(f"{key} became {value} at step {self.t} (update "
                                        f"{self.agent.n_updates}); the last good checkpoint "
                                        f"in {self.out} is kept")
                sums[key] += value
        self._check_parameters()
        self.last_info = {k: v / n_updates for k, v in sums.items()}
        self.last_info["alpha"], self.last_info["beta"] = self.agent.alpha, self.agent.beta

    def _check_parameters(self):
        for name in ("actor", "critic", "critic_target", "old_actor"):
            if not np.isfinite(getattr(self.agent, name).flat.sum()):
                raise TrainingError(f"{name} parameters hold NaN or inf at step {self.t} "
                                    f"(update {self.agent.n_updates}); the last good checkpoint "
                                    f"in {self.out} is kept")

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
               **{k: info.get(k, float("nan")) for k in DIAG_KEYS}}
        path = self.out / "progress.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)

    def _postfix(self):
        info = self.last_info
        return {"eval": f"{self.last_eval:.0f}", "alpha": f"{self.agent.alpha:.3g}",
                "beta": f"{self.agent.beta:.3g}", "kl": f"{info.get('kl_exact', float('nan')):.2e}"}

    def _write_config(self):
        data = {"config": self.config.to_dict(), "teac_np_version": __version__}
        (self.out / "config.json").write_text(json.dumps(data, indent=2) + "\n")

    # --- checkpoints ---------------------------------------------------------------------

    def _state(self):
        arrays = {**self.agent.state(), **self.buffer.state()}
        arrays["loop.obs"] = np.asarray(self.obs, dtype=np.float64)
        arrays["loop.counters"] = np.array([self.t, self.ep_len, self.episodes], dtype=np.int64)
        arrays["loop.floats"] = np.array([self.ep_return, self.elapsed, self.last_eval])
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

    def load(self, arrays, path="checkpoint", fmt=checkpoint.FORMAT):
        """Restore from a checkpoint's arrays (checked first) of format ``fmt``."""
        expected = self._state()
        for key in [k for k in expected if k.startswith("buffer.") and k != "buffer.ptr"]:
            expected[key] = (None, *expected[key].shape[1:])
        expected["loop.recent"] = (None,)
        checkpoint.check_against(arrays, expected, path)
        self.agent.load_state(checkpoint.agent_state(arrays, fmt, self.agent))
        self.buffer.load_state(arrays)
        self.obs = arrays["loop.obs"].copy()
        self.t, self.ep_len, self.episodes = (int(v) for v in arrays["loop.counters"])
        self.ep_return, self.elapsed, self.last_eval = (float(v) for v in arrays["loop.floats"])
        self.recent = deque(arrays["loop.recent"].tolist(), maxlen=10)
        for name in ("batch_rng", "action_rng"):
            set_rng(getattr(self, name), arrays[f"rng.{name}"])
        set_rng(self.agent.rng, arrays["rng.agent"])
        set_rng(self.eval_env.unwrapped.np_random, arrays["rng.eval_env"])
        set_rng(self.env.action_space.np_random, arrays["rng.action_space"])
        if "env.sim_state" in expected:
            restore_env_state(self.env, arrays)
        else:  # not MuJoCo: the episode in progress restarts
            self.obs, _ = self.env.reset()
            self.ep_return, self.ep_len = 0.0, 0
        _truncate_progress(self.out / "progress.csv", self.t)


def _install_sigint(handler):
    """Ctrl-C sets a flag checked between steps (only possible in the main thread)."""
    try:
        return signal.signal(signal.SIGINT, handler)
    except ValueError:
        return None


def _truncate_progress(path, step):
    """Drop CSV rows written after the checkpoint (a run killed between the two)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    keep = [r for r in rows if int(r["step"]) <= step]
    if len(keep) != len(rows):
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
            writer.writeheader()
            writer.writerows(keep)


def _progress_bar(enabled, total, initial):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.05)


def resume(run_dir, total_steps=None):
    """A Trainer restored from ``run_dir/checkpoint.npz`` (optionally with a new step budget)."""
    run_dir = Path(run_dir)
    path = run_dir / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    steps = {} if total_steps is None else {"total_steps": int(total_steps)}
    config = checkpoint.config_from_meta(meta, path, **steps)
    trainer = Trainer(config, run_dir)
    dims = (meta.get("obs_dim"), meta.get("act_dim"))
    if dims != (trainer.agent.obs_dim, trainer.agent.act_dim):
        raise checkpoint.CheckpointError(
            f"{path} was written for observation/action dimensions {dims}, but {config.env} has "
            f"{(trainer.agent.obs_dim, trainer.agent.act_dim)}")
    trainer.load(arrays, str(path), meta["format"])
    trainer.last_info = {k: float(v) for k, v in dict(meta.get("last_info", {})).items()}
    return trainer


def train(config, out_dir, progress=True):
    """Start a new run in ``out_dir`` (refuses a directory that already holds a checkpoint)."""
    out = Path(out_dir)
    for name in ("checkpoint.npz", "progress.csv"):
        if (out / name).exists():
            raise FileExistsError(f"{out} already holds a run ({name}); use --resume {out} to "
                                  "continue it, or choose another --out")
    return Trainer(config, out).run(progress)
