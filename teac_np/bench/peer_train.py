"""Train a peer implementation (Stable-Baselines3) and evaluate it by teac-np's protocol.

    python -m teac_np.bench.peer_train --algo sac --seed 0 --out runs/sb3-sac/seed=0
    python -m teac_np.bench.peer_train --algo ppo --steps 1000000 --eval-every 10000 \
        --seed 0 --out runs/sb3-ppo/seed=0

The run directory gets what a teac-np run has for the analysis commands: ``config.json``
(the settings, the peer's versions, this machine) and ``progress.csv`` with teac-np's
columns. The evaluation is teac-np's: every ``eval_every`` environment steps,
``eval_episodes`` deterministic episodes on a second environment seeded exactly as
``teac-np train`` seeds its own (the fifth child of ``SeedSequence(seed)``), which then
runs on from episode to episode. Columns a peer does not report are NaN; ``beta`` is SAC's
temperature. SB3 trains after its rollout step returns, so the evaluation at step k sees
the updates of steps up to k − 1 (teac-np's sees step k's too).

A peer run cannot resume: a run directory that already holds a run is refused, and an
interrupted run is made again from the start.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from teac_np import __version__
from teac_np.cli_args import OneLineParser, int_in, seed_int, width_int
from teac_np.training.config import MAX_LAYERS, MAX_WIDTH, check_memory
from teac_np.training.envs import EnvError, make_env
from teac_np.training.evaluate import deterministic_returns
from teac_np.training.peer_config import LIMITS
from teac_np.training.ppo_config import check_ppo_memory
from teac_np.training.progress import (
    CSV_COLUMNS,
    EXIT_STOPPED,
    LINE_EVERY,
    ProgressLines,
    append_row,
    install_sigint,
)
from teac_np.training.provenance import code_commit, environment

# SB3's SAC at its own settings with the learning rate and batch of the TEAC paper's Table 1
# (the settings of SB3's 1,449 on Hopper-v5 quoted in results/README.md).
SAC_SETTINGS = {"learning_rate": 1e-3, "buffer_size": 1_000_000, "learning_starts": 10_000,
                "batch_size": 100, "tau": 0.005, "gamma": 0.99, "train_freq": 1,
                "gradient_steps": 1, "ent_coef": "auto", "target_entropy": "auto",
                "net_arch": [256, 256]}
# SB3's PPO at the 37 details' MuJoCo set, the settings of ``teac-np train --algo ppo``
# (derivations/ppo_vs_sb3.md): VecNormalize for the observations and rewards, the learning
# rate annealed linearly to 0 (SB3's schedule), its plain value loss (no value clip).
PPO_SETTINGS = {"learning_rate": 3e-4, "lr_schedule": "linear", "n_steps": 2048,
                "batch_size": 64, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
                "clip_range": 0.2, "clip_range_vf": None, "ent_coef": 0.0, "vf_coef": 0.5,
                "max_grad_norm": 0.5, "normalize_advantage": True, "net_arch": [64, 64],
                "activation_fn": "tanh", "log_std_init": 0.0, "ortho_init": True,
                "norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "clip_reward": 10.0}
ALGOS = {"sac": SAC_SETTINGS, "ppo": PPO_SETTINGS}


PROG = "python -m teac_np.bench.peer_train"


class PeerError(ValueError):
    """A peer run that cannot start: the message is one line naming the flag or file."""


def eval_seed(seed):
    """The evaluation environment's seed of a teac-np run with this seed (its loop's)."""
    return int(np.random.SeedSequence(seed).spawn(5)[4].generate_state(1)[0])


class SB3Policy:
    """An SB3 model as the ``act`` that :func:`deterministic_returns` calls: actions in
    [−1, 1]^A, which the evaluation maps onto the environment's bounds."""

    def __init__(self, model):
        self.model = model
        env = model.get_env()  # PPO's VecNormalize: observations normalised, stats frozen
        self.normalize = getattr(env, "normalize_obs", None)

    def act(self, obs, deterministic=True):
        if self.normalize is not None:
            obs = self.normalize(np.asarray(obs))
        action, _ = self.model.predict(obs, deterministic=deterministic)
        return self.model.policy.scale_action(np.asarray(action, dtype=np.float64))


