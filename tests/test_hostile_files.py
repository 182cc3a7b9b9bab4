"""Files a hostile or careless hand wrote: no import, no memory bomb, only CheckpointError.

Driven through the real command line in a subprocess where the defect was seen (issue 10):
a checkpoint naming a module as its environment, a small file that would expand to
gigabytes, headers and metadata declaring huge sizes, and random mutations of a real
checkpoint's bytes and members.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers_zip import deflate_bomb, npy_header, stored, write_zip
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teac_np import cli
from teac_np.training import checkpoint
from teac_np.training.checkpoint import CheckpointError
from teac_np.training.evaluate import load_agent

TINY_PENDULUM = ["--env", "Pendulum-v1", "--hidden", "8", "8", "--steps", "300",
                 "--start-steps", "100", "--update-after", "100", "--batch-size", "32",
                 "--eval-every", "200", "--eval-episodes", "1", "--buffer-size", "1000",
                 "--no-progress"]


def run_cli(*args, cwd=None):
    """``python -m teac_np.cli ARGS`` in a subprocess: (exit code, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    done = subprocess.run([sys.executable, "-m", "teac_np.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=120)
    return done.returncode, done.stdout, done.stderr


def assert_one_line_error(code, err, *words):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], (word, err)


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    """A finished 300-step Pendulum-v1 run with 8x8 networks."""
    out = tmp_path_factory.mktemp("pendulum") / "run"
    assert cli.main(["train", "--out", str(out), *TINY_PENDULUM]) == 0
    return out


def _npy(value):
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(value))
    return buf.getvalue()


def _rewrite_meta(path, **changes):
    arrays, meta = checkpoint.load(path)
    meta.update(changes)
    checkpoint.save(path, arrays, meta)


@pytest.mark.parametrize("command", ["eval", "resume"])
def test_recorded_module_env_id_imports_nothing(tmp_path, pendulum, command):
    """The id ``evilmod:Pendulum-v1`` names a module beside the run that writes a marker."""
    run = shutil.copytree(pendulum, tmp_path / "run")
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    config = json.loads((run / "config.json").read_text())
    config["config"]["env"] = "evilmod:Pendulum-v1"
    (run / "config.json").write_text(json.dumps(config))
    _rewrite_meta(run / "checkpoint.npz", env="evilmod:Pendulum-v1",
                  config=config["config"])
    args = (["eval", run / "checkpoint.npz"] if command == "eval"
            else ["train", "--resume", run])
    code, _, err = run_cli(*args, cwd=tmp_path)
    assert_one_line_error(code, err, "evilmod", "--env")
    assert not marker.exists()
    # Control: typed by the user, the same id is used (and the module does run).
    code, _, err = run_cli(*args, "--env", "evilmod:Pendulum-v1", cwd=tmp_path)
    assert marker.exists(), err


def test_unregistered_recorded_id_and_mismatched_env_flag_are_refused(tmp_path, pendulum):
    run = shutil.copytree(pendulum, tmp_path / "run")
    code, _, err = run_cli("eval", run / "checkpoint.npz", "--env", "Hopper-v5")
    assert_one_line_error(code, err, "'Hopper-v5' does not match", "'Pendulum-v1'")
    _rewrite_meta(run / "checkpoint.npz", config={**checkpoint.read_meta(
        run / "checkpoint.npz")["config"], "env": "NoSuchEnv-v9"})
    code, _, err = run_cli("eval", run / "checkpoint.npz")
    assert_one_line_error(code, err, "'NoSuchEnv-v9'", "not a registered Gymnasium id")


def _peak_rss_mib(code):
    """Run ``code`` in a fresh interpreter; return its peak resident memory in MiB."""
    probe = (f"import resource\n{code}\n"
             "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.split()[-1]), done.stdout


def test_deflate_bomb_is_refused_with_bounded_memory(tmp_path, pendulum):
    """2 MB on disk, 2 GiB if decompressed, under a real member name: refused unread."""
    meta = checkpoint.read_meta(pendulum / "checkpoint.npz")
    size = 1 << 31
    data, crc, full = deflate_bomb(npy_header(np.float32, (size // 4,)), size)
    bomb = tmp_path / "checkpoint.npz"
    write_zip(bomb, [stored("__meta__.npy", _npy(json.dumps(meta))),
                     ("actor.npy", data, zipfile.ZIP_DEFLATED, crc, full)])
    assert bomb.stat().st_size < 3e6
    baseline, _ = _peak_rss_mib("import teac_np.cli")
    peak, out = _peak_rss_mib(
        "from teac_np import cli\n"
        f"print('exit', cli.main(['eval', {str(bomb)!r}]))")
    assert "exit 2" in out
    assert peak < baseline + 64, (peak, baseline)


def test_huge_declared_shape_and_sizes_are_refused_before_allocation(tmp_path, pendulum):
    path = tmp_path / "checkpoint.npz"
    meta = checkpoint.read_meta(pendulum / "checkpoint.npz")
    # A stored member whose header claims 10^12 floats but holds 16 bytes.
    write_zip(path, [stored("__meta__.npy", _npy(json.dumps(meta))),
                     stored("actor.npy", npy_header(np.float64, (10**12,)) + bytes(16))])
    with pytest.raises(CheckpointError, match="declares"):
        checkpoint.load(path)
    # Metadata declaring huge widths or buffer: refused by the config's bounds.
    for key, value in (("hidden", [10**6, 10**6]), ("buffer_size", 10**11)):
        shutil.copy(pendulum / "checkpoint.npz", path)
        _rewrite_meta(path, config={**meta["config"], key: value})
        with pytest.raises(CheckpointError, match=f"{key} must be at most"):
            load_agent(path)


def test_an_observation_outside_the_observation_space_is_refused(tmp_path, pendulum, capsys):
    """Pendulum-v1's observation is (cos θ, sin θ, θ') with |θ'| ≤ 8."""
    run = shutil.copytree(pendulum, tmp_path / "run")
    arrays, meta = checkpoint.load(run / "checkpoint.npz")
    arrays["loop.obs"][2] = 9.0
    checkpoint.save(run / "checkpoint.npz", arrays, meta)
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "loop.obs[2] = 9.0 is out of range: must be in [-8.0, 8.0] " \
        "(the environment's observation space)" in err, err


def test_unknown_member_is_refused_unread(tmp_path, pendulum):
    path = shutil.copy(pendulum / "checkpoint.npz", tmp_path / "checkpoint.npz")
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr("extra.npy", _npy(np.zeros(3)))
    with pytest.raises(CheckpointError, match="unexpected members extra"):
        load_agent(path)
    code, _, err = run_cli("eval", path)
    assert_one_line_error(code, err, "extra")


@pytest.fixture(scope="module")
def real_bytes(pendulum):
    return (pendulum / "checkpoint.npz").read_bytes()


@settings(max_examples=50, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                      min_size=1, max_size=8),
       cut=st.one_of(st.none(), st.floats(0, 1)))
def test_random_byte_mutations_load_or_raise_checkpoint_error(tmp_path_factory, real_bytes,
                                                              edits, cut):
    data = bytearray(real_bytes)
    for where, value in edits:
        data[int(where * len(data))] = value
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path_factory.mktemp("fuzz") / "checkpoint.npz"
    path.write_bytes(bytes(data))
    for load in (checkpoint.load, load_agent):
        try:
            load(path)
        except CheckpointError:
            pass


MEMBER_VALUES = st.one_of(
    st.just(np.zeros((0,))), st.just(np.array(7)), st.just(np.array("x")),
    st.just(np.full(3, np.nan)), st.just(np.zeros((2, 2, 2))), st.just(np.array([1j])),
    st.just(np.zeros(3, dtype=[("a", "f4")])), st.just(np.array(-5, dtype=np.int64)),
    st.just(np.array('{"bit_generator": "PCG64"}')))


@settings(max_examples=50, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_member_mutations_load_or_raise_checkpoint_error(tmp_path_factory, pendulum,
                                                                data):
    run = shutil.copytree(pendulum, tmp_path_factory.mktemp("fuzz") / "run")
    path = run / "checkpoint.npz"
    with zipfile.ZipFile(path) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    names = sorted(members)
    for _ in range(data.draw(st.integers(1, 3))):
        name = data.draw(st.sampled_from(names))
        action = data.draw(st.sampled_from(["drop", "replace", "rename"]))
        if action == "drop":
            members.pop(name, None)
        elif action == "replace":
            members[name] = _npy(data.draw(MEMBER_VALUES))
        elif name in members:
            members[data.draw(st.sampled_from(["x.npy", "actor", "loop.obs.npy"]))] = \
                members.pop(name)
    write_zip(path, [stored(n, d) for n, d in members.items()])
    for load in (checkpoint.load, load_agent, lambda p: cli_resume(p.parent)):
        try:
            load(path)
        except CheckpointError:
            pass


def cli_resume(run_dir):
    from teac_np.training import loop

    loop.resume(run_dir)._lock.release()


# --- text nested too deeply, or an integer too long to convert ------------------------------

DEEP_JSON = "[" * 50_000  # Python's parser recurses out long before the text ends
LONG_INT = "7" * 5_000  # more digits than Python converts (4,300)
TOO_DEEP = "nested more than 32 levels deep"
TOO_LONG = "holds an integer of more than 4300 digits"


def assert_refused(capsys, argv, *words):
    """``teac-np ARGV`` in this process: exit 2, one line naming every word, no traceback."""
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert str(word) in err, (word, err)


def _with_member(run, name, value):
    """``run``'s checkpoint rewritten with the member ``name`` (``__meta__`` included)
    replaced by the text ``value``; the other members are byte for byte as written."""
    path = run / "checkpoint.npz"
    with zipfile.ZipFile(path) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    members[f"{name}.npy"] = _npy(np.array(value))
    write_zip(path, [stored(n, d) for n, d in members.items()])
    return path


@pytest.mark.parametrize("command", ["resume", "eval"])
def test_checkpoint_metadata_nested_too_deeply_is_one_line(tmp_path, pendulum, capsys,
                                                           command):
    run = shutil.copytree(pendulum, tmp_path / "run")
    path = _with_member(run, "__meta__", DEEP_JSON)
    argv = ["train", "--resume", run] if command == "resume" else ["eval", path]
    assert_refused(capsys, argv, path, "unreadable metadata (__meta__)", TOO_DEEP)


@pytest.mark.parametrize("key", ["rng.batch_rng", "rng.agent"])
def test_generator_state_nested_too_deeply_is_one_line_naming_the_key(tmp_path, pendulum,
                                                                      capsys, key):
    run = shutil.copytree(pendulum, tmp_path / "run")
    path = _with_member(run, key, DEEP_JSON)
    assert_refused(capsys, ["train", "--resume", run], path, f"{key} is not a generator state",
                   TOO_DEEP)


def test_restoring_a_generator_from_text_nested_too_deeply_is_a_value_error():
    from teac_np.training.envs import set_rng_state_json

    with pytest.raises(ValueError, match=f"generator state is not JSON: {TOO_DEEP}"):
        set_rng_state_json(np.random.default_rng(0), DEEP_JSON)


@pytest.mark.parametrize("text, words", [
    (DEEP_JSON, TOO_DEEP),
    ('{"config": {"seed": ' + LONG_INT + "}}", TOO_LONG),
    ('{"config": {"hidden": ' + "[" * 40 + "]" * 40 + "}}", TOO_DEEP),  # parses, too deep
], ids=["recursion", "long-integer", "deeper-than-written"])
@pytest.mark.parametrize("command", ["resume", "summarize", "plot"])
def test_config_json_that_cannot_be_parsed_is_one_line_naming_it(tmp_path, pendulum, capsys,
                                                                 text, words, command):
    run = shutil.copytree(pendulum, tmp_path / "run")
    (run / "config.json").write_text(text)
    argv = {"resume": ["train", "--resume", run], "summarize": ["summarize", run],
            "plot": ["plot", run, "--out", tmp_path / "fig.png"]}[command]
    assert_refused(capsys, argv, run / "config.json", "not readable JSON", words)


def test_ppo_config_json_nested_too_deeply_is_a_run_dir_error(tmp_path):
    from teac_np.ppo.checkpoint import run_config
    from teac_np.training.rundir import RunDirError

    (tmp_path / "config.json").write_text(DEEP_JSON)
    with pytest.raises(RunDirError, match=f"config.json is not readable JSON: {TOO_DEEP}"):
        run_config(tmp_path)


def test_a_run_records_read_for_provenance_or_a_sweep_state_survive_deep_text(tmp_path):
    """What is read only to be kept (the commits and environments of config.json) or shown
    (a run's state in sweep.json) is dropped, not a traceback, when it cannot be parsed."""
    from teac_np.analysis.runs import sweep_state
    from teac_np.training.provenance import recorded_commits, recorded_environments

    run = tmp_path / "seed=0"
    run.mkdir()
    (run / "config.json").write_text(DEEP_JSON)
    (tmp_path / "sweep.json").write_text(DEEP_JSON)
    assert recorded_commits(run) == [] and recorded_environments(run) == []
    assert sweep_state(run) is None


def test_sweep_spec_and_record_that_cannot_be_parsed_are_one_line(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("x = " + "[" * 50_000)
    assert_refused(capsys, ["sweep", spec, "--out", tmp_path / "s"], spec, "not valid TOML",
                   TOO_DEEP)
    spec.write_text(f"[base]\nseed = {LONG_INT}\n")
    assert_refused(capsys, ["sweep", spec, "--out", tmp_path / "s"], spec, "not valid TOML",
                   TOO_LONG)
    spec.write_text('[base]\nenv = "Pendulum-v1"\ntotal_steps = 100\n')
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "sweep.json").write_text(DEEP_JSON)
    assert_refused(capsys, ["sweep", spec, "--out", tmp_path / "s"],
                   tmp_path / "s" / "sweep.json", "not a sweep record", TOO_DEEP)
