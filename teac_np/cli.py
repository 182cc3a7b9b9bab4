"""The ``teac-np`` command line: train, sweep, eval, plot, summarize, binds, bench,
gradcheck.

Every field of :class:`teac_np.training.config.TEACConfig` is a ``train`` flag, with the field's
docstring as its help and its default shown; flags left out take the variant's preset or
the documented default. ``train --algo ppo`` trains PPO instead: its flags are the fields
of :class:`teac_np.training.ppo_config.PPOConfig`, built the same way (``teac-np train --algo
ppo --help`` lists them). ``--resume``, ``eval``, ``sweep``, ``plot`` and ``summarize`` read
the algorithm from the run's files.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing

from teac_np import __version__
from teac_np.cli_args import OneLineParser, episodes_int, int_in, seed_int, width_int
from teac_np.training.config import VARIANTS, TEACConfig, field_docs, make_config
from teac_np.training.ppo_config import PPO_VARIANTS, PPOConfig, algo_of, make_ppo_config
from teac_np.training.progress import EXIT_STOPPED

DESCRIPTION = ("Trust Entropy Actor-Critic (TEAC) in NumPy: train an agent, run sweeps of "
               "runs, evaluate a checkpoint, plot and summarize runs, time the update, check "
               "every gradient.")

# Short names for the most used fields (the long, field-named flag works too).
ALIASES = {"total_steps": ["--steps"]}


# Per algorithm: its config class, its variants and the maker of a config from a variant.
ALGOS = {"teac": (TEACConfig, VARIANTS, make_config),
         "ppo": (PPOConfig, PPO_VARIANTS, make_ppo_config)}
NOT_FLAGS = ("variant", "algo")  # --variant and --algo are the train command's own flags


def _default_text(name, presets, base):
    """'(default: V)', V being the ``base`` variant's value (a run without --variant),
    followed by the variants whose preset sets another value."""
    values = {variant: getattr(config, name) for variant, config in presets.items()}
    others = {}
    for variant, value in values.items():
        if value != values[base]:
            others.setdefault(value, []).append(variant)
    rest = "".join(f"; {', '.join(names)}: {value}" for value, names in others.items())
    return f"(default: {values[base]}{rest})"


def _algo_in(argv):
    """The value of ``--algo`` in a train command line; without it, the algorithm recorded
    in the ``--resume`` directory's config.json; else ``teac``."""
    argv = list(argv or [])
    for i, word in enumerate(argv):
        if word == "--algo" and i + 1 < len(argv):
            return argv[i + 1]
        if word.startswith("--algo="):
            return word.split("=", 1)[1]
    if argv[:1] == ["train"] and "--resume" in argv[:-1]:
        return _run_algo(argv[argv.index("--resume") + 1])
    return "teac"


def _add_config_flags(parser, algo="teac"):
    cls, variants, make = ALGOS.get(algo, ALGOS["teac"])
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    presets = {variant: make(variant) for variant in variants}
    for f in dataclasses.fields(cls):
        if f.name in NOT_FLAGS:
            continue
        flag = "--" + f.name.replace("_", "-")
        names = [flag, *ALIASES.get(f.name, [])]
        help_text = f"{docs.get(f.name, '')} {_default_text(f.name, presets, variants[0])}"
        hint = hints[f.name]
        if hint is bool:
            parser.add_argument(*names, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=None, help=help_text)
        elif f.name == "hidden":
            parser.add_argument(*names, dest=f.name, type=width_int, nargs="+", default=None,
                                metavar="WIDTH", help=help_text)
        else:
            kinds = [t for t in typing.get_args(hint) if t is not type(None)] or [hint]
            kind = {int: int, float: float, str: str}[kinds[0]]
            parser.add_argument(*names, dest=f.name, type=kind, default=None, help=help_text)


