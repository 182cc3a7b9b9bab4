"""PPO's line of ``teac-np bench``: env-steps/s of our PPO and of SB3's PPO at the same
settings (Hopper-v5, rollouts of 2,048 steps, 10 epochs of 32 minibatches of 64, 64×64 tanh
networks, observation and reward normalisation), measured in the same run, one thread each.

Each side runs ``rollouts`` whole rollouts, every step and every update timed together (no
evaluation), after one untimed rollout that warms both up. SB3 runs in a subprocess
(``python -m teac_np.bench.ppo_speed --sb3``) so that PyTorch's threads and imports do not
touch ours; its time is that of ``PPO.learn`` alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time

from teac_np.bench.peers import missing_modules
from teac_np.cli_args import OneLineParser, int_in, seed_int
from teac_np.training.ppo_config import LIMITS

ENV_ID = "Hopper-v5"
N_STEPS = 2048
# timed rollouts: with the warm-up's, (rollouts + 1) * N_STEPS is the run's total_steps
rollouts_int = int_in(1, LIMITS["total_steps"] // N_STEPS - 1)


def measure_ours(rollouts, seed):
    """Env-steps/s of our training loop over ``rollouts`` rollouts and their updates."""
    from threadpoolctl import threadpool_limits

    from teac_np.ppo.trainer import PPOTrainer
    from teac_np.training.ppo_config import make_ppo_config

    config = make_ppo_config(env=ENV_ID, seed=seed, n_steps=N_STEPS,
                             total_steps=(rollouts + 1) * N_STEPS)
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(1, user_api="blas"):
        trainer = PPOTrainer(config, tmp)

        def rollout():
            for _ in range(N_STEPS):
                trainer.env_step()
            trainer.update()

        rollout()  # warm-up
        start = time.perf_counter()
        for _ in range(rollouts):
            rollout()
        seconds = time.perf_counter() - start
    return rollouts * N_STEPS / seconds


def measure_sb3(rollouts, seed):
    """Env-steps/s of SB3's ``PPO.learn`` (the peer runner's settings), in this process."""
    import torch

    from teac_np.bench.peer_train import PPO_SETTINGS, _ppo
    from teac_np.training.envs import make_env

    torch.set_num_threads(1)
    model = _ppo(make_env(ENV_ID), dict(PPO_SETTINGS), seed)
    model.learn(N_STEPS)  # warm-up
    start = time.perf_counter()
    model.learn(rollouts * N_STEPS, reset_num_timesteps=False)
    return rollouts * N_STEPS / (time.perf_counter() - start)


def sb3_in_subprocess(rollouts, seed):
    """SB3's rate from a child process (OpenBLAS and torch at one thread), or None."""
    if missing_modules("sb3"):
        return None
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    import os

    proc = subprocess.run([sys.executable, "-m", "teac_np.bench.ppo_speed", "--sb3",
                           str(rollouts), str(seed)], capture_output=True, text=True,
                          env={**os.environ, **env}, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"SB3 PPO timing failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])["steps_per_s"]


def print_ppo(rollouts, seed):
    """Measure both and print the PPO section."""
    print(f"\nPPO ({ENV_ID}, {rollouts} rollouts of {N_STEPS:,} steps, each followed by its "
          "10 epochs of 32 minibatches; 64x64 tanh; one thread each; no evaluation)")
    ours = measure_ours(rollouts, seed)
    theirs = sb3_in_subprocess(rollouts, seed)
    print(f"  teac-np PPO: {ours:,.0f} env-steps/s")
    if theirs is None:
        print("  SB3 PPO: skipped (pip install -e '.[bench]')")
    else:
        print(f"  SB3 PPO:     {theirs:,.0f} env-steps/s  (teac-np / SB3 = {ours / theirs:.2f})")
    return ours, theirs


def main(argv=None):
    """``ROLLOUTS [SEED]``: the PPO section; ``--sb3 ROLLOUTS SEED``: SB3's rate as JSON (the
    child process of :func:`sb3_in_subprocess`)."""
    parser = OneLineParser(prog="python -m teac_np.bench.ppo_speed",
                           description="env-steps/s of our PPO and SB3's PPO")
    parser.add_argument("--sb3", action="store_true",
                        help="time SB3's PPO alone and print its rate as JSON")
    parser.add_argument("rollouts", type=rollouts_int, nargs="?", default=2,
                        help="timed rollouts of 2,048 steps (default 2)")
    parser.add_argument("seed", type=seed_int, nargs="?", default=0)
    args = parser.parse_args(argv)
    if args.sb3:
        print(json.dumps({"steps_per_s": measure_sb3(args.rollouts, args.seed)}))
    else:
        print_ppo(args.rollouts, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
