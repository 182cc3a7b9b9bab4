"""``teac-np bench``: env-steps/s of TEAC at the paper's settings (Table 1: Hopper-v5, batch
100, hidden (256, 256), float32, one update per step), the time of each phase of Algorithm 1,
the matmul FLOP ceiling, the buffer's memory, SAC in SB3 (PyTorch) and SBX (JAX), and the
floor under a step's time (``bench_floor``).

Every number is measured in this run. Phases are timed inside the real ``TEACAgent.update``,
which runs Algorithm 1 as one method per phase: :func:`phase_clocks` puts a clock on each.
The sum of the phases is printed beside the measured update with the clocks and without.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from contextlib import contextmanager

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from teac_np.bench import floor as bench_floor
from teac_np.bench import peers as bench_peers
from teac_np.bench import ppo_speed as bench_ppo
from teac_np.cli_args import OneLineParser, count_int, int_in, seed_int
from teac_np.core.agent import TEACAgent
from teac_np.training.config import make_config
from teac_np.training.envs import ActionScaler
from teac_np.training.replay import ReplayBuffer

ENV_ID = "Hopper-v5"
FILL_STEPS = 1_000
WARMUP_STEPS = 100
PHASE_UPDATES = 200
PHASES = (  # (key, the TEACAgent.update method that runs the phase, label)
    ("policy", "_policies", "π_θ, π_θ̂ forward + log-probs on [s; s'] (for Eq. 41 and 45)"),
    ("target", "_critic_target", "critic target, Eq. 40-41"),
    ("critic", "_critic_step", "critic step + polyak, Eq. 42-43"),
    ("actor_loss", "_actor_loss_grad", "actor loss + backward, Eq. 44-45 / 13"),
    ("actor_step", "_actor_step", "actor step (θ̂ ← θ, Adam), Eq. 46"),
    ("duals", "_duals", "duals Eq. 47-49 + logged diagnostics"),
)


# --- the training loop being timed ----------------------------------------------------------


def make_setup(seed):
    """Hopper-v5, a TEAC agent at the default config, and a 1e6 buffer with random steps."""
    import gymnasium as gym

    config = make_config()
    env = gym.make(ENV_ID)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    rng = np.random.default_rng(seed)
    agent = TEACAgent(obs_dim, act_dim, config, rng)
    buffer = ReplayBuffer(obs_dim, act_dim, config.buffer_size, np.dtype(config.dtype))
    obs, _ = env.reset(seed=seed)
    scale = ActionScaler(env.action_space)
    for _ in range(FILL_STEPS):
        a = rng.uniform(-1.0, 1.0, act_dim)
        next_obs, r, terminated, truncated, _ = env.step(scale(a))
        buffer.add(obs, a, r, next_obs, terminated)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return env, agent, buffer, rng, obs


def time_loop(env, agent, buffer, rng, obs, steps, batch_size):
    """Seconds spent in each part of ``steps`` act -> env.step -> add -> sample -> update,
    in all (``total``), and of CPU time in all the process's threads (``cpu``)."""
    scale = ActionScaler(env.action_space)  # as the training loop maps actions
    parts = dict.fromkeys(("act", "env", "add", "sample", "update"), 0.0)
    clock = time.perf_counter
    t_begin, cpu_begin = clock(), time.process_time()
    for _ in range(steps):
        t0 = clock()
        a = agent.act(obs)
        t1 = clock()
        next_obs, r, terminated, truncated, _ = env.step(scale(a))
        t2 = clock()
        buffer.add(obs, a, r, next_obs, terminated)
        obs = env.reset()[0] if terminated or truncated else next_obs
        t3 = clock()
        batch = buffer.sample(batch_size, rng)
        t4 = clock()
        agent.update(batch)
        t5 = clock()
        for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            parts[key] += dt
    parts["total"] = clock() - t_begin
    parts["cpu"] = time.process_time() - cpu_begin  # all of this process's threads
    return parts, obs


# --- phase timing ----------------------------------------------------------------------------


def _clocked(run, totals, i):
    """``run`` with its wall time added to ``totals[i]`` on every call."""
    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = run(*args, **kwargs)
        totals[i] += time.perf_counter() - t0
        return out

    return timed


@contextmanager
def phase_clocks(agent, totals):
    """Time each phase method of ``agent.update`` (see :data:`PHASES`) into ``totals``."""
    for i, (_, method, _) in enumerate(PHASES):
        run = getattr(agent, method, None)
        if not callable(run):
            raise AttributeError(f"TEACAgent has no phase method {method}: update PHASES")
        setattr(agent, method, _clocked(run, totals, i))  # shadows the method on this agent
    try:
        yield
    finally:
        for _, method, _ in PHASES:
            delattr(agent, method)


