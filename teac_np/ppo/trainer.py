"""The PPO training loop: rollouts of ``n_steps``, then ``n_epochs`` passes of minibatch
steps; evaluation and a checkpoint every ``eval_every`` steps; exact resume.

Run directory: ``config.json`` (the config, with ``algo = "ppo"``), ``progress.csv``
(columns in :data:`teac_np.ppo.progress.PPO_COLUMNS`) and ``checkpoint.npz``
(``teac_np.ppo.checkpoint``). One seed is split into the generators of initialisation,
minibatch order, action noise, the training environment and the evaluation environment.
"""

from __future__ import annotations

import signal
import time
from collections import deque
from pathlib import Path

import numpy as np

from teac_np.ppo import checkpoint
from teac_np.ppo.agent import PPOAgent
from teac_np.ppo.normalize import RewardScaler
from teac_np.ppo.progress import UPDATE_KEYS, append_row
from teac_np.ppo.rollout import Rollout
from teac_np.training import checkpoint as C
from teac_np.training import rundir
from teac_np.training.envs import ActionScaler, make_env, trusted_env_id
from teac_np.training.evaluate import deterministic_returns
from teac_np.training.loop import TrainingError
from teac_np.training.ppo_config import LOG_STD_BOUND, check_ppo_memory
from teac_np.training.progress import LINE_EVERY, ProgressLines, install_sigint, progress_bar


