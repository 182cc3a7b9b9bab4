"""One run of a sweep: its ``teac-np train`` process, and what its exit means.

A run is started as ``teac-np train --out DIR`` with the run's whole config as flags, or
``teac-np train --resume DIR`` when DIR holds a checkpoint, so a sweep's run is the run a
user would type, with the same files and numbers. A peer's run (``algo = "sb3-sac"``) is
``python -m teac_np.bench.peer_train --out DIR`` with its flags, made again from the start
when it was stopped. Both backends use these functions: the
local pool (``sweep.py``) starts and watches the processes itself, a Ray task
(``sweep_ray.py``) calls :func:`execute`.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

from teac_np.training.peer_config import PeerConfig
from teac_np.training.progress import EXIT_STOPPED

_PR_SET_PDEATHSIG = 1


class SweepError(ValueError):
    """A sweep that cannot start (spec, directory, or another sweep's state)."""


# --- one run --------------------------------------------------------------------------


def train_argv(run, run_dir):
    """The ``teac-np train`` command of a run: resume if it has a checkpoint, else new. A
    peer's run is the peer runner's command, always new (a peer run cannot resume)."""
    if isinstance(run.config, PeerConfig):
        return [sys.executable, "-m", "teac_np.bench.peer_train", "--progress", "lines",
                "--out", str(run_dir), *run.config.flags()]
    base = [sys.executable, "-m", "teac_np.cli", "train", "--progress", "lines"]
    if (run_dir / "checkpoint.npz").exists():
        return [*base, "--resume", str(run_dir)]
    return [*base, "--out", str(run_dir), *config_flags(run.config)]


def config_flags(config):
    """Flags that rebuild ``config`` exactly (every field, so no default is relied on)."""
    flags = ["--variant", config.variant]
    for name, value in config.to_dict().items():
        flag = "--" + name.replace("_", "-")
        if name == "variant" or value is None:
            continue
        if isinstance(value, bool):
            flags.append(flag if value else "--no-" + flag[2:])
        elif isinstance(value, list):
            flags += [flag, *(str(v) for v in value)]
        else:
            flags += [flag, repr(value) if isinstance(value, float) else str(value)]
    return flags


def clear_partial(run_dir, peer=False):
    """A run directory without a checkpoint holds nothing to resume: start it afresh. A
    peer's run never resumes, so its directory is cleared whatever it holds."""
    if peer or not (run_dir / "checkpoint.npz").exists():
        for name in ("progress.csv", "config.json"):
            (run_dir / name).unlink(missing_ok=True)


def _die_with_parent():
    """In the child: SIGKILL when the parent dies (Linux), so no run outlives its worker;
    and SIGINT unblocked, which a Ray worker blocks and a child would inherit (the train
    process could then not be stopped at a step boundary)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def start_run(run, run_dir):
    """Start the run's train process; returns the Popen (stdout, stderr as text pipes)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    clear_partial(run_dir, peer=isinstance(run.config, PeerConfig))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    return subprocess.Popen(train_argv(run, run_dir), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_die_with_parent if sys.platform == "linux" else None)


def outcome(returncode, stderr_tail, stopping):
    """(state, error) of a finished train process."""
    if returncode == 0:
        return "finished", None
    if returncode == EXIT_STOPPED or returncode < 0 or (stopping and returncode != 2):
        why = f"killed by signal {-returncode}" if returncode < 0 else "stopped"
        return "stopped", why
    return "failed", stderr_tail or f"exit code {returncode}"


def last_error_line(text):
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else ""


def execute(run, run_dir):
    """Run one run to its end in a child process (for backends without a driver loop).

    A KeyboardInterrupt in the caller (Ctrl-C, or Ray cancelling the task) is passed on to
    the child as SIGINT: it stops at a step boundary with a checkpoint, and the run is
    "stopped" (a later execute resumes it).
    """
    proc = start_run(run, run_dir)
    try:
        err = _stderr_at_exit(proc)
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate()
        return outcome(proc.returncode, last_error_line(err), True)
    return outcome(proc.returncode, last_error_line(err), False)


def _stderr_at_exit(proc):
    """Wait for the process (its stdout dropped). Ray's ``cancel`` raises its interrupt
    without a signal, so a wait blocked on the pipes sees it only when the child next
    writes (every 1000 steps); waking every second bounds that delay."""
    while True:
        try:
            return proc.communicate(timeout=1.0)[1]
        except subprocess.TimeoutExpired:
            continue