def time_phases(agent, buffer, rng, updates, batch_size):
    """Mean seconds per phase, of the timed update as a whole, and of a bare update.

    Timed and bare updates alternate on fresh minibatches, so both see the same machine.
    """
    phases, timed, bare = np.zeros(len(PHASES)), 0.0, 0.0
    for _ in range(updates):
        batch = buffer.sample(batch_size, rng)
        with phase_clocks(agent, phases):
            t0 = time.perf_counter()
            agent.update(batch)
            timed += time.perf_counter() - t0
        batch = buffer.sample(batch_size, rng)
        t0 = time.perf_counter()
        agent.update(batch)
        bare += time.perf_counter() - t0
    per_phase = dict(zip((k for k, _, _ in PHASES), phases / updates, strict=True))
    return per_phase, timed / updates, bare / updates


# --- measuring and reporting -----------------------------------------------------------------


def measure_teac(threads, steps, seed, batch_size):
    """Throughput, per-part loop times, phase times and matmul rate at one BLAS thread count."""
    with threadpool_limits(limits=threads, user_api="blas"):
        env, agent, buffer, rng, obs = make_setup(seed)
        _, obs = time_loop(env, agent, buffer, rng, obs, WARMUP_STEPS, batch_size)
        parts, obs = time_loop(env, agent, buffer, rng, obs, steps, batch_size)
        phases, timed_s, bare_s = time_phases(agent, buffer, rng, PHASE_UPDATES, batch_size)
        gflops = bench_peers.matmul_gflops()
        per_step = {k: v / steps for k, v in parts.items()}
        rest = sum(per_step[k] for k in ("act", "env", "add", "sample"))
        floor = bench_floor.measure_floor(agent, buffer.sample(batch_size, rng), rest)
        env.close()
    moments = [arr for opt in (agent.critic_opt, agent.actor_opt) for arr in (opt.m, opt.v)]
    return {"threads": threads, "steps_per_s": steps / parts["total"], "per_step": per_step,
            "cores": parts["cpu"] / parts["total"],
            "dims": (agent.obs_dim, agent.act_dim),
            "params": (agent.actor.flat.size, agent.critic.flat.size),
            "phases": phases, "timed_update_s": timed_s, "bare_update_s": bare_s, "gflops": gflops,
            "floor": floor,
            "subnormal": (sum(_subnormal(arr) for arr in moments), sum(a.size for a in moments)),
            "n_updates": agent.n_updates}


def _subnormal(arr):
    """How many entries are subnormal floats (non-zero, below the smallest normal number)."""
    return int(np.count_nonzero((arr != 0) & (np.abs(arr) < np.finfo(arr.dtype).tiny)))


def print_header(config, steps):
    """What was measured, on what: versions, BLAS kernel, CPU, and the machine's load."""
    import gymnasium
    import mujoco

    blas = [f"{i['internal_api']} {i['version']} ({i.get('architecture', '?')})"
            for i in threadpool_info() if i["user_api"] == "blas"]
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo")
                if ln.startswith("model name")), platform.processor())
    print(f"teac-np bench: {ENV_ID} (gymnasium {gymnasium.__version__}, MuJoCo "
          f"{mujoco.__version__}), batch {config.batch_size}, hidden {config.hidden}, "
          f"{config.dtype}, variant {config.variant}")
    print(f"numpy {np.__version__}, BLAS {', '.join(blas) or 'unknown'}, CPU {cpu}")
    print(f"loop: {FILL_STEPS} random steps into a {config.buffer_size:.0e} buffer, "
          f"{WARMUP_STEPS} untimed steps, then {steps} timed steps of act -> env.step -> add "
          "-> sample -> update")
    load = os.getloadavg()
    note = "" if load[0] < 0.5 else " (the cores were busy: while they are, every number is low)"
    print(f"load average before start (1, 5, 15 min): {load[0]:.2f}, {load[1]:.2f}, "
          f"{load[2]:.2f}{note}")


def print_throughput(results):
    print("\n1. Throughput, one gradient update per environment step")
    print(f"   {'BLAS threads':<14}{'env-steps/s':>12}{'ms/step':>10}{'update ms':>11}"
          f"{'cores busy':>12}")
    for res in results:
        ps = res["per_step"]
        print(f"   {res['threads']:<14}{res['steps_per_s']:>12.1f}{1e3 * ps['total']:>10.2f}"
              f"{1e3 * ps['update']:>11.2f}{res['cores']:>12.2f}")
    print("   (cores busy: CPU seconds of all the process's threads per wall second)")
    if len(results) > 1:
        fast, slow = sorted(results, key=lambda r: -r["steps_per_s"])[:2]
        ratio = fast["steps_per_s"] / slow["steps_per_s"]
        print(f"   faster: {fast['threads']} BLAS thread(s), by {ratio:.2f}x")


