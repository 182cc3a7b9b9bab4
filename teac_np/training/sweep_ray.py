"""The Ray backend of ``teac-np sweep``: each run is a Ray Core task using one CPU.

The task calls :func:`teac_np.training.runner.execute`, which starts the run's ``teac-np
train`` process (``--resume`` when the run directory holds a checkpoint). Ray does the
scheduling and the fault tolerance: a task whose worker or node dies is retried
(``max_retries``), the train process dies with its worker (``PR_SET_PDEATHSIG``), and the
retry resumes from the run's last checkpoint. The driver only waits (``ray.wait``), records
each run's state in ``sweep.json`` and prints a progress line now and then.

Without ``--address`` a local Ray instance is started with this machine's cores, bound to
the loopback address. With ``--address`` the runs go to that cluster, whose every node must
see ``--out`` (a shared filesystem) and have teac-np installed: :func:`check_shared_out`
checks the first at start.
"""

from __future__ import annotations

import csv
import os
import secrets
import signal
import sys
import time
from pathlib import Path

from teac_np.training.runner import SweepError

MAX_RETRIES = 3  # retries of a task whose worker (or node) died
PROBE_TIMEOUT_S = 120.0
MARKER = ".sweep-marker"
INSTALL_HINT = "pip install -e '.[ray]'"


def import_ray(local):
    """The ``ray`` module, or a one-line SweepError when it is not installed.

    For a local instance, Ray is told to use the loopback address for every one of its
    servers (Ray reads ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` when imported; off, a node's
    address is 127.0.0.1 and nothing listens on another interface).
    """
    if local:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError:
        raise SweepError(f"--backend ray needs Ray: {INSTALL_HINT}") from None
    return ray


def start_ray(ray, address):
    """Connect to ``address``, or start a local instance on loopback (unless connected)."""
    if ray.is_initialized():
        return
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=os.cpu_count() or 1, _node_ip_address="127.0.0.1",
                 include_dashboard=False)


# --- the tasks ------------------------------------------------------------------------


def run_task(name, config, run_dir):
    """One run, in a Ray worker: rebuild its config from a plain dict and execute it.

    Ray's ``cancel`` interrupts a task through Python's SIGINT handler, which a worker
    lacks when its driver was started with SIGINT ignored (``nohup``, ``cmd &`` in a
    script): the handler is put back first, or a cancelled run would go on to its end.
    """
    from teac_np.training.ppo_config import any_from_dict
    from teac_np.training.runner import execute
    from teac_np.training.sweep_spec import Run

    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    return execute(Run(name, {}, any_from_dict(config)), Path(run_dir))


def read_marker(path):
    """The token in the marker file as this node sees it (None when it cannot be read)."""
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


# --- the shared-filesystem check ------------------------------------------------------


def write_marker(out):
    """Write a fresh random token to ``out/.sweep-marker``; returns (path, token)."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    path = out / MARKER
    path.write_text(token + "\n")
    return path, token


def probe_nodes(ray, path, token, timeout=PROBE_TIMEOUT_S):
    """Check that every alive node reads ``token`` from ``path`` (a task pinned to each)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    probe = ray.remote(num_cpus=0, max_retries=0)(read_marker)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = [probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
        n["NodeID"], soft=False)).remote(str(path)) for n in nodes]
    try:
        seen = ray.get(refs, timeout=timeout)
    except ray.exceptions.GetTimeoutError:
        raise SweepError(f"the shared-filesystem check got no answer from every node in "
                         f"{timeout:.0f} s") from None
    for node, value in zip(nodes, seen, strict=True):
        if value != token:
            raise SweepError(f"node {node['NodeManagerAddress']} ({node['NodeID'][:12]}) "
                             f"cannot read {path}: --out must be on a filesystem every "
                             "node sees")
    return len(nodes)


def check_shared_out(ray, out):
    """:func:`probe_nodes` with a fresh marker under ``out``, removed afterwards."""
    path, token = write_marker(out)
    try:
        return probe_nodes(ray, path, token)
    finally:
        path.unlink(missing_ok=True)


# --- the driver -----------------------------------------------------------------------


