"""What ``teac-np bench`` compares teac-np with: the machine's matmul ceiling, and SAC in
Stable-Baselines3 (PyTorch) and SBX (JAX) at the same settings.

The ceiling counts one update's matmul FLOPs from the layer shapes and divides this machine's
float32 rate on a 100x256 @ 256x256 product by it. Each peer runs in its own process
(``python -m teac_np.bench.peers --peer sb3 --threads 1 --steps 2000``) so thread settings
and framework imports cannot leak into teac-np's timing or into each other. The settings are
teac-np's (Table 1): Hopper-v5, batch 100, two hidden layers of 256 for the actor and both
critics, one gradient step per environment step, a 1e6 buffer, learned temperature. The
clock starts ``warmup`` training steps after ``learning_starts`` (JAX compiles its update on
the first call) and stops when ``learn`` ends. The child's last line is one JSON object.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from teac_np.cli_args import OneLineParser, count_int, int_in, seconds, seed_int
from teac_np.training.peer_config import LIMITS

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
    return f"XLA's default thread pool ({os.cpu_count()} cores)"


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


def _settings(model):
    """The settings that decide the work per step, read back from the built model."""
    freq, ent = model.train_freq, model.ent_coef
    return {"batch_size": model.batch_size, "buffer_size": model.buffer_size,
            "train_freq": getattr(freq, "frequency", freq), "gradient_steps": model.gradient_steps,
            "ent_coef": ent if isinstance(ent, str) else type(ent).__name__}


def _clock_callback(start_step, budget_s):
    """A callback that notes the wall and CPU time at ``start_step`` and when training ends.

    Training stops early once the clock has run ``budget_s`` seconds (a loaded machine can
    make a peer crawl); the rate is then taken over the steps done by then.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t_start = self.t_end = self.cpu_start = self.cpu_end = None
            self.step_start = self.step_end = None

        def _on_step(self):
            if self.t_start is None and self.num_timesteps >= start_step:
                self.t_start, self.step_start = time.perf_counter(), self.num_timesteps
                self.cpu_start = time.process_time()
            return self.t_start is None or time.perf_counter() - self.t_start < budget_s

        def _on_training_end(self):
            self.t_end, self.step_end = time.perf_counter(), self.num_timesteps
            self.cpu_end = time.process_time()

    return Clock()


def run_peer(peer, threads, steps, learning_starts=1000, warmup=300, seed=0, budget_s=120.0):
    """Environment steps per second of a peer's SAC after learning (and compiling) started."""
    threading = _set_threads(peer, threads)
    import gymnasium as gym

    env = gym.make("Hopper-v5")
    model = _make_model(peer, env, learning_starts, seed)
    clock = _clock_callback(learning_starts + warmup, budget_s)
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
        "cores": (clock.cpu_end - clock.cpu_start) / seconds,
        "learning_starts": learning_starts, "warmup": warmup, "budget_s": budget_s,
        "actor_params": actor_params, "critic_params": critic_params,
        "settings": _settings(model),
    }


def _version(peer):
    import importlib.metadata as md

    dist = {"sb3": ("stable-baselines3", "torch"), "sbx": ("sbx-rl", "jax")}[peer]
    return ", ".join(f"{d} {md.version(d)}" for d in dist)


def run_in_subprocess(peer, threads, steps, seed=0, timeout=900, extra=()):
    """Run one peer in a fresh interpreter; its JSON result, or ``{"error": ...}``.

    ``extra`` adds command-line options of this module (``--learning-starts``, ``--warmup``).
    """
    missing = missing_modules(peer)
    if missing:
        return {"peer": peer, "threads": threads, "missing": missing}
    try:
        proc = subprocess.run(peer_command(peer, threads, steps, seed, extra),
                              capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"peer": peer, "threads": threads, "error": f"timed out after {timeout} s"}
    return parse_result(peer, threads, proc.returncode, proc.stdout, proc.stderr)


def peer_command(peer, threads, steps, seed=0, extra=()):
    """The command line that times one peer in its own interpreter."""
    return [sys.executable, "-m", "teac_np.bench.peers", "--peer", peer, "--threads",
            str(threads), "--steps", str(steps), "--seed", str(seed), *extra]


def parse_result(peer, threads, returncode, stdout, stderr):
    """A timing child's result: its last JSON line, or ``{"error": ...}`` with its stderr."""
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if returncode != 0 or not lines:
        tail = " | ".join(stderr.strip().splitlines()[-3:])
        return {"peer": peer, "threads": threads, "error": f"exit {returncode}: {tail}"}
    return json.loads(lines[-1])


# --- the FLOP ceiling ------------------------------------------------------------


def _macs(sizes):
    """Multiply-accumulates of one row through an MLP with these layer widths."""
    return sum(i * o for i, o in zip(sizes[:-1], sizes[1:], strict=True))


def update_flops(obs_dim, act_dim, hidden, n, n_critics=2):
    """Matmul FLOPs of one update (2·rows·in·out a product), by the pass that runs them.

    Backward passes count only the products the update needs: d_W of every layer and d_x of
    every layer but the first (the input is data), except the critics' input-only pass of
    Eq. 13, which needs d_x down to the action columns of the first layer.
    """
    actor_sizes = (obs_dim, *hidden, 2 * act_dim)
    critic_sizes = (obs_dim + act_dim, *hidden, 1)
    actor, critic = _macs(actor_sizes), n_critics * _macs(critic_sizes)
    first_actor = actor_sizes[0] * actor_sizes[1]
    first_critic = n_critics * critic_sizes[0] * critic_sizes[1]
    return {
        "actor forward, 2N rows": 2 * (2 * n) * actor,
        "old actor forward, 2N rows": 2 * (2 * n) * actor,
        "actor backward d_W + d_x, N rows": 2 * n * (2 * actor - first_actor),
        "target critics forward, N rows": 2 * n * critic,
        "critics forward x2, N rows": 2 * 2 * n * critic,
        "critics backward d_W + d_x, N rows": 2 * n * (2 * critic - first_critic),
        "critics backward d_x to a only, N rows":
            2 * n * (critic - first_critic + n_critics * act_dim * hidden[0]),
    }


