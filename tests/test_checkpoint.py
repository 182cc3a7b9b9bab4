"""Checkpoints: hostile, corrupt, incomplete or foreign files are refused; writes are atomic.

A hostile file carries a payload whose unpickling would create a marker file; every test
of one asserts the marker is never created, so "refused" also means "nothing executed".
"""

from __future__ import annotations

import io
import json
import pickle
import shutil

import numpy as np
import pytest
from helpers_train import assert_same_state, run_tiny, tiny_config
from test_hostile_files import assert_one_line_error, run_cli

from teac_np.training import checkpoint
from teac_np.training import loop as train
from teac_np.training.checkpoint import CheckpointError
from teac_np.training.evaluate import load_agent
from teac_np.training.loop import Trainer


class Payload:
    """Unpickling this object opens (so creates) the file ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    """A finished 300-step Hopper run (one evaluation, 150 updates)."""
    out = tmp_path_factory.mktemp("hopper")
    run_tiny(out, total_steps=300)
    return out


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    """A 300-step InvertedPendulum-v5 run: MuJoCo too, so only the dimensions differ."""
    out = tmp_path_factory.mktemp("pendulum")
    run_tiny(out, env="InvertedPendulum-v5", total_steps=300)
    return out


def _copy_run(run_dir, dest):
    shutil.copytree(run_dir, dest)
    return dest / "checkpoint.npz"


LOADERS = {
    "checkpoint.load": checkpoint.load,
    "train.resume": lambda path: train.resume(path.parent),
    "evaluate.load_agent": load_agent,
}


def _assert_payload_is_live(tmp_path):
    """Control: the payload does run when unpickled, so its absence below means something."""
    control = tmp_path / "control_marker"
    pickle.loads(pickle.dumps(Payload(control))).close()
    assert control.exists()


@pytest.mark.parametrize("loader", list(LOADERS))
def test_npz_with_object_array_is_refused_and_nothing_runs(tmp_path, loader):
    _assert_payload_is_live(tmp_path)
    marker = tmp_path / "marker"
    path = tmp_path / "run" / "checkpoint.npz"
    path.parent.mkdir()
    meta = np.array(json.dumps({"format": checkpoint.FORMAT}))
    np.savez(path, __meta__=meta, actor=np.array([Payload(marker)], dtype=object))
    with pytest.raises(CheckpointError, match="pickled or object data"):
        LOADERS[loader](path)
    assert not marker.exists()


@pytest.mark.parametrize("loader", list(LOADERS))
def test_raw_pickle_named_npz_is_refused_and_nothing_runs(tmp_path, loader):
    _assert_payload_is_live(tmp_path)
    marker = tmp_path / "marker"
    path = tmp_path / "run" / "checkpoint.npz"
    path.parent.mkdir()
    path.write_bytes(pickle.dumps({"actor": Payload(marker)}))
    with pytest.raises(CheckpointError, match="pickled"):
        LOADERS[loader](path)
    assert not marker.exists()


@pytest.mark.parametrize("fraction", [0.0, 0.5, 0.99])
def test_truncated_checkpoint_is_refused(tmp_path, hopper_run, fraction):
    path = _copy_run(hopper_run, tmp_path / "run")
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * fraction)])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        checkpoint.load(path)
    with pytest.raises(CheckpointError):
        train.resume(path.parent)


def test_corrupted_bytes_are_refused(tmp_path, hopper_run):
    path = _copy_run(hopper_run, tmp_path / "run")
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError):
        train.resume(path.parent)


def test_missing_keys_are_named(tmp_path, hopper_run):
    path = _copy_run(hopper_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    del arrays["critic_target"], arrays["rng.agent"]
    checkpoint.save(path, arrays, meta)
    with pytest.raises(CheckpointError, match="missing critic_target, rng.agent"):
        train.resume(path.parent)
    with pytest.raises(CheckpointError, match="missing critic_target"):
        load_agent(path)


def test_file_without_metadata_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "checkpoint.npz"
    np.savez(path, actor=np.zeros(3))
    with pytest.raises(CheckpointError, match="no metadata"):
        checkpoint.load(path)


def test_read_arrays_reads_a_plain_npz_and_names_the_file_as_its_caller_does(tmp_path):
    """A file of np.savez (no metadata) reads under a checkpoint's checks; its errors call it
    what the caller said, and a checkpoint's still call it a checkpoint."""
    path = tmp_path / "plain.npz"
    arrays = {"w": np.arange(6.0).reshape(2, 3), "n": np.array(4), "text": np.array("x")}
    np.savez(path, **arrays)
    loaded = checkpoint.read_arrays(path, what="trace file")
    assert sorted(loaded) == sorted(arrays)
    for key, value in arrays.items():
        np.testing.assert_array_equal(loaded[key], value)
        assert loaded[key].dtype == value.dtype
    with pytest.raises(CheckpointError) as refused:
        checkpoint.read_arrays(path, what="trace file", max_members=2)
    assert str(refused.value) == (f"{path} is not a readable trace file (truncated or "
                                  "corrupt): 3 members (at most 2)")
    none = tmp_path / "none.npz"
    for read, what in ((lambda p: checkpoint.read_arrays(p, what="trace file"), "trace file"),
                       (checkpoint.load, "checkpoint")):
        with pytest.raises(CheckpointError) as refused:
            read(none)
        assert str(refused.value) == f"no {what} at {none}"
        path.write_bytes(path.read_bytes()[:-30])  # the zip's directory cut off
        with pytest.raises(CheckpointError) as refused:
            read(path)
        assert str(refused.value).startswith(f"{path} is not a readable {what} (truncated or "
                                             "corrupt): BadZipFile"), refused.value