def add_name_argument(parser):
    """``--name GROUP NAME``, repeatable: label a group by its configuration's stable name."""
    parser.add_argument("--name", nargs=2, action="append", metavar=("GROUP", "NAME"),
                        default=None, help="label the group GROUP (e.g. 'variant=teac, "
                        "log_std_min=-20.0') by NAME, its configuration's stable name "
                        "(e.g. teac-dual-adam); repeatable")


def group_names(pairs):
    """The ``{group: name}`` map of the ``--name`` flags; a group named twice is an error."""
    names = {}
    for group, name in pairs or ():
        if group in names:
            raise ValueError(f"--name {group!r}: named twice ({names[group]!r} and {name!r})")
        names[group] = name
    return names or None


def build_parser(argv=None):
    """The parser; ``argv`` (the command line to parse) only decides which algorithm's
    config flags ``train`` takes (``--algo ppo``: PPO's)."""
    from teac_np.bench.speed import add_arguments
    from teac_np.training.sweep_spec import MAX_RUNS

    algo = _algo_in(argv)

    parser = OneLineParser(prog="teac-np", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"teac-np {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train an agent (or --resume a run)")
    train.add_argument("--out", help="run directory (config.json, progress.csv, checkpoint.npz)")
    train.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    train.add_argument("--algo", choices=tuple(ALGOS), default=None,
                       help="teac (the default) or ppo (PPO-clip; teac-np train --algo ppo "
                       "--help lists its flags)")
    if algo == "ppo":
        train.add_argument("--variant", choices=PPO_VARIANTS, default=None,
                           help="ppo (the default: the 37 details' MuJoCo set) or ppo-sb3 "
                           "(Stable-Baselines3's value loss and learning-rate timing)")
    else:
        train.add_argument("--variant", choices=VARIANTS, default=None,
                           help="teac (the default), paper (as written), sac (α ≡ 0), "
                           "trust-region (β ≡ 0), published-code")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--progress", choices=("bar", "lines", "none"), default=None,
                       help="bar (default), lines (a 'progress step=…' line every 1,000 "
                       "steps, for scripts) or none")
    _add_config_flags(train, algo)

    ev = sub.add_parser("eval", help="evaluate a checkpoint with the deterministic policy")
    ev.add_argument("checkpoint")
    ev.add_argument("--episodes", type=episodes_int, default=10,
                    help="deterministic episodes (default 10; at most 100,000, as a config's "
                    "eval_episodes)")
    ev.add_argument("--env", help="environment id, only to confirm one naming a module "
                    "(module:Env-v0); it must match the recorded id")
    ev.add_argument("--seed", type=seed_int, default=12345,
                    help="seed of the evaluation environment (0 .. 2^32 - 1)")
    ev.add_argument("--video", metavar="PATH", help="record the first episode (.mp4 or .gif)")

    plot = sub.add_parser("plot", help="learning curves (Figure 1 style) and diagnostics")
    plot.add_argument("runs", nargs="+", metavar="RUN_DIR")
    plot.add_argument("--out", required=True, metavar="FIG.png")
    plot.add_argument("--by", nargs="+", metavar="FIELD", default=None,
                      help="group runs by these swept values or config fields (e.g. tau)")
    add_name_argument(plot)
    plot.add_argument("--diagnostics-out", metavar="DIAG.png",
                      help="diagnostics figure (default: FIG_diagnostics.png)")

    bench = sub.add_parser("bench", help="speed benchmark (env-steps/s, phases, peers)")
    add_arguments(bench)

    sweep = sub.add_parser("sweep", help="run every run of a TOML spec (resumable)")
    sweep.add_argument("spec", metavar="SPEC.toml")
    sweep.add_argument("--out", required=True, metavar="DIR", help="the sweep's directory")
    sweep.add_argument("--workers", type=int_in(1, MAX_RUNS), default=None,
                       help="train processes at once (local backend; default: the cores; at "
                       f"most {MAX_RUNS:,}, the most runs a spec may have)")
    sweep.add_argument("--backend", choices=("local", "ray"), default="local")
    sweep.add_argument("--address", default=None,
                       help="Ray cluster address (default: a local Ray on this machine)")
    sweep.add_argument("--retry-failed", action="store_true",
                       help="start failed runs again (they are skipped otherwise)")

    summ = sub.add_parser("summarize", help="the results table (Markdown) of runs or sweeps")
    summ.add_argument("runs", nargs="+", metavar="DIR", help="run directories or sweeps")
    summ.add_argument("--by", nargs="+", metavar="FIELD", default=None,
                      help="group runs by these swept values or config fields")
    add_name_argument(summ)
    summ.add_argument("--versus", metavar="GROUP", default=None,
                      help="compare every group's mean score (over the --window) with this "
                      "group's (Welch's 95%% t interval of the difference, P(better)), e.g. "
                      "'variant=sac', or its --name")
    summ.add_argument("--window", nargs=2, metavar=("START", "END"), default=None,
                      help="score each run by the mean of its evaluations from START to END "
                      "steps, e.g. 900000 1e6 (default: 80000 100000)")
    summ.add_argument("--marks", nargs="+", metavar="STEP", default=None,
                      help="the return columns: the last evaluation at or before each STEP, "
                      "e.g. 100000 1e6 (default: 50000 100000)")

    binds = sub.add_parser("binds", help="does the trust region bind? (Markdown table)")
    binds.add_argument("runs", nargs="+", metavar="DIR", help="run directories or sweeps")
    binds.add_argument("--by", nargs="+", metavar="FIELD", default=None,
                       help="group runs by these swept values or config fields (e.g. tau)")
    add_name_argument(binds)
    binds.add_argument("--plot", metavar="FIG.png", help="also draw the figure")

    sub.add_parser("gradcheck", help="print the gradient-check report")
    return parser


