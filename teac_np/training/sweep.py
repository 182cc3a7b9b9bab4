"""``teac-np sweep``: every run of a spec, each an ordinary run directory, resumable.

Each run is one ``teac-np train`` process (``runner.py``), so a sweep's run is the same run
typed by hand: same files, same numbers, and ``eval``, ``plot`` and ``--resume`` work on
it. The local backend keeps ``workers`` such processes going; the Ray backend
(``sweep_ray.py``) hands each to a Ray task. ``sweep.json`` beside the runs records the
spec, every run's state (pending, running, finished, stopped, failed with its error) and
the commits of the code that made it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

from teac_np.training.checkpoint_checks import parse_json
from teac_np.training.provenance import recorded_commits
from teac_np.training.rundir import RunLock
from teac_np.training.runner import (
    SweepError,
    last_error_line,
    outcome,
    start_run,
)
from teac_np.training.sweep_spec import SpecError, expand, load_spec

FORMAT = 1
STATES = ("pending", "running", "finished", "stopped", "failed")

# --- the sweep's record ---------------------------------------------------------------


@dataclasses.dataclass
class Sweep:
    """The runs of a spec under ``out`` and their states (``sweep.json``)."""

    spec_path: Path
    out: Path
    spec: dict
    runs: list
    record: dict

    @classmethod
    def open(cls, spec_path, out):
        spec_path, out = Path(spec_path), Path(out)
        spec = load_spec(spec_path)
        runs = expand(spec, str(spec_path))
        record = {"format": FORMAT, "spec_file": str(spec_path), "spec": spec,
                  "runs": {r.name: {"state": "pending", "config": r.config.to_dict()}
                           for r in runs}}
        path = out / "sweep.json"
        if path.exists():
            record = _merge_record(path, record)
        return cls(spec_path, out, spec, runs, record)

    def state(self, name):
        return self.record["runs"][name]["state"]

    def set(self, name, state, error=None, **extra):
        entry = self.record["runs"][name]
        entry["state"] = state
        entry.pop("error", None)
        if error:
            entry["error"] = error
        entry.update(extra)
        commits = recorded_commits(self.out / name)
        if commits:
            entry["code_commits"] = commits
        self.save()

    def save(self):
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = self.out / "sweep.json.tmp"
        tmp.write_text(json.dumps(self.record, indent=2, default=str) + "\n")
        os.replace(tmp, self.out / "sweep.json")

    def todo(self, retry_failed=False):
        """Runs to start now: all but the finished ones (and the failed, unless retried)."""
        skip = {"finished"} | (set() if retry_failed else {"failed"})
        return [r for r in self.runs if self.state(r.name) not in skip]

    def counts(self):
        states = [self.state(r.name) for r in self.runs]
        return {s: states.count(s) for s in STATES}


def _merge_record(path, fresh):
    """The saved record, after checking it holds the same runs as the spec."""
    try:
        saved = parse_json(path.read_bytes())
        runs = saved["runs"]
        if not isinstance(runs, dict):
            raise TypeError("runs is not a table")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SweepError(f"{path}: not a sweep record ({exc})") from None
    if set(runs) != set(fresh["runs"]):
        extra = sorted(set(runs) ^ set(fresh["runs"]))[0]
        raise SweepError(f"{path} was made from another spec (run {extra} is in one and not "
                         "the other); use another --out")
    for name, entry in fresh["runs"].items():
        if not isinstance(runs[name], dict):
            raise SweepError(f"{path}: run {name}'s entry is not a table ({runs[name]!r:.60})")
        if runs[name].get("config") != entry["config"]:
            raise SweepError(f"{path}: run {name} has another config in this spec; use "
                             "another --out")
        state = runs[name].get("state")
        entry.update({k: v for k, v in runs[name].items() if k != "config"})
        entry["state"] = state if state in STATES else "pending"
    return fresh


# --- the local backend ----------------------------------------------------------------


class LocalPool:
    """Up to ``workers`` train processes at once; a progress line every ``every`` seconds."""

    def __init__(self, sweep, workers, every=10.0, stream=sys.stdout):
        self.sweep, self.workers, self.every, self.stream = sweep, workers, every, stream
        self.running = {}  # name -> (Popen, reader thread, progress dict)
        self.stopping = False

    def _on_sigint(self, signum, frame):
        self.stopping = True
        for proc, _, _ in self.running.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)

    def run(self, retry_failed=False):
        queue = list(self.sweep.todo(retry_failed))
        old = signal.signal(signal.SIGINT, self._on_sigint)
        last = 0.0
        try:
            while (queue and not self.stopping) or self.running:
                while queue and not self.stopping and len(self.running) < self.workers:
                    self._start(queue.pop(0))
                self._reap()
                if time.monotonic() - last >= self.every:
                    self._display()
                    last = time.monotonic()
                time.sleep(0.2)
        finally:
            signal.signal(signal.SIGINT, old)
        self._display()
        return self.sweep.counts()

    def _start(self, run):
        run_dir = self.sweep.out / run.name
        proc = start_run(run, run_dir)
        progress = {"step": 0, "sps": 0.0, "err": []}
        reader = threading.Thread(target=_read_progress, args=(proc, progress), daemon=True)
        reader.start()
        self.running[run.name] = (proc, reader, progress)
        self.sweep.set(run.name, "running", pid=proc.pid)

    def _reap(self):
        for name, (proc, reader, progress) in list(self.running.items()):
            if proc.poll() is None:
                continue
            reader.join(timeout=5)
            state, error = outcome(proc.returncode, last_error_line("".join(progress["err"])),
                                   self.stopping)
            self.sweep.set(name, state, error)
            del self.running[name]
            if state == "failed":
                print(f"sweep: {name} failed: {error}", file=self.stream, flush=True)

    def _display(self):
        counts = self.sweep.counts()
        rate = sum(p["sps"] for _, _, p in self.running.values())
        steps = ", ".join(f"{name} {p['step']:,}" for name, (_, _, p) in self.running.items())
        print(f"sweep {self.sweep.out}: {counts['finished']}/{len(self.sweep.runs)} finished, "
              f"{len(self.running)} running ({steps or '-'}), {counts['failed']} failed; "
              f"{rate:.0f} env-steps/s", file=self.stream, flush=True)


def _read_progress(proc, progress):
    """Follow a train process's ``progress step=… sps=…`` lines; keep its stderr."""
    err_thread = threading.Thread(target=lambda: progress["err"].extend(proc.stderr),
                                  daemon=True)
    err_thread.start()
    for line in proc.stdout:
        if line.startswith("progress "):
            fields = dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)
            try:
                progress["step"], progress["sps"] = int(fields["step"]), float(fields["sps"])
            except (KeyError, ValueError):
                pass
    err_thread.join(timeout=5)


def run_sweep(spec_path, out, workers=None, backend="local", address=None,
              retry_failed=False, every=10.0, stream=sys.stdout):
    """Run (or resume) every run of a spec under ``out``; returns the counts of each state."""
    sweep = Sweep.open(spec_path, out)
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    with RunLock(sweep.out, name="sweep.lock", holder="sweep"):
        for run in sweep.runs:  # a driver that died left runs marked running
            if sweep.state(run.name) == "running":
                sweep.record["runs"][run.name]["state"] = "stopped"
        sweep.save()
        if backend == "ray":
            from teac_np.training.sweep_ray import run_ray

            return run_ray(sweep, address, retry_failed, stream)
        pool = LocalPool(sweep, workers or os.cpu_count() or 1, every, stream)
        return pool.run(retry_failed)


__all__ = ["run_sweep", "Sweep", "SweepError", "SpecError"]