def test_another_environments_checkpoint_is_refused_naming_the_shape(tmp_path, pendulum_run):
    """InvertedPendulum-v5 (4-d state, 1-d action) arrays restored into a Hopper-v5 run."""
    arrays, _ = checkpoint.load(pendulum_run / "checkpoint.npz")
    hopper = Trainer(tiny_config(), tmp_path / "hopper")
    before = hopper.agent.actor.flat.copy()
    with pytest.raises(CheckpointError, match=r"actor has shape \(\d+,\), expected \(\d+,\)"):
        hopper.load(arrays, "pendulum checkpoint")
    np.testing.assert_array_equal(hopper.agent.actor.flat, before)  # nothing restored
    assert hopper.t == 0
    # The same arrays under a Hopper config, as an edited checkpoint would present them.
    path = tmp_path / "franken" / "checkpoint.npz"
    path.parent.mkdir()
    checkpoint.save(path, arrays, {"config": tiny_config().to_dict(), "obs_dim": 11,
                                   "act_dim": 3, "env": "Hopper-v5"})
    (path.parent / "config.json").write_text(json.dumps({"config": tiny_config().to_dict()}))
    with pytest.raises(CheckpointError, match="shape"):
        train.resume(path.parent)
    with pytest.raises(CheckpointError, match="shape"):
        load_agent(path)


