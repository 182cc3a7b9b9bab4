"""Replay a run (deterministic: same seed, same numbers) and record, for every update, the
terms of Eq. 41's critic target and what follows them.

    python scripts/trace_target_terms.py OUT.npz SEED STEPS [--flag value ...]
    python scripts/trace_target_terms.py export TRACE.npz PREFIX FIRST LAST

``export`` writes ``PREFIX_spike.csv`` (every update from FIRST to LAST) and
``PREFIX_blocks.csv`` (each block of 50 updates: the largest of the ``_max`` columns, the
critic loss and its gradient norm, the smallest of the ``_min`` columns, the mean of the
rest); ``results/divergence_candidates/trace_paper_seed0_*.csv`` are ``export … 24380
24460`` of a replay of seed 0 to step 25,500.

A trace is an uncompressed ``.npz`` (:func:`write_trace`): ``table`` (one float64 row per
update, one column per name of ``COLUMNS``), ``columns`` (those names as one text), ``ended``
and ``config`` (text). ``export`` reads it as untrusted (``checkpoint.read_arrays``): a file
that is not such a trace is one line naming it.

Extra flags are ``teac-np train`` config fields (``--target-kl exact``). Per update it
records the batch statistics of r, Q_tar, −(α+β) log π_θ(a'|s'), +α log π_θ̂(a'|s'), the
per-sample log-ratio log π_θ(a'|s') − log π_θ̂(a'|s') (its largest value and largest
magnitude), the exact KL at each s' (mean and largest), y, the critic loss, the norm of
the critic's gradient and the actor's log-std on the s rows. A run that ends on a NaN is
recorded up to that update. The functions are observed by wrapping the ones the agent
calls (``losses.critic_target``, ``distributions.sample``,
``distributions.log_prob_from_u``, the critic's Adam step); the numbers are not changed.
"""

from __future__ import annotations

import csv
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from teac_np.cli import _config_from_args, build_parser
from teac_np.cli_args import OneLineParser, count_int, int_in, seed_int
from teac_np.core import distributions as dist
from teac_np.core import losses
from teac_np.training.checkpoint import check_range, read_arrays
from teac_np.training.config import LIMITS
from teac_np.training.loop import Trainer, TrainingError

UPDATE_MAX = LIMITS["total_steps"] * LIMITS["updates_per_step"]  # a run's most updates
update_int = int_in(0, UPDATE_MAX)
COLUMNS = ("step", "update", "alpha", "beta", "r_mean", "qtar_mean", "qtar_min",
           "ent_term_mean", "ent_term_min", "old_term_mean", "old_term_max", "logratio_mean",
           "logratio_max", "logratio_absmax", "kl_s2_mean", "kl_s2_max", "y_mean", "y_min",
           "critic_loss", "critic_grad_norm", "logstd_min", "logstd_mean", "kl_exact")


