"""Peer runs in a sweep: ``algo = "sb3-sac"`` makes each run the peer runner's, under the
same engine as teac-np's own runs (the runs themselves need the bench extra)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_sweep import cli, rows_without_time, run_dirs

from teac_np.training.peer_config import PeerConfig, make_peer_config
from teac_np.training.runner import train_argv
from teac_np.training.sweep_spec import SpecError, expand

TINY_PEER = """
[base]
algo = "sb3-sac"
env = "Hopper-v5"
total_steps = 400
eval_every = 200
eval_episodes = 1
learning_starts = 200
hidden = [16, 16]

[grid]
seed = [0, 1]
"""


def _spec(text):
    import tomllib

    return tomllib.loads(text)


def test_a_peer_spec_expands_to_peer_runs_with_the_peer_runners_flags(tmp_path):
    runs = expand(_spec(TINY_PEER))
    assert [r.name for r in runs] == ["seed=0", "seed=1"]
    config = runs[1].config
    assert isinstance(config, PeerConfig) and config.variant == "sb3-sac"
    argv = train_argv(runs[1], tmp_path / "seed=1")
    assert argv[1:5] == ["-m", "teac_np.bench.peer_train", "--progress", "lines"]
    flags = dict(zip(argv[3::2], argv[4::2], strict=False))
    assert flags["--algo"] == "sac" and flags["--seed"] == "1" and flags["--steps"] == "400"
    assert flags["--learning-starts"] == "200" and flags["--out"] == str(tmp_path / "seed=1")
    assert (flags["--env"], flags["--eval-every"], flags["--eval-episodes"],
            flags["--threads"]) == ("Hopper-v5", "200", "1", "1")
    assert argv[-2:] == ["16", "16"] and "--net-arch" in argv


def test_a_peer_runs_directory_is_cleared_whatever_it_holds(tmp_path):
    """A peer run never resumes: a stray checkpoint.npz does not keep its old files (the
    peer runner would refuse the directory on every sweep)."""
    from teac_np.training.runner import clear_partial

    run = expand(_spec(TINY_PEER))[0]
    for peer in (True, False):
        d = tmp_path / str(peer)
        d.mkdir()
        for name in ("checkpoint.npz", "config.json", "progress.csv"):
            (d / name).write_text("x")
        assert "--resume" not in train_argv(run, d)
        clear_partial(d, peer=peer)
        left = sorted(p.name for p in d.iterdir())
        assert left == (["checkpoint.npz"] if peer else
                        ["checkpoint.npz", "config.json", "progress.csv"])


@pytest.mark.parametrize("old, new, words", [
    ("[grid]", "tau = 0.1\n[grid]", "unknown config field 'tau'"),
    ("[grid]", "threads = 0\n[grid]", "threads must be > 0"),
    ("eval_every = 200", "eval_every = -4", "eval_every must be > 0"),
    ("hidden = [16, 16]", "hidden = [16, 0]", "hidden must be 1 to 16 widths"),
    ("[grid]", 'variant = "sac"\n[grid]', "unknown config field 'variant'"),
])
def test_a_peer_spec_with_a_bad_value_names_it(old, new, words):
    text = TINY_PEER.replace(old, new)
    with pytest.raises(SpecError, match=words):
        expand(_spec(text))


@pytest.mark.parametrize("old, new, words", [
    ('algo = "sb3-sac"', 'algo = ["sb3-sac"]', "algo must be teac, ppo, sb3-sac, sb3-ppo"),
    ("seed = [0, 1]", "seed = [0, -1]", "seed must be in 0..4,294,967,295, got -1"),
    ("seed = [0, 1]", "seed = [0, 4294967296]", "seed must be in 0..4,294,967,295"),
    ("[grid]", "[variants.teac]\nthreads = 3\n\n[grid]", "algo 'sb3-sac' has none"),
])
def test_a_peer_spec_with_a_bad_algo_seed_or_table_is_one_error(old, new, words):
    with pytest.raises(SpecError, match=words):
        expand(_spec(TINY_PEER.replace(old, new)))


def test_a_peer_sweep_beside_ours_with_the_same_paths_is_two_groups(tmp_path):
    from teac_np.analysis.runs import group_runs

    for where, config in (("peers", {"peer": "sb3", "algo": "sac", "seed": 0}),
                          ("ours", {"variant": "teac", "seed": 0})):
        run = tmp_path / where / "hidden=16" / "seed=0"
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"config": config}))
        (run / "progress.csv").write_text("step,eval_return_mean\n4000,1.0\n")
    groups = group_runs([tmp_path / "peers" / "hidden=16" / "seed=0",
                         tmp_path / "ours" / "hidden=16" / "seed=0"])
    assert list(groups) == ["sb3-sac, hidden=16", "teac, hidden=16"]


def test_learning_starts_is_sacs_alone():
    text = TINY_PEER.replace('"sb3-sac"', '"sb3-ppo"')
    with pytest.raises(SpecError, match="learning_starts is a setting of sb3-sac"):
        expand(_spec(text))
    assert make_peer_config(algo="sb3-ppo").flags()[:2] == ["--algo", "ppo"]


def test_an_unknown_algo_names_the_choices():
    with pytest.raises(SpecError, match="algo must be teac, ppo, sb3-sac, sb3-ppo"):
        expand(_spec(TINY_PEER.replace('"sb3-sac"', '"sb3-td3"')))


def test_peer_sweep_equals_the_runs_made_by_hand_and_a_stopped_run_is_made_again(tmp_path):
    pytest.importorskip("torch", reason="the bench extra is not installed (torch)")
    pytest.importorskip("stable_baselines3", reason="the bench extra is not installed (SB3)")
    spec = tmp_path / "peers.toml"
    spec.write_text(TINY_PEER)
    out = tmp_path / "sweep"
    done = cli("sweep", spec, "--out", out, "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert run_dirs(out) == ["seed=0", "seed=1"]
    record = json.loads((out / "sweep.json").read_text())
    assert {r["state"] for r in record["runs"].values()} == {"finished"}
    by_hand = tmp_path / "by_hand"
    made = subprocess.run([sys.executable, "-m", "teac_np.bench.peer_train", "--out",
                           str(by_hand), *expand(_spec(TINY_PEER))[1].config.flags()],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    rows = rows_without_time(out / "seed=1")
    assert [r["step"] for r in rows] == ["200", "400"]
    assert rows == rows_without_time(by_hand)  # the sweep's run is the run typed by hand

    # a run the sweep saw stopped, with half its rows: the next sweep makes it again whole
    record["runs"]["seed=1"]["state"] = "stopped"
    (out / "sweep.json").write_text(json.dumps(record))
    progress = out / "seed=1" / "progress.csv"
    progress.write_text("".join(progress.read_text().splitlines(keepends=True)[:2]))
    again = cli("sweep", spec, "--out", out, "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert rows_without_time(out / "seed=1") == rows
    summary = cli("summarize", out, "--by", "variant")
    assert summary.returncode == 0, summary.stderr
    assert "sb3-sac" in summary.stdout


def test_a_peer_run_without_the_bench_extra_fails_in_one_line(tmp_path):
    """The sweep records the peer runner's one-line refusal when SB3 is missing."""
    spec = tmp_path / "peers.toml"
    spec.write_text(TINY_PEER.replace("seed = [0, 1]", "seed = [0]"))
    blocker = tmp_path / "no_sb3"
    blocker.mkdir()
    # a None in sys.modules: find_spec reports the module missing, as with no extra
    (blocker / "sitecustomize.py").write_text(
        "import sys\nsys.modules['stable_baselines3'] = None\n")
    env = {**os.environ, "PYTHONPATH": str(blocker)}
    done = cli("sweep", spec, "--out", tmp_path / "sweep", env=env)
    record = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    entry = record["runs"]["seed=0"]
    assert done.returncode != 0 and entry["state"] == "failed"
    assert "pip install -e" in entry["error"] and "Traceback" not in done.stderr
    assert Path(tmp_path / "sweep" / "seed=0").is_dir()