def _config_from_args(args):
    cls, variants, make = ALGOS[getattr(args, "algo", None) or "teac"]
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)
                 if f.name not in NOT_FLAGS and getattr(args, f.name, None) is not None}
    return make(args.variant or variants[0], **overrides)


def _run_algo(run_dir):
    """The algorithm recorded in a run directory's config.json (teac when unreadable: the
    TEAC resume then reports what is wrong with the file)."""
    from pathlib import Path

    from teac_np.training.checkpoint_checks import parse_json

    try:
        return algo_of(parse_json((Path(run_dir) / "config.json").read_bytes()).get("config"))
    except (OSError, ValueError, AttributeError):
        return "teac"


def cmd_train(args):
    from teac_np.training import loop as training

    if args.resume:
        algo = _run_algo(args.resume)
        if args.algo and args.algo != algo:
            raise ValueError(f"--algo {args.algo}: {args.resume} holds a {algo} run")
        cls = ALGOS[algo][0]
        given = [f.name for f in dataclasses.fields(cls) if f.name not in (*NOT_FLAGS,
                 "total_steps", "env") and getattr(args, f.name, None) is not None]
        if given or args.variant:
            raise ValueError("--resume continues a run with its saved config; only --steps "
                             f"may change (got {', '.join(given or ['--variant'])})")
        if args.out:
            raise ValueError(f"--resume continues the run in its own directory "
                             f"({args.resume}); --out {args.out} cannot be given with it")
        if algo == "ppo":
            from teac_np.ppo.trainer import resume

            trainer = resume(args.resume, args.total_steps, args.env)
        else:
            trainer = training.resume(args.resume, args.total_steps, args.env)
    else:
        if not args.out:
            raise ValueError("train needs --out RUN_DIR (or --resume RUN_DIR)")
        config = _config_from_args(args)
        if args.algo == "ppo":
            from teac_np.ppo.trainer import train as train_ppo

            return _report_run(train_ppo(config, args.out, progress=_progress(args)))
        return _report_run(training.train(config, args.out, progress=_progress(args)))
    return _report_run(trainer.run(progress=_progress(args)))


