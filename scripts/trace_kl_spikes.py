"""Replay a TEAC run (deterministic: same seed, same numbers) and print every update whose
KL estimate exceeds 0.1 or that moves α by more than 1e-3.

Usage: python scripts/trace_kl_spikes.py STEPS [SEED] > trace.log
This is how results/teac_seed0_kl_spikes.log was made (STEPS 30000, SEED 0).
"""
import sys
import tempfile

from teac_np.cli_args import OneLineParser, count_int, seed_int
from teac_np.training import loop as T
from teac_np.training.config import make_config


def trace(steps, seed):
    cfg = make_config("paper", seed=seed, total_steps=steps)
    trainer = T.Trainer(cfg, tempfile.mkdtemp(prefix="teac_trace_"))
    agent = trainer.agent
    update = agent.update

    def traced(batch, *args, **kwargs):
        alpha_before = agent.alpha
        info = update(batch, *args, **kwargs)
        if info["kl_estimate"] > 0.1 or abs(agent.alpha - alpha_before) > 1e-3:
            _, log_std, _ = agent.actor.forward(batch[0])
            print(f"t={trainer.t} upd={agent.n_updates} kl_est={info['kl_estimate']:.3g} "
                  f"kl_exact={info['kl_exact']:.3g} alpha {alpha_before:.4f}->{agent.alpha:.4f} "
                  f"minlogstd={log_std.min():.2f} entropy={info['entropy']:.2f} "
                  f"critic_loss={info['critic_loss']:.3g}", flush=True)
        return info

    agent.update = traced
    trainer.run(progress=False)


def main(argv=None):
    parser = OneLineParser(prog="python scripts/trace_kl_spikes.py",
                           description="replay a TEAC run and print its KL and α spikes")
    parser.add_argument("steps", type=count_int, metavar="STEPS",
                        help="environment steps to replay")
    parser.add_argument("seed", type=seed_int, nargs="?", default=0, metavar="SEED")
    args = parser.parse_args(argv)
    trace(args.steps, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
