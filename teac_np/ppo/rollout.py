"""One rollout of ``n_steps`` transitions, filled step by step, and its advantages.

What a step stores: the normalised state, the *unclipped* sample u (the environment gets
its clip), log π(u|s) and V(s) under the rollout's policy, the scaled reward, and two flags
kept apart, ``terminated`` (a true end: no value after it) and ``ended`` (terminated or
truncated: the next state is another episode's). At a truncation the value of the last
observation, V(s'), is stored in ``boot``: GAE bootstraps from it (``losses.gae``).
"""

from __future__ import annotations

import numpy as np

from teac_np.ppo import losses as L
from teac_np.training.checkpoint import CheckpointError, check_range

FIELDS = ("obs", "act", "logp", "val", "rew", "terminated", "ended", "boot")


class Rollout:
    """Arrays of ``n_steps`` rows and the position ``pos`` of the next step to fill."""

    def __init__(self, n_steps, obs_dim, act_dim):
        self.n_steps = int(n_steps)
        self.obs = np.zeros((n_steps, obs_dim))
        self.act = np.zeros((n_steps, act_dim))
        for name in FIELDS[2:]:
            setattr(self, name, np.zeros(n_steps))
        self.pos = 0

    @property
    def full(self):
        return self.pos == self.n_steps

    def add(self, obs, act, logp, val, rew, terminated, ended, boot=0.0):
        """Store one step at ``pos`` and advance it."""
        i = self.pos
        self.obs[i], self.act[i] = obs, act
        self.logp[i], self.val[i], self.rew[i] = logp, val, rew
        self.terminated[i], self.ended[i], self.boot[i] = terminated, ended, boot
        self.pos += 1

    def next_values(self, last_value):
        """V of the state after each step: the next row's value, ``last_value`` after the
        last row, and ``boot`` (V of the last observation) after a truncation."""
        nxt = np.append(self.val[1:], last_value)
        truncated = (self.ended > 0) & (self.terminated == 0)
        return np.where(truncated, self.boot, nxt)

    def advantages(self, last_value, gamma, lam):
        """The data of one update: the stored arrays with ``adv`` and ``ret`` (Eq. 11-12)."""
        adv, ret = L.gae(self.rew, self.val, self.next_values(last_value), self.terminated,
                         self.ended, gamma, lam)
        return {"obs": self.obs, "act": self.act, "logp": self.logp, "val": self.val,
                "adv": adv, "ret": ret}

    def state(self):
        arrays = {f"rollout.{name}": getattr(self, name).copy() for name in FIELDS}
        arrays["rollout.pos"] = np.array(self.pos, np.int64)
        return arrays

    def load_state(self, arrays, path="checkpoint"):
        """Restore; the position must lie in [0, n_steps) (a full rollout is never saved)."""
        pos = int(check_range(arrays["rollout.pos"], "rollout.pos", path, 0, self.n_steps,
                              high_open=True, why="the next row of the rollout"))
        check_flags(arrays, path)
        for name in FIELDS:
            getattr(self, name)[...] = arrays[f"rollout.{name}"]
        self.pos = pos


def check_flags(arrays, path="checkpoint"):
    """``rollout.terminated`` and ``rollout.ended`` 0 or 1, terminated only where ended."""
    for name in ("terminated", "ended"):
        check_range(arrays[f"rollout.{name}"], f"rollout.{name}", path, 0, 1, integral=True,
                    why="a flag")
    if np.any(arrays["rollout.terminated"] > arrays["rollout.ended"]):
        raise CheckpointError(f"{path}: rollout.terminated is set where rollout.ended is not")