def learning_rate(config, rollouts_done, steps_done):
    """Adam's rate for the update after ``rollouts_done`` earlier rollouts (``lr_schedule``)."""
    if config.lr_schedule == "constant":
        return config.lr
    if config.lr_schedule == "linear":  # CleanRL: 1 − k/K, K = total // n_steps
        frac = 1.0 - rollouts_done / max(config.total_steps // config.n_steps, 1)
    else:  # SB3: the rollout's steps are counted before the update
        frac = 1.0 - steps_done / config.total_steps
    return config.lr * max(frac, 0.0)


class PPOTrainer:
    """Owns the environments, the agent, the rollout, the normalisers and the generators."""

    def __init__(self, config, out_dir):
        self.config, self.out = config, Path(out_dir)
        self.env = make_env(config.env, config.max_episode_steps, algo="PPO")
        self.eval_env = make_env(config.env, config.max_episode_steps, algo="PPO")
        obs_dim, act_dim = self.env.observation_space.shape[0], self.env.action_space.shape[0]
        check_ppo_memory(config, obs_dim, act_dim)
        self.scale = ActionScaler(self.env.action_space)
        seeds = np.random.SeedSequence(config.seed).spawn(5)
        init_rng, self.batch_rng, self.action_rng = (np.random.default_rng(s) for s in seeds[:3])
        env_seed, eval_seed = (int(s.generate_state(1)[0]) for s in seeds[3:])
        self.agent = PPOAgent(obs_dim, act_dim, config, init_rng)
        self.rollout = Rollout(config.n_steps, obs_dim, act_dim)
        self.rewards = RewardScaler(config.gamma, config.reward_clip, config.norm_reward)
        self.env.action_space.seed(env_seed)
        obs, _ = self.env.reset(seed=env_seed)
        self.obs_n = self.agent.obs_norm.update(obs)
        self.eval_env.reset(seed=eval_seed)
        self.t, self.ep_len, self.episodes, self.rollouts = 0, 0, 0, 0
        self.ep_return, self.elapsed, self.last_eval = 0.0, 0.0, float("nan")
        self.recent = deque(maxlen=10)
        self.last_info, self._stop, self.saved_step, self._lock = {}, False, None, None

    def run(self, progress=True):
        """Train until ``config.total_steps``; saves every evaluation, on a clean stop and on
        Ctrl-C. The run directory is locked until this returns."""
        from threadpoolctl import threadpool_limits

        lock, self._lock = self._lock or rundir.RunLock(self.out), None
        # An overflow stops the run in one line (the checks of each step, each update and
        # each save), without NumPy's warnings before it; the values are unchanged.
        with lock, threadpool_limits(limits=self.config.blas_threads, user_api="blas"), \
                np.errstate(over="ignore", invalid="ignore"):
            return self._run(progress)

    def _run(self, progress):
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        checkpoint.write_config(self)
        bar = progress_bar(progress, cfg.total_steps, self.t)
        lines = ProgressLines(self.t) if progress == "lines" else None
        old_handler = install_sigint(self._on_sigint)
        start = time.perf_counter() - self.elapsed
        try:
            while self.t < cfg.total_steps and not self._stop:
                self.env_step()
                if self.rollout.full:
                    self.update()
                if self.t % cfg.eval_every == 0:
                    self.elapsed = time.perf_counter() - start
                    self.evaluate_and_log()
                    checkpoint.save(self)
                if bar is not None:
                    bar.update(1)
                elif lines is not None and self.t % LINE_EVERY == 0:
                    lines.report(self.t, cfg.total_steps)
            self.elapsed = time.perf_counter() - start
            checkpoint.save(self)
        finally:
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
            if bar is not None:
                bar.close()
        return self

    def _on_sigint(self, signum, frame):
        self._stop = True

    def env_step(self):
        """One environment step with the sampled action (its clip to the bounds goes to the
        environment, the unclipped sample into the rollout)."""
        u, logp, v = self.agent.sample(self.obs_n, self.action_rng)
        self._check_finite("the policy's action or value", u, logp, v)
        obs2, r, terminated, truncated, _ = self.env.step(self.scale(np.clip(u, -1.0, 1.0)))
        ended = bool(terminated or truncated)
        self.ep_return += float(r)
        self.ep_len += 1
        scaled = self.rewards(r, ended)
        obs_before = self.obs_n
        boot = 0.0
        if ended:
            self.recent.append(self.ep_return)
            self.episodes += 1
            self.ep_return, self.ep_len = 0.0, 0
            final = obs2
            obs2, _ = self.env.reset()
            self.obs_n = self.agent.obs_norm.update(obs2)
            if truncated and not terminated:  # bootstrap from V(s'), s' the last observation
                boot = float(self.agent.value(self.agent.obs_norm(final))[0])
                self._check_finite("the value of the episode's last observation", boot)
        else:
            self.obs_n = self.agent.obs_norm.update(obs2)
        self.rollout.add(obs_before, u, logp, v, scaled, bool(terminated), ended, boot)
        self.t += 1

    def _check_finite(self, what, *values):
        if not all(np.isfinite(x).all() for x in values):
            raise TrainingError(f"{what} is not finite at step {self.t + 1} (weights or "
                                f"log-std NaN, inf or too large); {self.kept()}")

    def kept(self):
        """What a run stopped by an error leaves behind, for its message."""
        return rundir.kept(self.out, self.saved_step)

    def update(self):
        """GAE over the full rollout, then the epochs of minibatch steps."""
        cfg = self.config
        last_value = float(self.agent.value(self.obs_n)[0])
        data = self.rollout.advantages(last_value, cfg.gamma, cfg.gae_lambda)
        lr = learning_rate(cfg, self.rollouts, self.t)
        info = self.agent.update(data, self.batch_rng, lr)
        from teac_np.ppo.losses import explained_variance

        info["explained_variance"] = explained_variance(data["val"], data["ret"])
        info["log_std_mean"] = float(np.mean(self.agent.log_std))
        info["lr"] = lr
        if not np.all(np.isfinite(self.agent.flat)):
            raise TrainingError(f"PPO parameters hold NaN or inf after the update at step "
                                f"{self.t}; {self.kept()}")
        if np.any(np.abs(self.agent.log_std) > LOG_STD_BOUND):
            raise TrainingError(f"the policy's log-std left [-{LOG_STD_BOUND:g}, "
                                f"{LOG_STD_BOUND:g}] in the update at step {self.t} "
                                f"(max |log-std| {np.max(np.abs(self.agent.log_std)):.4g}); "
                                f"{self.kept()}")
        self.rollout.pos = 0
        self.rollouts += 1
        self.last_info = {k: float(info[k]) for k in UPDATE_KEYS}

    def evaluate(self, episodes=None):
        returns = deterministic_returns(self.agent, self.eval_env,
                                        episodes or self.config.eval_episodes)
        return float(np.mean(returns)), float(np.std(returns))

    def evaluate_and_log(self):
        mean, std = self.evaluate()
        self.last_eval = mean
        recent = float(np.mean(self.recent)) if self.recent else float("nan")
        row = {"step": self.t, "wall_time": round(self.elapsed, 3), "eval_return_mean": mean,
               "eval_return_std": std, "train_return_recent": recent,
               "updates": self.agent.n_updates,
               **{k: self.last_info.get(k, float("nan")) for k in UPDATE_KEYS}}
        append_row(self.out / "progress.csv", row)


def train(config, out_dir, progress=True):
    """Start a new PPO run in ``out_dir`` (refuses a directory that already holds a run)."""
    out = Path(out_dir)
    trainer = PPOTrainer(config, out)
    with rundir.RunLock(out) as lock:
        for name in ("checkpoint.npz", "progress.csv"):
            if (out / name).exists():
                raise FileExistsError(f"{out} already holds a run ({name}); use --resume {out} "
                                      "to continue it, or choose another --out")
        trainer._lock = lock
        return trainer.run(progress)


def resume(run_dir, total_steps=None, env=None):
    """A PPOTrainer restored from ``run_dir/checkpoint.npz``, holding the run's lock."""
    run_dir = Path(run_dir)
    path = run_dir / "checkpoint.npz"
    if not path.is_file():
        raise C.CheckpointError(f"no checkpoint at {path}")
    lock = rundir.RunLock(run_dir).acquire()
    try:
        meta = C.read_meta(path)
        config = checkpoint.run_config(run_dir, total_steps)
        trusted_env_id(config.env, env, f"{run_dir / 'config.json'}")
        rundir.check_meta(meta, config, path)
        trainer = PPOTrainer(config, run_dir)
        rundir.check_dims(meta, path, config.env, trainer.agent.obs_dim, trainer.agent.act_dim)
        arrays, _ = C.load(path, checkpoint.expected_state(trainer))
        checkpoint.load(trainer, arrays, str(path))
        trainer.last_info = checkpoint.last_info(meta, arrays, trainer, str(path))
    except BaseException:
        lock.release()
        raise
    trainer._lock = lock
    return trainer
