"""``teac-np sweep --backend ray`` on a real local Ray instance (2 CPUs, loopback only).

One Ray instance serves the module. The runs are tiny: Pendulum-v1 for the grid, Hopper-v5
(whose episode a checkpoint restores exactly) where a killed run must resume bit for bit.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers_sweep import tiny_spec_text

from teac_np.training import checkpoint, sweep_ray
from teac_np.training.runner import SweepError, execute
from teac_np.training.sweep import run_sweep
from teac_np.training.sweep_spec import expand, load_spec

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="Ray is not installed (pip install -e '.[ray]')")

GRID = '\n[grid]\nvariant = ["teac", "sac"]\nseed = [0, 1]\n'


def write_spec(path, env="Pendulum-v1", steps=600, grid=GRID):
    path.write_text(tiny_spec_text(env=env, steps=steps, buffer=2000, episode=100) + grid)
    return path


def rows(run_dir):
    """progress.csv without its wall-clock column."""
    with open(Path(run_dir) / "progress.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def ray_local():
    ray = sweep_ray.import_ray(local=True)
    if ray.is_initialized():
        ray.shutdown()
    # Ray's processes inherit SIGINT ignored, as under a driver started with ``nohup`` or
    # ``&``: the harder case for Ctrl-C (see sweep_ray.run_task).
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False,
                 object_store_memory=100 * 2**20)  # the tasks return two short strings
    finally:
        signal.signal(signal.SIGINT, old)
    assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
    yield ray
    ray.shutdown()


@needs_ray
def test_ray_grid_gives_the_local_backends_progress_csv(ray_local, tmp_path):
    spec = write_spec(tmp_path / "grid.toml")
    local = run_sweep(spec, tmp_path / "local", workers=2)
    remote = run_sweep(spec, tmp_path / "ray", backend="ray")
    assert local["finished"] == remote["finished"] == 4
    names = [run.name for run in expand(load_spec(spec))]
    for name in names:
        got, want = rows(tmp_path / "ray" / name), rows(tmp_path / "local" / name)
        assert len(got) == 2 and got == want, name
    assert not (tmp_path / "ray" / sweep_ray.MARKER).exists()


def _train_pid(run_dir):
    """PID of the train process writing ``run_dir`` (found by its command line)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"teac_np.cli" in argv and str(run_dir).encode() in argv:
            return int(entry.name)
    return None


def _parent(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("PPid:"):
            return int(line.split()[1])
    raise LookupError(pid)


def _running(pid):
    """Whether ``pid`` is a live process (not gone, not a zombie waiting to be reaped)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    state = next(ln.split()[1] for ln in status.splitlines() if ln.startswith("State:"))
    return state not in ("Z", "X")


def _kill_worker_after_first_checkpoint(run_dir, killed, timeout=120.0):
    """SIGKILL the Ray worker running ``run_dir`` once the run holds a checkpoint; note
    whether its train process was still running half a second later."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid = _train_pid(run_dir)
        if pid and (run_dir / "checkpoint.npz").exists():
            worker = _parent(pid)
            title = Path(f"/proc/{worker}/cmdline").read_bytes()
            assert title.startswith(b"ray::"), title  # never anything but the worker
            os.kill(worker, signal.SIGKILL)
            killed.update(worker=worker, train=pid, step=sweep_ray.last_step(run_dir))
            time.sleep(0.5)
            killed["train_running"] = _running(pid)
            return
        time.sleep(0.02)


@pytest.fixture(scope="module")
def hopper_alone(tmp_path_factory):
    """A one-run Hopper spec (3000 steps) and that run made alone, uninterrupted."""
    root = tmp_path_factory.mktemp("hopper")
    spec = write_spec(root / "one.toml", env="Hopper-v5", steps=3000,
                      grid="\n[grid]\nseed = [0]\n")
    (run,) = expand(load_spec(spec))
    assert execute(run, root / "alone") == ("finished", None)
    return spec, run.name, rows(root / "alone")


@needs_ray
@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc to find the worker")
def test_ray_retries_a_killed_worker_and_the_run_resumes_exactly(ray_local, hopper_alone,
                                                                tmp_path):
    spec, name, alone = hopper_alone
    run_dir = tmp_path / "ray" / name
    killed = {}
    killer = threading.Thread(target=_kill_worker_after_first_checkpoint,
                              args=(run_dir, killed), daemon=True)
    killer.start()
    counts = run_sweep(spec, tmp_path / "ray", backend="ray")
    killer.join(timeout=5)
    assert killed, "the run ended before its worker could be killed"
    assert 300 <= killed["step"] < 3000
    assert not killed["train_running"]  # it died with its worker (PR_SET_PDEATHSIG)
    assert counts["finished"] == 1
    assert rows(run_dir) == alone
    assert len(alone) == 10


def _interrupt_after_first_checkpoint(run_dir, sent, timeout=120.0):
    """Ctrl-C to this process (the sweep's driver) once the run holds a checkpoint."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not (run_dir / "checkpoint.npz").exists():
        time.sleep(0.02)
    sent["step"] = sweep_ray.last_step(run_dir)
    os.kill(os.getpid(), signal.SIGINT)


@needs_ray
def test_ctrl_c_stops_ray_runs_with_a_checkpoint_and_a_rerun_finishes_them_exactly(
        ray_local, hopper_alone, tmp_path):
    spec, name, alone = hopper_alone
    run_dir, sent = tmp_path / "ray" / name, {}
    thread = threading.Thread(target=_interrupt_after_first_checkpoint, args=(run_dir, sent),
                              daemon=True)
    thread.start()
    counts = run_sweep(spec, tmp_path / "ray", backend="ray")
    thread.join(timeout=5)
    assert counts["stopped"] == 1, counts
    assert sent["step"] < 3000
    stopped_at = int(checkpoint.load(run_dir / "checkpoint.npz")[0]["loop.counters"][0])
    assert 300 <= stopped_at < 3000  # stopped mid-run, by the train process itself
    assert run_sweep(spec, tmp_path / "ray", backend="ray")["finished"] == 1
    assert rows(run_dir) == alone


@needs_ray
def test_every_node_must_read_the_drivers_marker(ray_local, tmp_path):
    assert sweep_ray.check_shared_out(ray_local, tmp_path) == 1
    assert not (tmp_path / sweep_ray.MARKER).exists()
    path, token = sweep_ray.write_marker(tmp_path)
    path.write_text("another filesystem's marker\n")
    with pytest.raises(SweepError, match=r"node 127\.0\.0\.1 .*cannot read .*--out must be "
                       "on a filesystem every node sees"):
        sweep_ray.probe_nodes(ray_local, path, token)
    path.unlink()
    with pytest.raises(SweepError, match="cannot read"):
        sweep_ray.probe_nodes(ray_local, path, token)


def test_without_ray_the_backend_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(SweepError, match=r"pip install -e '\.\[ray\]'"):
        sweep_ray.import_ray(local=False)