def trace(config, out_dir):
    trainer = Trainer(config, out_dir)
    agent, rows, stash = trainer.agent, [], {}
    sample, log_prob_from_u = dist.sample, dist.log_prob_from_u
    critic_target, exact_target = losses.critic_target, losses.critic_target_exact_kl

    def sample_spy(mu, log_std, xi, *rest):  # rest: squash, eps
        out = sample(mu, log_std, xi, *rest)
        if "mu" not in stash:  # the update's first call: π_θ on [s; s']
            stash.update(mu=mu, log_std=log_std, logp=out[2])
        return out

    def old_spy(u, mu, log_std, *rest):  # rest: squash, eps
        # dist.sample calls this too (with π_θ); π_θ̂'s call is the update's last before Eq. 41
        out = log_prob_from_u(u, mu, log_std, *rest)
        stash.update(mu_old=mu, log_std_old=log_std, logp_old=out)
        return out

    def record(r, q_targ, alpha, beta, y):
        n = r.shape[0]
        logp, logp_old = stash["logp"][n:], stash["logp_old"][n:]
        ratio = (logp - logp_old).astype(np.float64)
        kl = dist.gaussian_kl(stash["mu"][n:], stash["log_std"][n:], stash["mu_old"][n:],
                              stash["log_std_old"][n:])
        ent, old = -(alpha + beta) * logp, alpha * logp_old
        stash["row"] = [r.mean(), q_targ.mean(), q_targ.min(), ent.mean(), ent.min(),
                        old.mean(), old.max(), ratio.mean(), ratio.max(), np.abs(ratio).max(),
                        kl.mean(), kl.max(), y.mean(), y.min()]

    def target_spy(r, done, q_targ, logp, logp_old, alpha, beta, gamma):
        y, grads = critic_target(r, done, q_targ, logp, logp_old, alpha, beta, gamma)
        record(r, q_targ, alpha, beta, y)
        return y, grads

    def exact_target_spy(r, done, q_targ, logp, kl, alpha, beta, gamma):
        y, grads = exact_target(r, done, q_targ, logp, kl, alpha, beta, gamma)
        record(r, q_targ, alpha, beta, y)
        return y, grads

    critic_step = agent.critic_opt.step

    def critic_step_spy(grad):
        stash["grad_norm"] = float(np.linalg.norm(grad.astype(np.float64)))
        return critic_step(grad)

    update = agent.update

    def update_spy(batch, *args, **kwargs):
        stash.clear()
        alpha, beta = agent.alpha, agent.beta
        info = update(batch, *args, **kwargs)
        ls = stash["log_std"][: batch[0].shape[0]]
        rows.append([trainer.t, agent.n_updates, alpha, beta, *stash["row"],
                     info["critic_loss"], stash["grad_norm"], ls.min(), ls.mean(),
                     info["kl_exact"]])
        return info

    dist.sample, dist.log_prob_from_u = sample_spy, old_spy
    losses.critic_target, losses.critic_target_exact_kl = target_spy, exact_target_spy
    agent.critic_opt.step, agent.update = critic_step_spy, update_spy
    try:
        trainer.run(progress=False)
        ended = "finished"
    except TrainingError as exc:
        ended = str(exc)
    finally:
        dist.sample, dist.log_prob_from_u = sample, log_prob_from_u
        losses.critic_target, losses.critic_target_exact_kl = critic_target, exact_target
    return np.array(rows, dtype=np.float64).reshape(-1, len(COLUMNS)), ended  # (updates, 23)


def write_trace(out, table, ended, config):
    """Write a trace to ``out`` (``numpy.savez``'s, uncompressed, so that
    ``checkpoint.read_arrays`` reads it): ``table`` as it is, ``COLUMNS`` joined by spaces,
    ``ended`` and ``config`` as text."""
    np.savez(out, table=table, columns=np.array(" ".join(COLUMNS)), ended=np.array(ended),
             config=np.array(config))


def _column_difference(names):
    if len(names) != len(COLUMNS):
        return f"{len(names)} names, this script has {len(COLUMNS)}"
    i = next(i for i, (a, b) in enumerate(zip(names, COLUMNS, strict=True)) if a != b)
    return f"column {i} is {names[i][:40]!r}, this script's is {COLUMNS[i]!r}"


def read_trace(path):
    """The table of the trace at ``path``, ``(updates, len(COLUMNS))`` float64, or a
    ValueError naming the file and what is wrong: not a trace :func:`write_trace` wrote, or
    columns other than ``COLUMNS``, or a step or update count that is not a whole number in
    range (the other columns may hold NaN: a run that ended on one)."""
    arrays = read_arrays(path, what="trace file")
    for key in ("table", "columns"):
        if key not in arrays:
            raise ValueError(f"{path} has no {key} (a trace holds table, columns, ended and "
                             "config)")
    columns, table = arrays["columns"], arrays["table"]
    if columns.dtype.kind != "U" or columns.ndim != 0:
        raise ValueError(f"{path}: columns is {columns.dtype} {columns.shape}, not a text")
    names = str(columns).split()
    if names != list(COLUMNS):
        raise ValueError(f"{path}: its columns are not this script's ({_column_difference(names)}"
                         "); a trace of another version of it")
    if table.dtype != np.float64 or table.shape[1:] != (len(COLUMNS),):
        raise ValueError(f"{path}: table is {table.dtype} {table.shape}, expected float64 "
                         f"(updates, {len(COLUMNS)})")
    for name, high in (("step", LIMITS["total_steps"]), ("update", UPDATE_MAX)):
        check_range(table[:, COLUMNS.index(name)], f"table's {name}", path, 0, high,
                    integral=True)
    return table