def matmul_gflops(rows=100, inner=256, cols=256, repeats=200, trials=5):
    """Best float32 rate of ``(rows, inner) @ (inner, cols)`` in GFLOP/s."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal((rows, inner)).astype(np.float32)
    w = rng.standard_normal((inner, cols)).astype(np.float32)
    out = np.empty((rows, cols), dtype=np.float32)
    best = np.inf
    for _ in range(trials):
        t0 = time.perf_counter()
        for _ in range(repeats):
            np.matmul(x, w, out=out)
        best = min(best, (time.perf_counter() - t0) / repeats)
    return 2.0 * rows * inner * cols / best / 1e9


def print_ceiling(results, obs_dim, act_dim, config):
    """Section 3 of ``teac-np bench``: FLOPs per update, the matmul rate, the ceiling."""
    flops = update_flops(obs_dim, act_dim, config.hidden, config.batch_size)
    total = sum(flops.values())
    print("\n3. FLOP ceiling (matmuls only, counted from the layer shapes; element-wise work "
          "not counted)")
    for label, value in flops.items():
        print(f"   {label:<40}{value / 1e6:>9.2f} MFLOP")
    print(f"   {'one update':<40}{total / 1e6:>9.2f} MFLOP")
    for res in results:
        rate = res["gflops"]
        ceiling = rate * 1e9 / total
        achieved = 1.0 / res["per_step"]["update"]
        print(f"   {res['threads']} thr: float32 100x256 @ 256x256 at {rate:.1f} GFLOP/s -> "
              f"ceiling {ceiling:.0f} updates/s; achieved {achieved:.0f} updates/s "
              f"({100 * achieved / ceiling:.0f}%), {res['steps_per_s']:.0f} env-steps/s "
              f"({100 * res['steps_per_s'] / ceiling:.0f}%)")



# --- peers in subprocesses and their report ----------------------------------------


LABELS = {"sb3": "Stable-Baselines3 SAC (PyTorch)", "sbx": "SBX SAC (JAX)"}


def print_peers(peers, teac_steps_per_s, teac_params, steps):
    """Section 5 of ``teac-np bench``: each peer's env-steps/s and teac-np's ratio to it.

    ``teac_steps_per_s`` maps thread counts to teac-np's rate; the ratio uses the same count.
    ``teac_params`` is teac-np's (actor, critics) parameter count, to confirm the networks;
    ``steps`` the timed steps asked for.
    """
    print("\n5. Peers at the same settings, one subprocess each; the clock starts after "
          "learning_starts + warm-up steps")
    print(f"   {'peer':<34}{'threads':>8}{'env-steps/s':>13}{'teac-np/peer':>14}"
          f"{'cores busy':>12}")
    for res in peers:
        label = f"   {LABELS[res['peer']]:<34}{res['threads']:>8}"
        if "missing" in res:
            print(f"{label}  not importable: {', '.join(res['missing'])}")
        if "error" in res:
            print(f"{label}  failed: {res['error']}")
        if "steps_per_s" not in res:
            continue
        ours = teac_steps_per_s.get(res["threads"])
        ratio = f"{ours / res['steps_per_s']:.2f}" if ours else "-"
        cores = f"{res['cores']:.2f}" if "cores" in res else "-"
        print(f"{label}{res['steps_per_s']:>13.1f}{ratio:>14}{cores:>12}")
    if any("missing" in r for r in peers):
        print(f"   to install the peers: {INSTALL_HINT}")
    for res in (r for r in peers if "steps_per_s" in r):
        settings = ", ".join(f"{k} {v}" for k, v in res["settings"].items())
        cut = f" (cut by the {res['budget_s']:.0f} s budget)" if res["timed_steps"] < steps else ""
        print(f"   {res['peer']} {res['threads']} thr: {res['version']}; {res['threading']}; "
              f"{res['timed_steps']} timed steps{cut} after {res['learning_starts']} + "
              f"{res['warmup']}\n     read back: {settings}; params actor {res['actor_params']}, "
              f"critics {res['critic_params']} (teac-np {teac_params[0]}, {teac_params[1]})")


def main(argv=None):
    parser = OneLineParser(prog="python -m teac_np.bench.peers",
                           description=__doc__.splitlines()[0])
    parser.add_argument("--peer", choices=sorted(PEERS), required=True)
    parser.add_argument("--threads", type=int_in(1, 2), default=1,
                        help="torch's (SB3) or XLA's (SBX) threads: 1 or 2")
    parser.add_argument("--steps", type=count_int, default=2000, help="timed environment steps")
    parser.add_argument("--learning-starts", type=int_in(0, LIMITS["learning_starts"]),
                        default=1000)
    parser.add_argument("--warmup", type=int_in(0, LIMITS["total_steps"]), default=300,
                        help="training steps after learning_starts before the clock starts")
    parser.add_argument("--seed", type=seed_int, default=0)
    parser.add_argument("--budget", type=seconds, default=120.0,
                        help="stop the timed part after this many seconds (default 120)")
    args = parser.parse_args(argv)
    missing = missing_modules(args.peer)
    if missing:
        print(json.dumps({"peer": args.peer, "threads": args.threads, "missing": missing}))
        return 2
    result = run_peer(args.peer, args.threads, args.steps, args.learning_starts, args.warmup,
                      args.seed, args.budget)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
