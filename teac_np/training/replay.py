"""A preallocated ring buffer of transitions with uniform minibatch sampling.

The done flag stored is ``terminated`` only: an episode cut by a time limit (``truncated``)
did not reach a terminal state, so its last transition must bootstrap (Eq. 41's (1 − d)).
"""

from __future__ import annotations

import numpy as np


class ReplayBuffer:
    """Capacity-bounded storage of (s, a, r, s', d); the oldest transitions are overwritten."""

    FIELDS = ("obs", "act", "rew", "next_obs", "done")

    def __init__(self, obs_dim, act_dim, capacity, dtype=np.float32):
        capacity = int(capacity)
        if capacity <= 0:
            raise ValueError(f"buffer capacity must be > 0, got {capacity}")
        self.capacity, self.obs_dim, self.act_dim = capacity, int(obs_dim), int(act_dim)
        self.obs = np.zeros((capacity, obs_dim), dtype=dtype)
        self.act = np.zeros((capacity, act_dim), dtype=dtype)
        self.rew = np.zeros(capacity, dtype=dtype)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=dtype)
        self.done = np.zeros(capacity, dtype=dtype)
        self.ptr = 0
        self.size = 0

    def add(self, obs, act, rew, next_obs, terminated):
        """Store one transition; ``terminated`` (not ``truncated``) is the done flag."""
        i = self.ptr
        self.obs[i] = obs
        self.act[i] = act
        self.rew[i] = rew
        self.next_obs[i] = next_obs
        self.done[i] = float(terminated)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size, rng):
        """A uniform minibatch ``(s, a, r, s', d)`` drawn with the run's generator."""
        if batch_size > self.size:
            raise ValueError(f"cannot sample {batch_size} transitions from a buffer holding "
                             f"{self.size}")
        idx = rng.integers(0, self.size, size=batch_size)
        return (self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.done[idx])

    @property
    def nbytes(self):
        return sum(getattr(self, f).nbytes for f in self.FIELDS)

    def state(self):
        """The filled part of the buffer and its pointers, for a checkpoint."""
        n = self.size
        out = {f"buffer.{f}": getattr(self, f)[:n] for f in self.FIELDS}
        out["buffer.ptr"] = np.array(self.ptr, dtype=np.int64)
        return out

    def load_state(self, state):
        n = state["buffer.obs"].shape[0]
        if n > self.capacity:
            raise ValueError(f"checkpoint buffer holds {n} transitions, capacity is "
                             f"{self.capacity}")
        for f in self.FIELDS:
            getattr(self, f)[:n] = state[f"buffer.{f}"]
        self.size = n
        self.ptr = int(state["buffer.ptr"])
