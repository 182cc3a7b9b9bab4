"""Milliseconds per ``TEACAgent.update`` with 1 and 2 BLAS threads, and where they go.

    python scripts/profile_update.py [--updates 300] [--batch 100] [--hidden 256 256]

The agent runs Algorithm 1 as a sequence of phase methods (``TEACAgent._policies``,
``_critic_target``, ...). For the breakdown each phase method is wrapped, on this agent
instance only, by a timer; ``update`` itself is unchanged and still calls the optimisers'
``step``. Each timing is the median over updates (robust to other processes on the machine)
with the minimum beside it; per-thread CPU time is printed too, since wall time on a shared
machine also counts time spent waiting for a core. Inputs are random, float32, obs 11 and
act 3 (Hopper's sizes).
"""

from __future__ import annotations

import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from teac_np.cli_args import OneLineParser, int_in, seed_int, width_int
from teac_np.core.agent import TEACAgent
from teac_np.training.config import LIMITS, check_memory, make_config

PHASES = (
    ("_policies", "π_θ, π_θ̂ forward + sample + log-probs on [s; s']"),
    ("_critic_target", "critic target, Eq. 40-41"),
    ("_critic_step", "critic step (forward, backward, Adam, polyak), Eq. 42-43"),
    ("_actor_loss_grad", "actor loss + backward, Eq. 44-45 / 13"),
    ("_actor_step", "actor step (θ̂ ← θ, Adam), Eq. 46"),
    ("_duals", "duals + diagnostics, Eq. 47-49"),
)
OBS_DIM, ACT_DIM = 11, 3
MAX_UPDATES = 1_000_000  # timed updates per setting (three settings): more than a profile needs


def make_batches(rng, n, count):
    def one():
        return (rng.standard_normal((n, OBS_DIM)).astype(np.float32),
                rng.uniform(-1.0, 1.0, (n, ACT_DIM)).astype(np.float32),
                rng.standard_normal(n).astype(np.float32),
                rng.standard_normal((n, OBS_DIM)).astype(np.float32),
                (rng.random(n) < 0.05).astype(np.float32))

    return [one() for _ in range(count)]


def time_updates(agent, batches, updates):
    """Wall and thread-CPU seconds of each of ``updates`` calls (after a warm-up)."""
    for batch in batches[:20]:
        agent.update(batch)
    wall, cpu = np.empty(updates), np.empty(updates)
    for k in range(updates):
        batch = batches[k % len(batches)]
        t, c = time.perf_counter(), time.thread_time()
        agent.update(batch)
        wall[k], cpu[k] = time.perf_counter() - t, time.thread_time() - c
    return wall, cpu


def wrap_phases(agent):
    """Replace each phase method of ``agent`` by a timed call; returns the lists of laps."""
    laps = {name: [] for name, _ in PHASES}
    for name, _ in PHASES:
        inner = getattr(agent, name)

        def timed(*args, _inner=inner, _laps=laps[name]):
            t = time.perf_counter()
            out = _inner(*args)
            _laps.append(time.perf_counter() - t)
            return out

        setattr(agent, name, timed)
    return laps


def time_act(agent, rng, calls=2000):
    obs = rng.standard_normal((calls, OBS_DIM)).astype(np.float32)
    out = []
    for deterministic in (False, True):
        t = time.perf_counter()
        for o in obs:
            agent.act(o, deterministic)
        out.append((time.perf_counter() - t) / calls * 1e6)
    return out


def main(argv=None):
    parser = OneLineParser(prog="python scripts/profile_update.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int_in(1, MAX_UPDATES), default=300,
                        help=f"timed updates per setting (default 300; at most {MAX_UPDATES:,})")
    parser.add_argument("--batch", type=int_in(1, LIMITS["batch_size"]), default=100,
                        help="minibatch size (default 100; at most 100,000, as a config's)")
    parser.add_argument("--hidden", type=width_int, nargs="+", default=[256, 256],
                        help="hidden widths (default 256 256), as a config's hidden")
    parser.add_argument("--seed", type=seed_int, default=0)
    args = parser.parse_args(argv)
    try:
        config = make_config(hidden=tuple(args.hidden), batch_size=args.batch)
        check_memory(config, OBS_DIM, ACT_DIM, buffer=False)  # the agent's networks
    except ValueError as exc:  # more layers than a config takes, or than memory holds
        parser.error(str(exc))
    rng = np.random.default_rng(args.seed)
    batches = make_batches(rng, args.batch, 50)
    print(f"batch {args.batch}, hidden {tuple(args.hidden)}, float32, obs {OBS_DIM}, "
          f"act {ACT_DIM}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
    for threads in (1, 2):
        agent = TEACAgent(OBS_DIM, ACT_DIM, config, np.random.default_rng(args.seed))
        with threadpool_limits(threads):
            wall, cpu = time_updates(agent, batches, args.updates)
        print(f"{threads} BLAS thread(s): {np.median(wall) * 1e3:.3f} ms per update "
              f"(min {wall.min() * 1e3:.3f}, thread CPU {np.median(cpu) * 1e3:.3f})")
    agent = TEACAgent(OBS_DIM, ACT_DIM, config, np.random.default_rng(args.seed))
    laps = wrap_phases(agent)
    with threadpool_limits(1):
        wall, _ = time_updates(agent, batches, args.updates)
        act_us = time_act(agent, rng)
    print("phases, 1 BLAS thread (median / min, ms):")
    for name, label in PHASES:
        lap = np.array(laps[name][20:])
        print(f"  {label:<58} {np.median(lap) * 1e3:6.3f} / {lap.min() * 1e3:6.3f}")
    rest = np.median(wall) - sum(np.median(laps[name][20:]) for name, _ in PHASES)
    print(f"  {'(update overhead outside the phases)':<58} {rest * 1e3:6.3f}")
    print(f"act(): {act_us[0]:.1f} us sampled, {act_us[1]:.1f} us deterministic")


if __name__ == "__main__":
    main()