def _sac(env, settings, seed):
    from stable_baselines3 import SAC

    kwargs = {k: v for k, v in settings.items() if k != "net_arch"}
    return SAC("MlpPolicy", env, policy_kwargs={"net_arch": list(settings["net_arch"])},
               seed=seed, device="cpu", verbose=0, **kwargs)


def _ppo(env, settings, seed):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: Monitor(env)]), norm_obs=settings["norm_obs"],
                        norm_reward=settings["norm_reward"], clip_obs=settings["clip_obs"],
                        clip_reward=settings["clip_reward"], gamma=settings["gamma"])
    lr = settings["learning_rate"]
    schedule = (lambda progress: lr * progress) if settings["lr_schedule"] == "linear" else lr
    policy = {"net_arch": {"pi": list(settings["net_arch"]), "vf": list(settings["net_arch"])},
              "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[
                  settings["activation_fn"]],
              "log_std_init": settings["log_std_init"], "ortho_init": settings["ortho_init"]}
    kwargs = {k: settings[k] for k in ("n_steps", "batch_size", "n_epochs", "gamma",
                                       "gae_lambda", "clip_range", "clip_range_vf", "ent_coef",
                                       "vf_coef", "max_grad_norm", "normalize_advantage")}
    model = PPO("MlpPolicy", venv, learning_rate=schedule, policy_kwargs=policy, seed=seed,
                device="cpu", verbose=0, **kwargs)
    venv.seed(seed)  # PPO's seed reaches the env at its first reset
    return model


BUILDERS = {"sac": _sac, "ppo": _ppo}


def _row(model, step, wall, returns, recent):
    row = dict.fromkeys(CSV_COLUMNS, float("nan"))
    row.update(step=step, wall_time=round(wall, 3), eval_return_mean=float(np.mean(returns)),
               eval_return_std=float(np.std(returns)), updates=int(model._n_updates),
               train_return_recent=float(np.mean(recent)) if recent else float("nan"))
    log_beta = getattr(model, "log_ent_coef", None)
    if log_beta is not None:
        row.update(beta=float(np.exp(log_beta.detach().cpu().numpy()[0])))  # no α: NaN
    return row


def make_callback(out, eval_env, every, episodes, lines=False):
    """An SB3 callback that evaluates by teac-np's protocol and appends to progress.csv;
    with ``lines``, a ``progress step=… sps=…`` line every 1,000 steps (a sweep reads it)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Evaluate(BaseCallback):
        def _on_training_start(self):
            self.start, self.recent = time.perf_counter(), deque(maxlen=10)
            self.lines = ProgressLines(0) if lines else None

        def _on_step(self):
            if self.lines is not None and self.num_timesteps % LINE_EVERY == 0:
                self.lines.report(self.num_timesteps, self.locals.get("total_timesteps", 0))
            for info in self.locals.get("infos", []):
                if "episode" in info:  # SB3's Monitor: an episode ended
                    self.recent.append(float(info["episode"]["r"]))
            if self.num_timesteps % every == 0:
                wall = time.perf_counter() - self.start
                returns = deterministic_returns(SB3Policy(self.model), eval_env, episodes)
                append_row(out / "progress.csv",
                           _row(self.model, self.num_timesteps, wall, returns, self.recent))
            return True

    return Evaluate()


def _write_config(out, args, settings):
    import stable_baselines3
    import torch

    config = {"peer": "sb3", "algo": args.algo, "env": args.env, "total_steps": args.steps,
              "seed": args.seed, "eval_every": args.eval_every,
              "eval_episodes": args.eval_episodes, "threads": args.threads, **settings}
    data = {"config": config, "teac_np_version": __version__,
            "peer_versions": {"stable_baselines3": stable_baselines3.__version__,
                              "torch": torch.__version__},
            "code_commits": [c for c in [code_commit()] if c], "environments": [environment()]}
    (out / "config.json").write_text(json.dumps(data, indent=2) + "\n")


def check_peer_memory(algo, settings, obs_dim, act_dim, available=None):
    """A PeerError naming ``--net-arch`` unless the peer's networks (and SAC's replay
    buffer) fit in this machine's memory, found before torch allocates them: teac-np's own
    estimates for the same networks, in float32 as SB3's torch policies are."""
    widths = tuple(settings["net_arch"])
    try:
        if algo == "sac":
            check_memory(SimpleNamespace(dtype="float32", buffer_size=settings["buffer_size"],
                                         hidden=widths), obs_dim, act_dim, available)
        else:
            check_ppo_memory(SimpleNamespace(dtype="float32", n_steps=settings["n_steps"],
                                             hidden=widths), obs_dim, act_dim, available)
    except ValueError as exc:
        raise PeerError(f"--net-arch: {exc}") from None


