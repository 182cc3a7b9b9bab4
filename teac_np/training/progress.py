"""What a training run shows while it runs: a tqdm bar, or plain progress lines for a sweep's
driver, and the Ctrl-C flag that stops it at a step boundary."""

from __future__ import annotations

import signal
import time

LINE_EVERY = 1000  # environment steps between two progress lines
EXIT_STOPPED = 130  # a run stopped by Ctrl-C before its last step (the shell's code for SIGINT)


def install_sigint(handler):
    """Ctrl-C sets a flag checked between steps (only possible in the main thread)."""
    try:
        return signal.signal(signal.SIGINT, handler)
    except ValueError:
        return None


class ProgressLines:
    """``progress step=T total=N sps=R`` on stdout: the rate since the previous line (for a
    sweep's driver reading this run's output)."""

    def __init__(self, step):
        self.step, self.time = step, time.perf_counter()

    def report(self, step, total):
        now = time.perf_counter()
        rate = (step - self.step) / max(now - self.time, 1e-9)
        print(f"progress step={step} total={total} sps={rate:.1f}", flush=True)
        self.step, self.time = step, now


def progress_bar(enabled, total, initial):
    """A tqdm bar when ``enabled`` is True (not for "lines" or False)."""
    if not enabled or enabled == "lines":
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.05)