def last_step(run_dir):
    """The step of the last row of a run's ``progress.csv`` (0 when it has none)."""
    try:
        with open(Path(run_dir) / "progress.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        return int(rows[-1]["step"]) if rows else 0
    except (OSError, KeyError, ValueError):
        return 0


class RayDriver:
    """Submit a task per run, then record each run's state as its task ends."""

    def __init__(self, ray, sweep, stream=sys.stdout, every=10.0, max_retries=MAX_RETRIES):
        self.ray, self.sweep, self.stream, self.every = ray, sweep, stream, every
        self.task = ray.remote(num_cpus=1, max_retries=max_retries)(run_task)
        self.pending = {}  # ObjectRef -> run name
        self.stopping = self.cancelled = False
        self.rate_mark = (time.monotonic(), 0)

    def _on_sigint(self, signum, frame):
        if self.cancelled:  # a second Ctrl-C: end the workers now (runs keep their last
            for ref in list(self.pending):  # evaluation's checkpoint)
                self.ray.cancel(ref, force=True)
        self.stopping = True

    def run(self, retry_failed=False):
        old = signal.signal(signal.SIGINT, self._on_sigint)
        last = time.monotonic()
        try:
            for run in self.sweep.todo(retry_failed):
                ref = self.task.remote(run.name, run.config.to_dict(),
                                       str(self.sweep.out / run.name))
                self.pending[ref] = run.name
                self.sweep.set(run.name, "running")
            while self.pending:
                done, _ = self.ray.wait(list(self.pending), num_returns=1, timeout=0.5)
                for ref in done:
                    self._record(ref)
                if self.stopping and not self.cancelled:
                    self._cancel()
                if time.monotonic() - last >= self.every:
                    self._display()
                    last = time.monotonic()
        finally:
            signal.signal(signal.SIGINT, old)
        self._display()
        return self.sweep.counts()

    def _cancel(self):
        """Ctrl-C: Ray raises KeyboardInterrupt in each running task (``execute`` passes it
        to the train process, which checkpoints) and drops the queued ones."""
        self.cancelled = True
        print("sweep: stopping every run at a step boundary (with a checkpoint)",
              file=self.stream, flush=True)
        for ref in self.pending:
            self.ray.cancel(ref, force=False)

    def _record(self, ref):
        name = self.pending.pop(ref)
        try:
            state, error = self.ray.get(ref)
        except self.ray.exceptions.TaskCancelledError:
            state, error = "stopped", "stopped"
        except self.ray.exceptions.RayError as exc:
            text = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
            state, error = "failed", f"Ray: {text[-1].strip() if text else type(exc).__name__}"
        if self.cancelled and state == "failed" and error.startswith("Ray:"):
            state = "stopped"
        self.sweep.set(name, state, error)
        if state == "failed":
            print(f"sweep: {name} failed: {error}", file=self.stream, flush=True)

    def _display(self):
        counts = self.sweep.counts()
        names = sorted(self.pending.values())
        steps = {name: last_step(self.sweep.out / name) for name in names}
        busy = ", ".join(f"{name} {step:,}" for name, step in steps.items() if step)
        now, total = time.monotonic(), sum(steps.values())
        t0, s0 = self.rate_mark
        rate = max(total - s0, 0) / max(now - t0, 1e-9)
        self.rate_mark = (now, total)
        print(f"sweep {self.sweep.out} (ray): {counts['finished']}/{len(self.sweep.runs)} "
              f"finished, {len(names)} submitted ({busy or 'no evaluation yet'}), "
              f"{counts['failed']} failed; ~{rate:.0f} env-steps/s (from progress.csv)",
              file=self.stream, flush=True)


def run_ray(sweep, address, retry_failed, stream, every=10.0, max_retries=MAX_RETRIES):
    """Run the sweep's remaining runs as Ray tasks; returns the counts of each state."""
    if not sweep.todo(retry_failed):
        return sweep.counts()
    ray = import_ray(local=not address)
    owned = not ray.is_initialized()  # started here, so shut down here
    try:
        start_ray(ray, address)
        nodes = check_shared_out(ray, sweep.out)
        print(f"sweep: Ray with {nodes} node(s), {ray.cluster_resources().get('CPU', 0):.0f} "
              "CPUs; every node sees --out", file=stream, flush=True)
        return RayDriver(ray, sweep, stream, every, max_retries).run(retry_failed)
    except KeyboardInterrupt:  # Ctrl-C before the driver's own handler was in place
        raise SweepError("stopped while Ray was starting; no run was started") from None
    finally:
        if owned:
            ray.shutdown()
