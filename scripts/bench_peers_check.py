"""Check in under a minute that the peers of ``teac-np bench`` do the same work per step.

Builds SB3 SAC and SBX SAC as the benchmark does, runs a few hundred steps, and compares the
settings read back from each model (batch, buffer, train_freq, gradient_steps, learned
temperature) and its parameter counts with teac-np's default agent on Hopper-v5. Exits 1 on a
mismatch, 2 when a peer is not installed (``pip install -e ".[bench]"``).

Usage: python scripts/bench_peers_check.py
"""

import sys

import numpy as np

from teac_np.bench import peers as bench_peers
from teac_np.cli_args import OneLineParser
from teac_np.core.agent import TEACAgent
from teac_np.training.config import make_config

HOPPER_DIMS = (11, 3)  # Hopper-v5: observation and action dimensions


def expected():
    """The settings and parameter counts every peer should match."""
    config = make_config()
    agent = TEACAgent(*HOPPER_DIMS, config, np.random.default_rng(0))
    settings = {"batch_size": config.batch_size, "buffer_size": config.buffer_size,
                "train_freq": 1, "gradient_steps": 1}
    return settings, agent.actor.flat.size, agent.critic.flat.size


def check(res, settings, actor, critic):
    """The mismatches of one peer's result, as readable lines."""
    problems = [f"{k}: {res['settings'].get(k)} != {v}" for k, v in settings.items()
                if res["settings"].get(k) != v]
    if res["settings"]["ent_coef"] not in ("auto", "EntropyCoef"):
        problems.append(f"temperature is not learned: {res['settings']['ent_coef']}")
    if (res["actor_params"], res["critic_params"]) != (actor, critic):
        problems.append(f"params {res['actor_params']}, {res['critic_params']} != {actor}, "
                        f"{critic}")
    return problems


def main(argv=None):
    OneLineParser(prog="python scripts/bench_peers_check.py",
                  description=__doc__.splitlines()[0]).parse_args(argv)
    settings, actor, critic = expected()
    status = 0
    for peer in bench_peers.PEERS:
        res = bench_peers.run_in_subprocess(peer, 1, 100, extra=("--learning-starts", "200",
                                                                 "--warmup", "20"))
        if "missing" in res or "error" in res:
            print(f"{peer}: {res.get('error') or 'not importable: ' + ', '.join(res['missing'])}")
            status = max(status, 2)
            continue
        problems = check(res, settings, actor, critic)
        print(f"{peer}: {'OK' if not problems else 'MISMATCH'} ({res['version']}, "
              f"{res['steps_per_s']:.0f} env-steps/s over {res['timed_steps']} steps)")
        for line in problems:
            print(f"   {line}")
        status = max(status, 1 if problems else 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
