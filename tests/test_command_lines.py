"""Every command line's errors, of every command and script: one line naming the program and
the flag or argument, exit 2, no usage block and no traceback."""

from __future__ import annotations

import importlib
import os
import re
from pathlib import Path

import pytest
from helpers_scripts import exit_code_of
from test_hostile_files import assert_one_line_error, run_cli

from teac_np import cli

# Every command line's argument errors (OneLineParser, teac_np/cli_args.py): one line, no
# usage block. Each entry: (program name, the module or script holding main, argv); every
# argv is a bad command line: an unknown flag next to the required arguments, or required
# arguments left out.
TEAC_NP = "teac_np.cli"
BAD_COMMAND_LINES = [
    ("teac-np", TEAC_NP, ["--bogus", "gradcheck"]),
    ("teac-np", TEAC_NP, ["--bogus"]),
    ("teac-np", TEAC_NP, []),
    ("teac-np train", TEAC_NP, ["train", "--out", "r", "--bogus"]),
    ("teac-np train", TEAC_NP, ["train", "--algo", "ppo", "--out", "r", "--bogus"]),
    ("teac-np train", TEAC_NP, ["train", "--tau", "x"]),
    ("teac-np eval", TEAC_NP, ["eval", "ck.npz", "--bogus"]),
    ("teac-np eval", TEAC_NP, ["eval"]),
    ("teac-np eval", TEAC_NP, ["eval", "--bogus"]),
    ("teac-np plot", TEAC_NP, ["plot", "r", "--out", "f.png", "--bogus"]),
    ("teac-np plot", TEAC_NP, ["plot", "r"]),
    ("teac-np bench", TEAC_NP, ["bench", "--bogus"]),
    ("teac-np sweep", TEAC_NP, ["sweep", "s.toml", "--out", "d", "--bogus"]),
    ("teac-np sweep", TEAC_NP, ["sweep"]),
    ("teac-np summarize", TEAC_NP, ["summarize", "r", "--bogus"]),
    ("teac-np summarize", TEAC_NP, ["summarize"]),
    ("teac-np summarize", TEAC_NP, ["summarize", "r", "--window", "1"]),
    ("teac-np binds", TEAC_NP, ["binds", "r", "--bogus"]),
    ("teac-np binds", TEAC_NP, ["binds"]),
    ("teac-np gradcheck", TEAC_NP, ["gradcheck", "--bogus"]),
    ("teac-np bench", "teac_np.bench.speed", ["--bogus"]),
    ("teac-np bench", "teac_np.bench.speed", ["--concurrent", "2"]),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train",
     ["--algo", "sac", "--out", "r", "--bogus"]),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train", []),
    ("python -m teac_np.bench.peer_train", "teac_np.bench.peer_train", ["--bogus"]),
    ("python -m teac_np.bench.sb3_sac", "teac_np.bench.sb3_sac", ["--bogus"]),
    ("python -m teac_np.bench.peers", "teac_np.bench.peers", ["--peer", "sb3", "--bogus"]),
    ("python -m teac_np.bench.peers", "teac_np.bench.peers", []),
    ("python -m teac_np.bench.concurrent", "teac_np.bench.concurrent",
     ["--worker", "--bogus"]),
    ("python -m teac_np.bench.concurrent", "teac_np.bench.concurrent", []),
    ("python -m teac_np.bench.ppo_speed", "teac_np.bench.ppo_speed", ["--bogus"]),
    ("python -m teac_np.checks.report", "teac_np.checks.report", ["--bogus"]),
    ("python scripts/sync_notebooks.py", "scripts/sync_notebooks", ["--bogus"]),
    ("python scripts/simd_check.py", "scripts/simd_check", ["--bogus"]),
    ("python scripts/simd_check.py", "scripts/simd_check", ["two"]),
    ("python scripts/profile_update.py", "scripts/profile_update", ["--bogus"]),
    ("python scripts/task_versions.py", "scripts/task_versions", ["--bogus"]),
    ("python scripts/tianshou_anchor.py", "scripts/tianshou_anchor", ["clone", "--bogus"]),
    ("python scripts/tianshou_anchor.py", "scripts/tianshou_anchor", []),
    ("python scripts/refresh_tables.py", "scripts/refresh_tables", ["--bogus"]),
    ("python scripts/bench_peers_check.py", "scripts/bench_peers_check", ["--bogus"]),
    ("python scripts/reference_arrays.py", "scripts/reference_arrays",
     ["save", "r.npz", "--bogus"]),
    ("python scripts/reference_arrays.py", "scripts/reference_arrays", ["save"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["s", "d", "--bogus"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["s"]),
    ("python scripts/collect_sweep.py", "scripts/collect_sweep", ["--bogus"]),
    ("python scripts/trace_kl_spikes.py", "scripts/trace_kl_spikes", ["10", "--bogus"]),
    ("python scripts/trace_kl_spikes.py", "scripts/trace_kl_spikes", []),
    ("python scripts/trace_target_terms.py", "scripts/trace_target_terms",
     ["o.npz", "0", "10", "--bogus"]),
    ("python scripts/trace_target_terms.py", "scripts/trace_target_terms", ["o.npz", "0"]),
    ("python scripts/trace_target_terms.py export", "scripts/trace_target_terms",
     ["export", "t.npz", "p", "1", "2", "--bogus"]),
    ("python scripts/trace_target_terms.py export", "scripts/trace_target_terms",
     ["export", "t.npz"]),
]


def _main_of(where):
    """The ``main`` of a module (dotted name) or of ``scripts/NAME``."""
    if where.startswith("scripts/"):
        from helpers_scripts import load_script

        return load_script(where.removeprefix("scripts/")).main
    return importlib.import_module(where).main


@pytest.mark.parametrize("prog, where, argv", BAD_COMMAND_LINES,
                         ids=[f"{w}:{' '.join(a)}" for _, w, a in BAD_COMMAND_LINES])
def test_a_bad_command_line_is_one_line_naming_the_program(capsys, tmp_path, monkeypatch,
                                                            prog, where, argv):
    monkeypatch.chdir(tmp_path)  # nothing an entry point might write lands in the clone
    main = _main_of(where)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert_one_line_error(exit_info.value.code, err)
    assert err.startswith(f"{prog}: error: ") and "usage:" not in err, err
    if "--bogus" in argv:
        assert "--bogus" in err, err


@pytest.mark.parametrize("argv", [["--help"], ["sweep", "--help"], ["train", "--algo", "ppo",
                                                                   "--help"]])
def test_help_is_still_argparse_usage_and_exit_0(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    out = capsys.readouterr().out
    assert exit_info.value.code == 0 and out.startswith("usage: teac-np"), out


@pytest.mark.parametrize("argv, message", [
    (["--bogus"], "teac-np: error: unrecognized arguments: --bogus"),
    (["eval", "--bogus"], "teac-np eval: error: unrecognized arguments: --bogus"),
    (["train", "--bogus"], "teac-np train: error: unrecognized arguments: --bogus"),
    (["train", "--out", "x", "--bogus", "1"], "teac-np train: error: unrecognized arguments: "
                                              "--bogus 1"),
    (["--bogus", "train"], "teac-np: error: unrecognized arguments: --bogus"),
    ([], "teac-np: error: the following arguments are required: command"),
    (["bogus"], "teac-np: error: argument command: invalid choice: 'bogus' (choose from "),
    (["eval"], "teac-np eval: error: the following arguments are required: checkpoint"),
])
def test_an_unknown_flag_is_named_even_when_an_argument_is_missing(capsys, argv, message):
    """argparse alone reports the missing subcommand or positional first, so ``teac-np
    --bogus`` read "the following arguments are required: command"; with no unknown flag
    the missing argument is still what is named."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    err = capsys.readouterr().err
    assert_one_line_error(exit_info.value.code, err)
    assert err.startswith(message), err


@pytest.mark.parametrize("argv", [["--ppo-only", "--no-ppo"], ["--no-ppo", "--ppo-only"]])
def test_bench_ppo_only_and_no_ppo_are_mutually_exclusive(capsys, argv):
    """Parsed only (were they accepted, the command would time PPO for minutes)."""
    parser = cli.build_parser(["bench"])
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["bench", *argv])
    err = capsys.readouterr().err
    assert_one_line_error(exit_info.value.code, err)
    assert err.startswith("teac-np bench: error: argument ") and "not allowed with argument" \
        in err and "--ppo-only" in err and "--no-ppo" in err, err


def test_every_command_and_script_has_a_bad_command_line_above():
    """A subcommand of teac-np or a script added later must join BAD_COMMAND_LINES."""

    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    tried = {argv[0] for _, where, argv in BAD_COMMAND_LINES if where == TEAC_NP and argv}
    assert set(sub.choices) <= tried, sorted(set(sub.choices) - tried)
    scripts = {f"scripts/{p.stem}" for p in (Path(__file__).parents[1] / "scripts").glob("*.py")}
    assert scripts <= {where for _, where, _ in BAD_COMMAND_LINES}


# Every integer flag or positional of every command, with its range (cli_args.int_in): one
# entry (the module or script holding main, argv before the value, argv after it, the
# argument as its error names it, lowest, highest).
SEEDS, STEPS = (0, 2**32 - 1), (1, 10**12)
PEER_TRAIN = ("teac_np.bench.peer_train", ["--algo", "sac", "--out", "r"])
INT_ARGUMENTS = [
    (TEAC_NP, ["train", "--out", "r", "--hidden"], [], "--hidden", 1, 8192),
    (TEAC_NP, ["eval", "ck.npz", "--episodes"], [], "--episodes", 1, 100_000),
    (TEAC_NP, ["eval", "ck.npz", "--seed"], [], "--seed", *SEEDS),
    (TEAC_NP, ["bench", "--steps"], [], "--steps", *STEPS),
    (TEAC_NP, ["bench", "--seed"], [], "--seed", *SEEDS),
    (TEAC_NP, ["bench", "--ppo-rollouts"], [], "--ppo-rollouts", 1, 10**12 // 2048 - 1),
    (TEAC_NP, ["bench", "--concurrent"], [], "--concurrent", 1, os.cpu_count() or 1),
    (TEAC_NP, ["sweep", "s.toml", "--out", "d", "--workers"], [], "--workers", 1, 10_000),
    ("teac_np.bench.speed", ["--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.speed", ["--concurrent"], [], "--concurrent", 1, os.cpu_count() or 1),
    ("teac_np.bench.peers", ["--peer", "sb3", "--threads"], [], "--threads", 1, 2),
    ("teac_np.bench.peers", ["--peer", "sb3", "--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.peers", ["--peer", "sb3", "--learning-starts"], [], "--learning-starts",
     0, 10**12),
    ("teac_np.bench.peers", ["--peer", "sb3", "--warmup"], [], "--warmup", 0, 10**12),
    ("teac_np.bench.peers", ["--peer", "sb3", "--seed"], [], "--seed", *SEEDS),
    ("teac_np.bench.concurrent", ["--worker", "--steps"], [], "--steps", *STEPS),
    ("teac_np.bench.concurrent", ["--worker", "--seed"], [], "--seed", *SEEDS),
    ("teac_np.bench.ppo_speed", [], [], "rollouts", 1, 10**12 // 2048 - 1),
    ("teac_np.bench.ppo_speed", ["2"], [], "seed", *SEEDS),
    ("teac_np.bench.sb3_sac", ["--updates"], [], "--updates", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--seed"], [], "--seed", *SEEDS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--steps"], [], "--steps", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--eval-every"], [], "--eval-every", *STEPS),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--eval-episodes"], [], "--eval-episodes", 1, 100_000),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--threads"], [], "--threads", 1, 256),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--learning-starts"], [], "--learning-starts", 0, 10**12),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--net-arch", "16"], [], "--net-arch", 1, 8192),
    ("scripts/simd_check", ["0"], [], "SEED", *SEEDS),
    ("scripts/simd_check", ["--child"], [], "--child", *SEEDS),
    ("scripts/trace_target_terms", ["o.npz"], ["10"], "SEED", *SEEDS),
    ("scripts/trace_target_terms", ["o.npz", "0"], [], "STEPS", *STEPS),
    ("scripts/trace_target_terms", ["export", "t.npz", "p"], ["5"], "FIRST", 0, 10**15),
    ("scripts/trace_target_terms", ["export", "t.npz", "p", "0"], [], "LAST", 0, 10**15),
    ("scripts/trace_kl_spikes", [], [], "STEPS", *STEPS),
    ("scripts/trace_kl_spikes", ["10"], [], "SEED", *SEEDS),
    ("scripts/task_versions", ["--seeds"], [], "--seeds", 1, 10_000),
    ("scripts/task_versions", ["--steps"], [], "--steps", 1, 1000),
    ("scripts/profile_update", ["--updates"], [], "--updates", 1, 1_000_000),
    ("scripts/profile_update", ["--batch"], [], "--batch", 1, 100_000),
    ("scripts/profile_update", ["--hidden"], [], "--hidden", 1, 8192),
    ("scripts/profile_update", ["--seed"], [], "--seed", *SEEDS),
]
INT_CASES = [(where, [*before, value, *after], name, words)
             for where, before, after, name, low, high in INT_ARGUMENTS
             for value, words in ((str(low - 1), f"must be in {low:,}..{high:,}, got {low - 1}"),
                                  (str(high + 1), f"must be in {low:,}..{high:,}, got {high + 1}"),
                                  ("abc", "invalid int value: 'abc'"))]


class Parsed(Exception):
    """A command line parsed without an error (its command is then not run)."""


@pytest.fixture
def parse_only(monkeypatch):
    """OneLineParser's parse_args and an outer parse_known_args raise Parsed where they
    would return, so that a value a broken range lets through starts no work."""
    from teac_np.cli_args import OneLineParser

    depth = [0]  # calls of the two open now

    def nested(method):
        def call(self, *args, **kwargs):
            depth[0] += 1
            try:
                result = method(self, *args, **kwargs)
            finally:
                depth[0] -= 1
            if depth[0] == 0:  # argparse's parse_args calls parse_known_args inside
                raise Parsed(args)
            return result
        return call

    for name in ("parse_args", "parse_known_args"):
        monkeypatch.setattr(OneLineParser, name, nested(getattr(OneLineParser, name)))


@pytest.mark.parametrize("where, argv, name, words", INT_CASES,
                         ids=[f"{w}:{' '.join(a)}" for w, a, _, _ in INT_CASES])
def test_an_int_argument_out_of_its_range_is_one_line_naming_it(
        capsys, tmp_path, monkeypatch, parse_only, where, argv, name, words):
    """One below the lowest, one above the highest and a word: argparse's own type=int took
    any integer, so --workers 10**13 or --concurrent 10**6 started work and a negative
    --updates or --seed ended in a traceback."""
    monkeypatch.chdir(tmp_path)
    try:
        code = exit_code_of(_main_of(where), argv)
    except Parsed:
        pytest.fail(f"{where} {' '.join(argv)}: accepted")
    err = capsys.readouterr().err
    assert_one_line_error(code, err, f"argument {name}: {words}")


@pytest.mark.parametrize("where, argv, words", [
    ("scripts/simd_check", ["7"], "argument SEED: no committed run of seed 7"),
    (PEER_TRAIN[0], [*PEER_TRAIN[1], "--net-arch", *["8"] * 17],
     "--net-arch: at most 16 widths, got 17"),
    ("scripts/profile_update", ["--hidden", *["8"] * 17], "hidden must be at most 16 layers"),
    ("scripts/trace_target_terms", ["export", "t.npz", "p", "5", "4"],
     "argument LAST: must be at least FIRST (5), got 4"),
    ("scripts/trace_target_terms", ["o.npz", "0", "10", "--batch-size", "0"],
     "batch_size must be a finite number > 0, got 0"),
])
def test_integers_each_in_range_but_wrong_together_are_one_line(capsys, tmp_path, monkeypatch,
                                                                where, argv, words):
    """What each flag's range cannot say: a seed with no committed run (it was
    simd_check's FileNotFoundError), more layers than a config takes (peer_train built a
    network of any depth; profile_update's make_config raised), LAST before FIRST, a train
    field a config refuses (trace_target_terms' make_config raised)."""
    from teac_np.bench import peer_train

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(peer_train, "train_peer", lambda *a: pytest.fail("a peer run started"))
    code = exit_code_of(_main_of(where), argv)
    assert_one_line_error(code, capsys.readouterr().err, words)


@pytest.mark.parametrize("text, words", [
    ("-1", "must be above 0 and at most 31,536,000 seconds, got -1"),
    ("0", "must be above 0 and at most 31,536,000 seconds, got 0"),
    ("nan", "must be above 0 and at most 31,536,000 seconds, got nan"),
    ("inf", "must be above 0 and at most 31,536,000 seconds, got inf"),
    ("1e9", "must be above 0 and at most 31,536,000 seconds, got 1e9"),
    ("abc", "invalid number of seconds: 'abc'"),
])
def test_a_time_budget_out_of_its_range_is_one_line_naming_it(capsys, parse_only, text,
                                                               words):
    """bench.peers' --budget: a negative, zero, NaN or infinite budget would time nothing
    or never stop."""
    try:
        code = exit_code_of(_main_of("teac_np.bench.peers"),
                             ["--peer", "sb3", "--budget", text])
    except Parsed:
        pytest.fail(f"--budget {text}: accepted")
    assert_one_line_error(code, capsys.readouterr().err, f"argument --budget: {words}")


def test_a_legal_time_budget_parses(parse_only):
    """The default and any time in range pass the type."""
    with pytest.raises(Parsed):
        _main_of("teac_np.bench.peers")(["--peer", "sb3", "--budget", "0.5"])


def test_no_integer_argument_is_a_bare_int():
    """A ``type=int`` or ``type=float`` takes any number; every numeric flag takes a range
    from cli_args."""

    root = Path(__file__).parents[1]
    files = [*(root / "teac_np").rglob("*.py"), *(root / "scripts").glob("*.py"),
             *(root / "docs").glob("*.py")]
    bare = [f"{p.relative_to(root)}:{n}" for p in files
            for n, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"(?<!d)type=(int|float)\b", line)]
    assert not bare, bare




@pytest.mark.parametrize("argv", [["train", "--seed", "-1"], ["train", "--algo", "ppo",
                                                              "--seed", "-1"]])
def test_a_negative_seed_is_one_line_naming_seed(argv):
    code, _, err = run_cli(*argv, "--out", "unused")
    assert_one_line_error(code, err, "seed must be in 0..4,294,967,295, got -1")