def _write_csv(path, table):
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(COLUMNS)
        for row in table:
            writer.writerow([int(v) if c in ("step", "update") else f"{v:.6g}"
                             for c, v in zip(COLUMNS, row, strict=True)])


def export(trace_path, prefix, first, last, block=50):
    """Write ``PREFIX_spike.csv`` and ``PREFIX_blocks.csv`` (the module's docstring) from the
    trace at ``trace_path``; a ValueError (:func:`read_trace`) or an OSError (a CSV) if not."""
    table = read_trace(trace_path)
    update = table[:, COLUMNS.index("update")]
    _write_csv(f"{prefix}_spike.csv", table[(update >= first) & (update <= last)])
    rows = []
    for start in range(0, len(table) - block + 1, block):
        chunk, row = table[start:start + block], []
        for i, name in enumerate(COLUMNS):
            if name in ("step", "update"):
                row.append(chunk[-1, i])
            elif name.endswith("_min"):
                row.append(chunk[:, i].min())
            elif name.endswith(("_max", "absmax")) or name in ("critic_loss", "critic_grad_norm",
                                                                "kl_exact"):
                row.append(chunk[:, i].max())
            else:
                row.append(chunk[:, i].mean())
        rows.append(row)
    _write_csv(f"{prefix}_blocks.csv", rows)


PROG = "python scripts/trace_target_terms.py"


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["export"]:
        parser = OneLineParser(prog=f"{PROG} export", description="a trace's updates as CSV")
        parser.add_argument("trace_path", metavar="TRACE.npz")
        parser.add_argument("prefix", metavar="PREFIX")
        parser.add_argument("first", type=update_int, metavar="FIRST",
                            help="first update exported")
        parser.add_argument("last", type=update_int, metavar="LAST", help="last update exported")
        args = parser.parse_args(argv[1:])
        if args.last < args.first:
            parser.error(f"argument LAST: must be at least FIRST ({args.first:,}), got "
                         f"{args.last:,}")
        try:
            return export(args.trace_path, args.prefix, args.first, args.last)
        except ValueError as exc:  # the trace (read_trace's one line)
            parser.error(str(exc))
        except OSError as exc:  # a CSV
            parser.error(f"{exc.filename}: cannot write it ({exc.strerror})")
    parser = OneLineParser(prog=PROG, description="replay a run, recording Eq. 41's terms; "
                           "flags after STEPS are teac-np train's (--target-kl exact)")
    parser.add_argument("out", metavar="OUT.npz")
    parser.add_argument("seed", type=seed_int, metavar="SEED")
    parser.add_argument("steps", type=count_int, metavar="STEPS")
    args, flags = parser.parse_known_args(argv)  # flags: teac-np train's (--target-kl exact)
    teac_np = build_parser()
    train = next(a for a in teac_np._actions if a.dest == "command").choices["train"]
    teac_np.prog = train.prog = PROG  # an unknown or bad train flag is this script's error
    try:
        config = _config_from_args(teac_np.parse_args(["train", "--out", "unused", "--seed",
                                                       str(args.seed), "--steps",
                                                       str(args.steps), *flags]))
    except ValueError as exc:  # a config field train's flags took but a config refuses
        parser.error(str(exc))
    out = Path(args.out)  # refused before a replay of minutes, not after it
    if out.is_dir() or not out.parent.is_dir() or not os.access(out.parent, os.W_OK):
        parser.error(f"{out}: cannot write it (it is a directory, or {out.parent} is not a "
                     "writable directory)")
    table, ended = trace(config, tempfile.mkdtemp(prefix="teac_trace_"))
    try:
        write_trace(args.out, table, ended, str(config.to_dict()))
    except OSError as exc:
        parser.error(f"{exc.filename or args.out}: cannot write it ({exc.strerror})")
    print(f"{args.out}: {len(table)} updates; {ended}")


if __name__ == "__main__":
    sys.exit(main())