def print_phases(results):
    print(f"\n2. Time per step by phase, ms (mean over {PHASE_UPDATES} agent.update calls with "
          "a clock on each phase\n   method, interleaved with as many bare calls)")
    print(f"   {'phase':<64}" + "".join(f"{str(r['threads']) + ' thr':>9}" for r in results))

    def row(label, values):
        print(f"   {label:<64}" + "".join(f"{1e3 * v:>9.3f}" for v in values))

    for key, _, label in PHASES:
        row(label, [r["phases"][key] for r in results])
    row("sum of the phases", [sum(r["phases"].values()) for r in results])
    row("agent.update with the phase clocks, measured", [r["timed_update_s"] for r in results])
    row("agent.update, bare, interleaved with those", [r["bare_update_s"] for r in results])
    row("agent.update in the throughput loop (section 1)", [r["per_step"]["update"]
                                                            for r in results])
    for key, label in (("env", "env.step (MuJoCo)"), ("act", "agent.act (1 row)"),
                       ("add", "buffer.add (+ reset at episode end)"),
                       ("sample", "buffer.sample(100)")):
        row(label, [r["per_step"][key] for r in results])
    row("whole step in the throughput loop", [r["per_step"]["total"] for r in results])
    for r in results:
        count, size = r["subnormal"]
        print(f"   {r['threads']} thr: after {r['n_updates']} updates, {count} of {size} entries "
              "of Adam's m and v are subnormal floats (slow arithmetic: see the Adam steps)")


def print_memory(obs_dim, act_dim, config):
    buf = ReplayBuffer(obs_dim, act_dim, config.buffer_size, np.dtype(config.dtype))
    fields = ", ".join(f"{f} {getattr(buf, f).nbytes / 1e6:.0f}" for f in buf.FIELDS)
    print(f"\n4. Memory: a full {config.buffer_size:.0e} {ENV_ID} replay buffer ({config.dtype}) "
          f"= {buf.nbytes / 1e6:.1f} MB ({fields} MB)")


def run_bench(args):
    """Measure and print sections 1-6 and PPO's line (``--concurrent N`` is
    ``bench.concurrent.run``; ``--ppo-only`` the PPO line alone)."""
    if getattr(args, "ppo_only", False):
        bench_ppo.print_ppo(args.ppo_rollouts, args.seed)
        return 0
    config = make_config()
    threads = {"1": [1], "2": [2], "both": [1, 2]}[str(args.threads)]
    print_header(config, args.steps)
    results = [measure_teac(t, args.steps, args.seed, config.batch_size) for t in threads]
    obs_dim, act_dim = results[0]["dims"]
    print_throughput(results)
    print_phases(results)
    bench_peers.print_ceiling(results, obs_dim, act_dim, config)
    print_memory(obs_dim, act_dim, config)
    if args.peers:
        peers = [bench_peers.run_in_subprocess(p, t, args.steps, args.seed)
                 for p in ("sb3", "sbx") for t in threads]
        bench_peers.print_peers(peers, {r["threads"]: r["steps_per_s"] for r in results},
                                results[0]["params"], args.steps)
    else:
        peers = []
        print("\n5. Peers: skipped (--no-peers)")
    bench_floor.print_floor(results, peers)
    if args.ppo:
        bench_ppo.print_ppo(args.ppo_rollouts, args.seed)
    print("\nload average at the end (1, 5, 15 min): "
          + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


def add_arguments(parser):
    """The ``teac-np bench`` options, on any argparse parser."""
    parser.add_argument("--steps", type=count_int, default=2000,
                        help="timed environment steps per measurement (default 2000; at most "
                        "10^12, as a run's total_steps)")
    parser.add_argument("--threads", choices=("1", "2", "both"), default="both",
                        help="BLAS threads (torch threads for SB3, XLA threads for SBX)")
    parser.add_argument("--peers", action=argparse.BooleanOptionalAction, default=True,
                        help="also time SB3 SAC and SBX SAC in subprocesses")
    parser.add_argument("--seed", type=seed_int, default=0, help="seed (0 .. 2^32 - 1)")
    ppo = parser.add_mutually_exclusive_group()  # --ppo-only --no-ppo would time PPO
    ppo.add_argument("--ppo", action=argparse.BooleanOptionalAction, default=True,
                     help="also time our PPO against SB3's PPO (Hopper-v5, 2,048-step "
                     "rollouts and their updates)")
    ppo.add_argument("--ppo-only", action="store_true", help="time only the PPO line")
    parser.add_argument("--ppo-rollouts", type=bench_ppo.rollouts_int, default=2,
                        help="timed PPO rollouts of 2,048 steps per side (default 2; at most "
                        "10^12 steps in all, as a run's total_steps)")
    parser.add_argument("--concurrent", type=int_in(1, os.cpu_count() or 1), default=None,
                        metavar="N", help="instead: N teac-np loops at once, then N of each "
                        "peer at once (one thread each): aggregate and per-process "
                        "env-steps/s; N is at most the machine's cores, since more one-thread "
                        "processes than cores would time their sharing of the cores")
    return parser


def main(argv=None):
    """Entry point; a leading ``--`` (``teac-np bench -- --no-peers``) is ignored."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:
        argv = argv[1:]
    parser = OneLineParser(prog="teac-np bench", description="Speed of teac-np "
                           "by phase, against its FLOP ceiling and SB3/SBX SAC.")
    args = add_arguments(parser).parse_args(argv)
    if args.concurrent is not None:
        parser.error("--concurrent: run teac-np bench --concurrent N")
    return run_bench(args)


if __name__ == "__main__":
    sys.exit(main())
