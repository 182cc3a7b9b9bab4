"""Peer throughput for ``teac-np bench``: Stable-Baselines3 SAC (PyTorch) and SBX SAC (JAX).

Run as ``python -m teac_np.bench_peers --peer sb3 --threads 1 --steps 2000``: one peer per
process, so thread settings and framework imports cannot leak into teac-np's timing or into
each other. The settings are teac-np's (Table 1): Hopper-v5, batch 100, two hidden layers of
256 for the actor and both critics, one gradient step per environment step, a 1e6 buffer,
learned temperature. The clock starts ``warmup`` training steps after ``learning_starts``
(JAX compiles its update on the first call) and stops when ``learn`` ends. The last line
printed is one JSON object that the parent (``teac_np.bench``) parses.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

PEERS = {"sb3": "stable_baselines3", "sbx": "sbx"}
INSTALL_HINT = 'pip install -e ".[bench]"'


def missing_modules(peer):
    """The modules a peer needs that are not importable (empty when it can run)."""
    import importlib.util

    needed = {"sb3": ("stable_baselines3", "torch"), "sbx": ("sbx", "jax", "flax")}[peer]
    return [m for m in needed if importlib.util.find_spec(m) is None]


def _set_threads(peer, threads):
    """One or two intra-op threads; for JAX this must happen before it is imported."""
    if peer == "sb3":
        import torch

        torch.set_num_threads(threads)
        torch.set_num_interop_threads(1)
        return f"torch.set_num_threads({threads})"
    if threads == 1:
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_cpu_multi_thread_eigen=false".strip()
        return "XLA_FLAGS=--xla_cpu_multi_thread_eigen=false"
    return "XLA default (all cores)"


def _make_model(peer, env, learning_starts, seed):
    """A SAC model at teac-np's settings (the learning rates do not change the speed)."""
    if peer == "sb3":
        from stable_baselines3 import SAC
    else:
        from sbx import SAC
    return SAC("MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000,
               learning_starts=learning_starts, batch_size=100, tau=0.005, gamma=0.99,
               train_freq=1, gradient_steps=1, ent_coef="auto",
               policy_kwargs={"net_arch": [256, 256]}, seed=seed, verbose=0, device="cpu")


def _param_counts(peer, model):
    """Parameters of one actor and of all critics (to check the architectures agree)."""
    if peer == "sb3":
        policy = model.policy
        actor = sum(p.numel() for p in policy.actor.parameters())
        critic = sum(p.numel() for p in policy.critic.parameters())
        return int(actor), int(critic)
    import jax

    def size(tree):
        return int(sum(leaf.size for leaf in jax.tree_util.tree_leaves(tree)))

    return size(model.policy.actor_state.params), size(model.policy.qf_state.params)


def _clock_callback(start_step):
    """A callback that notes the wall time at ``start_step`` and when training ends."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t_start = self.t_end = None
            self.step_start = self.step_end = None

        def _on_step(self):
            if self.t_start is None and self.num_timesteps >= start_step:
                self.t_start, self.step_start = time.perf_counter(), self.num_timesteps
            return True

        def _on_training_end(self):
            self.t_end, self.step_end = time.perf_counter(), self.num_timesteps

    return Clock()


def run_peer(peer, threads, steps, learning_starts=1000, warmup=300, seed=0):
    """Environment steps per second of a peer's SAC after learning (and compiling) started."""
    threading = _set_threads(peer, threads)
    import gymnasium as gym

    env = gym.make("Hopper-v5")
    model = _make_model(peer, env, learning_starts, seed)
    clock = _clock_callback(learning_starts + warmup)
    t0 = time.perf_counter()
    model.learn(total_timesteps=learning_starts + warmup + steps, callback=clock)
    total_wall = time.perf_counter() - t0
    timed_steps = clock.step_end - clock.step_start
    seconds = clock.t_end - clock.t_start
    actor_params, critic_params = _param_counts(peer, model)
    return {
        "peer": peer, "module": PEERS[peer], "version": _version(peer), "threads": threads,
        "threading": threading, "timed_steps": int(timed_steps), "seconds": seconds,
        "steps_per_s": timed_steps / seconds, "total_wall_s": total_wall,
        "learning_starts": learning_starts, "warmup": warmup,
        "actor_params": actor_params, "critic_params": critic_params,
    }


def _version(peer):
    import importlib.metadata as md

    dist = {"sb3": ("stable-baselines3", "torch"), "sbx": ("sbx-rl", "jax")}[peer]
    return ", ".join(f"{d} {md.version(d)}" for d in dist)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", choices=sorted(PEERS), required=True)
    parser.add_argument("--threads", type=int, choices=(1, 2), default=1)
    parser.add_argument("--steps", type=int, default=2000, help="timed environment steps")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=300,
                        help="training steps after learning_starts before the clock starts")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    missing = missing_modules(args.peer)
    if missing:
        print(json.dumps({"peer": args.peer, "missing": missing, "install": INSTALL_HINT}))
        return 2
    result = run_peer(args.peer, args.threads, args.steps, args.learning_starts, args.warmup,
                      args.seed)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