@pytest.mark.parametrize("key", ["actor", "critic_opt.v", "duals"])
def test_nan_in_a_parameter_array_is_refused(tmp_path, hopper_run, key):
    path = _copy_run(hopper_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    arrays[key] = arrays[key].copy()
    arrays[key].flat[0] = np.nan
    checkpoint.save(path, arrays, meta)
    with pytest.raises(CheckpointError, match=f"{key} contains NaN"):
        train.resume(path.parent)


@pytest.mark.parametrize("key, written, dtype, command", [
    ("buffer.obs", "float32", "float64", "train"), ("buffer.rew", "float32", "float64", "train"),
    ("actor", "float32", "float64", "train"), ("actor", "float32", "float64", "eval"),
    ("critic_opt.v", "float32", "float64", "eval"), ("n_updates", "int64", "int32", "eval"),
    ("loop.counters", "int64", "int32", "train"), ("duals", "float64", "float32", "train"),
])
def test_a_member_in_another_dtype_than_the_run_writes_is_refused_by_name(
        tmp_path, hopper_run, key, written, dtype, command):
    """A float32 run's checkpoint with one member rewritten in float64 (or a counter in
    int32): not cast, but refused in one line naming the key, from its header alone."""
    path = _copy_run(hopper_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    assert arrays[key].dtype == written
    arrays[key] = arrays[key].astype(dtype)
    checkpoint.save(path, arrays, meta)
    words = f"{key} has dtype {dtype}, expected exactly {written}"
    with pytest.raises(CheckpointError, match=words):  # before any data is read
        checkpoint.load(path, Trainer(tiny_config(), tmp_path / "fresh").expected_state())
    args = (["train", "--resume", path.parent, "--steps", "700", "--no-progress"]
            if command == "train" else ["eval", path, "--episodes", "1"])
    code, _, err = run_cli(*args)
    assert_one_line_error(code, err, str(path), words)


@pytest.fixture(scope="module")
def early_run(tmp_path_factory):
    """A 250-step Hopper run, stopped before its first evaluation (at step 300)."""
    out = tmp_path_factory.mktemp("early")
    run_tiny(out, total_steps=250)
    return out


NOT_FINITE = "loop.floats contains NaN or inf"


@pytest.mark.parametrize("name, value, evaluated, refused", [
    ("last_eval", np.nan, False, None),  # no evaluation yet: the one NaN a checkpoint may hold
    ("last_eval", np.nan, True, r"loop.floats\[2\] \(last evaluation\) = nan at step 300"),
    ("last_eval", np.inf, False, NOT_FINITE),
    ("ep_return", np.nan, False, NOT_FINITE),
    ("elapsed", np.nan, False, NOT_FINITE),
])
def test_nan_in_the_loop_floats_passes_only_as_the_last_evaluation(tmp_path, hopper_run,
                                                                    early_run, name, value,
                                                                    evaluated, refused):
    path = _copy_run(hopper_run if evaluated else early_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    arrays["loop.floats"] = arrays["loop.floats"].copy()
    arrays["loop.floats"][train.LOOP_FLOATS.index(name)] = value
    checkpoint.save(path, arrays, meta)
    if refused:
        with pytest.raises(CheckpointError, match=refused):
            train.resume(path.parent)
    else:
        trainer = train.resume(path.parent)
        trainer._lock.release()
        assert np.isnan(trainer.last_eval)


def test_invalid_config_in_metadata_is_refused(tmp_path, hopper_run):
    path = _copy_run(hopper_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    meta["config"]["tau"] = -1.0
    checkpoint.save(path, arrays, meta)
    with pytest.raises(CheckpointError, match="invalid config: tau"):
        train.resume(path.parent)


CRITIC_KEYS = ("critic", "critic_target", "critic_opt.m", "critic_opt.v")


def _as_format_1(path, dest):
    """A copy of the run at ``path``'s directory with its checkpoint rewritten as format 1
    wrote it: the twin critics' flat arrays in the sequential layout (W0 of both members,
    then b0 of both, then W1, ...); its config.json, as those runs wrote it, records no
    checkpoint_format."""
    arrays, meta = checkpoint.load(path)
    net = load_agent(path)[0].critic.net
    for key in CRITIC_KEYS:
        views = net.layout_views(arrays[key])[0]
        arrays[key] = np.concatenate([views[name].ravel() for name in net.params])
    new = _copy_run(path.parent, dest)
    checkpoint.save(new, arrays, {**meta, "format": checkpoint.FORMAT_1})
    record = json.loads((new.parent / "config.json").read_text())
    del record["checkpoint_format"]
    (new.parent / "config.json").write_text(json.dumps(record))
    return new, arrays


def test_format_1_checkpoints_load_with_their_critics_rearranged(tmp_path, hopper_run):
    path = hopper_run / "checkpoint.npz"
    old, old_arrays = _as_format_1(path, tmp_path / "v1")
    assert checkpoint.load(old)[1]["format"] == checkpoint.FORMAT_1
    assert not np.array_equal(old_arrays["critic"], checkpoint.load(path)[0]["critic"])
    now, then = load_agent(path)[0].state(), load_agent(old)[0].state()
    for key in now:
        np.testing.assert_array_equal(then[key], now[key], err_msg=key)
    assert_same_state(train.resume(old.parent), train.resume(hopper_run))


def test_unknown_checkpoint_format_is_refused(tmp_path, hopper_run):
    path = _copy_run(hopper_run, tmp_path / "run")
    arrays, meta = checkpoint.load(path)
    checkpoint.save(path, arrays, {**meta, "format": "teac-np-checkpoint-99"})
    with pytest.raises(CheckpointError, match="is not a teac-np-checkpoint-2"):
        train.resume(path.parent)


def test_save_load_round_trip_and_object_arrays_are_never_written(tmp_path):
    arrays = {"w": np.arange(6.0).reshape(2, 3), "n": np.array(4, dtype=np.int64),
              "text": np.array('{"a": 1}')}
    checkpoint.save(tmp_path / "c.npz", arrays, {"note": [1, 2]})
    loaded, meta = checkpoint.load(tmp_path / "c.npz")
    assert meta == {"format": checkpoint.FORMAT, "note": [1, 2]}
    assert sorted(loaded) == sorted(arrays)
    for key, value in arrays.items():
        np.testing.assert_array_equal(loaded[key], value)
    with pytest.raises(TypeError, match="dtype object"):
        checkpoint.save(tmp_path / "d.npz", {"x": np.array([None], dtype=object)}, {})


def test_crash_mid_write_leaves_the_previous_checkpoint_whole(tmp_path, monkeypatch):
    trainer = run_tiny(tmp_path, total_steps=300)
    path = tmp_path / "checkpoint.npz"
    before = path.read_bytes()
    real_savez = np.savez

    def savez_then_crash(fh, **payload):
        buffer = io.BytesIO()
        real_savez(buffer, **payload)
        fh.write(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        raise OSError("No space left on device (simulated)")

    monkeypatch.setattr(np, "savez", savez_then_crash)
    trainer.t += 1  # the state being written differs from the saved one
    with pytest.raises(OSError, match="simulated"):
        trainer.save()
    monkeypatch.undo()
    assert path.read_bytes() == before
    arrays, _ = checkpoint.load(path)
    assert int(arrays["loop.counters"][0]) == 300
    assert train.resume(tmp_path).t == 300
