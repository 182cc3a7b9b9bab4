"""``teac-np sweep`` with the local backend: real train processes, tiny Hopper-v5 runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from helpers_sweep import cli, rows_without_time, run_dirs, write_spec

RUNS = ["variant=sac/seed=0", "variant=sac/seed=1", "variant=teac/seed=0",
        "variant=teac/seed=1"]


@pytest.fixture(scope="module")
def by_hand(tmp_path_factory):
    """The grid's four runs made one by one with ``teac-np train``, 1,500 steps each."""
    root = tmp_path_factory.mktemp("by_hand")
    flags = ["--env", "Hopper-v5", "--start-steps", "200", "--update-after", "200",
             "--update-every", "50", "--eval-every", "300", "--eval-episodes", "1",
             "--hidden", "16", "16", "--batch-size", "32", "--buffer-size", "5000",
             "--max-episode-steps", "200", "--no-progress"]
    for name in RUNS:
        variant, seed = (part.split("=")[1] for part in name.split("/"))
        done = cli("train", "--variant", variant, "--seed", seed, "--steps", 1500, *flags,
                   "--out", root / name)
        assert done.returncode == 0, done.stderr
    return root


def test_sweep_on_two_workers_equals_the_runs_made_one_by_one(by_hand, tmp_path):
    spec = write_spec(tmp_path, steps=1500)
    done = cli("sweep", spec, "--out", tmp_path / "sw", "--workers", 2)
    assert done.returncode == 0, done.stderr
    assert run_dirs(tmp_path / "sw") == RUNS
    for name in RUNS:
        assert rows_without_time(tmp_path / "sw" / name) == rows_without_time(by_hand / name)
    record = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert {r["state"] for r in record["runs"].values()} == {"finished"}
    assert all(r["code_commits"] for r in record["runs"].values())  # made from a checkout
    again = cli("sweep", spec, "--out", tmp_path / "sw")  # all finished: nothing runs
    assert again.returncode == 0 and "4 of 4 runs finished" in again.stdout


def _wait_for(predicate, timeout=120):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _has_checkpoint(sweep_dir):
    return any(sweep_dir.rglob("checkpoint.npz"))


def _driver(spec, out):
    return subprocess.Popen([sys.executable, "-m", "teac_np.cli", "sweep", str(spec), "--out",
                             str(out), "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_sigint_to_the_driver_then_the_same_command_finishes_identically(by_hand, tmp_path):
    spec, out = write_spec(tmp_path, steps=1500), tmp_path / "sw"
    driver = _driver(spec, out)
    assert _wait_for(lambda: _has_checkpoint(out))
    driver.send_signal(signal.SIGINT)
    _, err = driver.communicate(timeout=120)
    assert driver.returncode == 130, err
    record = json.loads((out / "sweep.json").read_text())
    states = [r["state"] for r in record["runs"].values()]
    assert "stopped" in states and "finished" not in states[2:], states
    done = cli("sweep", spec, "--out", out)
    assert done.returncode == 0, done.stderr
    for name in RUNS:
        assert rows_without_time(out / name) == rows_without_time(by_hand / name), name


def test_a_killed_worker_is_resumed_by_the_next_sweep_identically(by_hand, tmp_path):
    spec, out = write_spec(tmp_path, steps=1500), tmp_path / "sw"
    driver = _driver(spec, out)
    assert _wait_for(lambda: _has_checkpoint(out))
    record = json.loads((out / "sweep.json").read_text())
    victim = next(n for n, r in record["runs"].items() if r["state"] == "running")
    os.kill(record["runs"][victim]["pid"], signal.SIGKILL)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 130, err  # the others finished; the killed one is to resume
    record = json.loads((out / "sweep.json").read_text())
    assert record["runs"][victim]["state"] == "stopped"
    assert "signal 9" in record["runs"][victim]["error"]
    done = cli("sweep", spec, "--out", out)
    assert done.returncode == 0, done.stderr
    for name in RUNS:
        assert rows_without_time(out / name) == rows_without_time(by_hand / name), name


def test_a_failing_run_is_recorded_and_the_others_finish(tmp_path):
    extra = '[grid]\nseed = [0]\n\n[[zip]]\nlabel = ["ok", "nan"]\nlr_critic = [1e-3, 1e30]\n'
    spec, out = write_spec(tmp_path, steps=600, extra=extra), tmp_path / "sw"
    done = cli("sweep", spec, "--out", out, "--workers", 2)
    assert done.returncode == 2
    assert "label=nan/seed=0 failed" in done.stdout
    record = json.loads((out / "sweep.json").read_text())
    assert record["runs"]["label=ok/seed=0"]["state"] == "finished"
    failed = record["runs"]["label=nan/seed=0"]
    assert failed["state"] == "failed"
    assert failed["error"].startswith("teac-np train: error: ") and "became nan" in failed["error"]
    again = cli("sweep", spec, "--out", out)  # failed runs are skipped ...
    assert again.returncode == 2 and "label=nan/seed=0 failed" not in again.stdout
    retried = cli("sweep", spec, "--out", out, "--retry-failed")  # ... unless retried
    assert retried.returncode == 2 and "label=nan/seed=0 failed" in retried.stdout


def test_a_second_driver_on_the_same_sweep_is_refused(tmp_path):
    spec, out = write_spec(tmp_path, steps=1500), tmp_path / "sw"
    driver = _driver(spec, out)
    try:
        assert _wait_for(lambda: (out / "sweep.json").exists())
        second = cli("sweep", spec, "--out", out)
        assert second.returncode == 2
        assert f"in use by another sweep (PID {driver.pid})" in second.stderr
        assert "Traceback" not in second.stderr
    finally:
        driver.send_signal(signal.SIGINT)
        driver.communicate(timeout=120)


def test_another_spec_in_the_same_directory_is_refused(tmp_path):
    out = tmp_path / "sw"
    assert cli("sweep", write_spec(tmp_path, steps=300), "--out", out).returncode == 0
    other = write_spec(tmp_path, steps=300, extra='[grid]\nseed = [5]\n')
    done = cli("sweep", other, "--out", out)
    assert done.returncode == 2 and "was made from another spec" in done.stderr


@pytest.mark.parametrize("entry", ["finished", None, [1]])
def test_a_sweep_record_whose_run_entry_is_not_a_table_is_one_line(tmp_path, entry):
    """A sweep.json run entry of a string, null or list was an AttributeError traceback."""
    from teac_np.training.sweep import Sweep

    spec, out = write_spec(tmp_path, steps=300), tmp_path / "sw"
    record = Sweep.open(spec, out).record
    name = sorted(record["runs"])[0]
    record["runs"][name] = entry
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps(record))
    done = cli("sweep", spec, "--out", out)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"sweep.json: run {name}'s entry is not a table" in done.stderr
    assert run_dirs(out) == []  # nothing ran