def _progress(args):
    """The Trainer's progress argument: True (bar), "lines" or False."""
    choice = args.progress or ("none" if args.no_progress else "bar")
    return {"bar": True, "lines": "lines", "none": False}[choice]


def _report_run(trainer):
    """One closing line; exit 0 when the run reached its steps, 130 when it was stopped."""
    print(f"stopped at step {trainer.t} of {trainer.config.total_steps}; "
          f"last evaluation return {trainer.last_eval:.1f}; run in {trainer.out}")
    return 0 if trainer.t >= trainer.config.total_steps else EXIT_STOPPED


def cmd_eval(args):
    from teac_np.training.checkpoint import read_meta
    from teac_np.training.evaluate import evaluate_checkpoint

    if read_meta(args.checkpoint).get("algo") == "ppo":
        from teac_np.ppo.evaluate import evaluate_checkpoint
    mean, std, returns, note = evaluate_checkpoint(args.checkpoint, args.episodes, args.seed,
                                                   args.video, args.env)
    print(f"return over {len(returns)} episodes: mean {mean:.1f}, std {std:.1f}")
    if note:
        print(note)
    return 0


def cmd_plot(args):
    from teac_np.analysis.plotting import plot_runs
    from teac_np.analysis.runs import find_runs

    curve, diag = plot_runs(find_runs(args.runs), args.out, args.diagnostics_out, args.by,
                            group_names(args.name))
    print(f"wrote {curve} and {diag}")
    return 0


def cmd_bench(args):
    if args.concurrent is not None:  # N loops at once (bench/concurrent.py)
        from teac_np.bench import concurrent

        return concurrent.run(args.concurrent, args.steps, args.seed, args.peers)
    from teac_np.bench import speed as bench

    return bench.run_bench(args)


def cmd_sweep(args):
    from teac_np.training.sweep import run_sweep

    counts = run_sweep(args.spec, args.out, args.workers, args.backend, args.address,
                       args.retry_failed)
    total = sum(counts.values())
    print(f"sweep {args.out}: {counts['finished']} of {total} runs finished, "
          f"{counts['stopped'] + counts['pending'] + counts['running']} to resume, "
          f"{counts['failed']} failed")
    if counts["failed"]:
        return 2
    return 0 if counts["finished"] == total else EXIT_STOPPED


def cmd_summarize(args):
    from teac_np.analysis.summarize import summarize

    print(summarize(args.runs, args.by, args.versus, args.window, args.marks,
                    group_names(args.name)))
    return 0


def cmd_binds(args):
    from teac_np.analysis.binds import binds, plot_binds

    names = group_names(args.name)
    table = binds(args.runs, args.by, names)  # every input is read and checked first
    if args.plot:
        plot_binds(args.runs, args.plot, args.by, names)
    print(table)
    return 0


def cmd_gradcheck(args):
    from teac_np.checks import report

    return report.main([])


def main(argv=None):
    from teac_np.training.checkpoint import CheckpointError
    from teac_np.training.envs import EnvError
    from teac_np.training.loop import TrainingError
    from teac_np.training.runner import SweepError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    handler = {"train": cmd_train, "eval": cmd_eval, "plot": cmd_plot, "bench": cmd_bench,
               "gradcheck": cmd_gradcheck, "sweep": cmd_sweep,
               "summarize": cmd_summarize, "binds": cmd_binds}[args.command]
    try:
        return handler(args)
    except (ValueError, EnvError, CheckpointError, TrainingError, SweepError, OSError) as exc:
        print(f"teac-np {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before the training loop's own Ctrl-C handler is installed
        print(f"teac-np {args.command}: error: interrupted (Ctrl-C) before anything was "
              "saved", file=sys.stderr)
        return EXIT_STOPPED


def _one_line(exc):
    """An input error's message on one line; an OSError's names its file."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    return " ".join(str(exc).split())


if __name__ == "__main__":
    raise SystemExit(main())