def train_peer(args, settings):
    """One peer run into ``args.out``."""
    import torch

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    if (out / "progress.csv").exists() or (out / "config.json").exists():
        raise PeerError(f"--out {out} already holds a run (a peer run cannot resume; remove "
                        "it to make the run again)")
    env, eval_env = (make_env(args.env, algo=f"SB3's {args.algo.upper()}") for _ in range(2))
    check_peer_memory(args.algo, settings, env.observation_space.shape[0],
                      env.action_space.shape[0])
    eval_env.reset(seed=eval_seed(args.seed))
    model = BUILDERS[args.algo](env, settings, args.seed)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PeerError(f"--out {out}: cannot make it ({exc.strerror})") from None
    _write_config(out, args, settings)
    model.learn(args.steps, callback=make_callback(out, eval_env, args.eval_every,
                                                   args.eval_episodes,
                                                   lines=args.progress == "lines"))
    return out


def build_parser():
    p = OneLineParser(prog=PROG,
                      description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=sorted(ALGOS), required=True)
    p.add_argument("--out", required=True, metavar="RUN_DIR")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--steps", type=int_in(1, LIMITS["total_steps"]), default=100_000)
    p.add_argument("--eval-every", type=int_in(1, LIMITS["eval_every"]), default=4_000)
    p.add_argument("--eval-episodes", type=int_in(1, LIMITS["eval_episodes"]), default=10)
    p.add_argument("--threads", type=int_in(1, LIMITS["threads"]), default=1,
                   help="torch's intra-op threads")
    p.add_argument("--learning-starts", type=int_in(0, LIMITS["learning_starts"]),
                   default=None, help="override the algorithm's learning_starts (tests, smoke "
                   "runs)")
    p.add_argument("--net-arch", type=width_int, nargs="+", default=None, metavar="WIDTH",
                   help=f"override the hidden widths (tests, smoke runs): 1 to {MAX_LAYERS} "
                   f"widths of at most {MAX_WIDTH:,}")
    p.add_argument("--progress", choices=("none", "lines"), default="none",
                   help="lines: a 'progress step=… sps=…' line every 1,000 steps (a sweep's)")
    return p


def _error(message):
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def main(argv=None, *, exits=False):
    """The command line; ``exits``: the process ends with main's code (``python -m``), so
    after a Ctrl-C, SIGINT stays ignored to the end: a second one during the interpreter's
    exit (torch's exit callbacks) prints nothing either. Otherwise the caller's handler is
    put back."""
    args = build_parser().parse_args(argv)
    settings = dict(ALGOS[args.algo])
    if args.learning_starts is not None:
        if "learning_starts" not in settings:
            return _error(f"--learning-starts is not a setting of {args.algo}")
        settings["learning_starts"] = args.learning_starts
    if args.net_arch is not None:
        if len(args.net_arch) > MAX_LAYERS:
            return _error(f"--net-arch: at most {MAX_LAYERS} widths, got {len(args.net_arch)}")
        settings["net_arch"] = list(args.net_arch)
    from teac_np.bench.peers import missing_modules

    missing = missing_modules("sb3")
    if missing:
        return _error(f"the peer needs {', '.join(missing)}: pip install -e \".[bench]\"")
    try:
        out = train_peer(args, settings)
    except (PeerError, EnvError) as exc:
        return _error(str(exc))
    except KeyboardInterrupt:  # a peer run cannot resume: the next sweep makes it again
        previous = None
        try:  # a second Ctrl-C (a sweep's driver passes each of its own on) changes nothing
            try:
                previous = install_sigint(signal.SIG_IGN)
            except KeyboardInterrupt:  # the second, pending before SIGINT was ignored
                previous = install_sigint(signal.SIG_IGN)
            print(f"{PROG}: stopped before step {args.steps:,}; a peer run cannot resume, so "
                  f"{args.out} is to be made again", file=sys.stderr)
        except KeyboardInterrupt:  # a third, or one raised while printing: the line is cut
            pass
        finally:
            if previous is not None and not exits:
                signal.signal(signal.SIGINT, previous)
        return EXIT_STOPPED
    print(f"peer run written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(exits=True))
