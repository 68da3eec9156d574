"""The replay buffer of Algorithm 2: the relabelled demonstrations, then every practice episode's
transitions, sampled uniformly for AWAC updates (appendix: capacity 500,000).

A numpy ring buffer: once full, the oldest transitions are overwritten first. Observations are
concat(state, goal encoding) as the agents take them; `done` marks a terminal (commanded goal reached),
never a time-limit truncation.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

FIELDS = ("obs", "action", "reward", "next_obs", "done")


class ReplayBuffer:
    def __init__(self, obs_dim: int, act_dim: int, capacity: int = 500_000) -> None:
        if capacity < 1 or obs_dim < 1 or act_dim < 1:
            raise ValueError(f"capacity, obs_dim and act_dim must be >= 1; got {capacity}, {obs_dim}, {act_dim}")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.ptr = 0  # next slot to write
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray | float, next_obs: np.ndarray,
            done: np.ndarray | bool) -> None:
        """Store one transition (obs of shape (obs_dim,)) or a batch (obs of shape (N, obs_dim))."""
        batch = {name: np.asarray(x, np.float32) for name, x in zip(FIELDS, (obs, action, reward, next_obs, done))}
        if batch["obs"].ndim == 1:
            batch = {name: a[None] for name, a in batch.items()}  # one transition: a batch of 1
        n = batch["obs"].shape[0] if batch["obs"].ndim == 2 else -1
        want = {"obs": (n, self.obs_dim), "action": (n, self.act_dim), "reward": (n,),
                "next_obs": (n, self.obs_dim), "done": (n,)}
        bad = [f"{name} {batch[name].shape} (want {w})" for name, w in want.items() if batch[name].shape != w]
        if bad:
            raise ValueError(f"transition shapes do not match obs_dim={self.obs_dim}, act_dim={self.act_dim}: "
                             + ", ".join(bad))
        if n > self.capacity:  # only the newest `capacity` survive anyway
            batch = {name: a[-self.capacity:] for name, a in batch.items()}
            n = self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        for name, a in batch.items():
            getattr(self, name)[idx] = a
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Uniform minibatch (with replacement) as float32 tensors: obs (B, D), action (B, A),
        reward (B,), next_obs (B, D), done (B,)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, batch_size)
        return {name: torch.from_numpy(getattr(self, name)[idx]) for name in FIELDS}

    def save(self, path: str | Path) -> Path:
        """Write the filled part to an .npz atomically (temp file in the same folder + os.replace), so a
        crash mid-write leaves the previous file intact. Uncompressed: 500k transitions compress
        slowly and barely (float state noise)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        order = self._chronological()
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **{name: getattr(self, name)[order] for name in FIELDS})
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def load(self, path: str | Path) -> None:
        """Replace the contents with a file written by `save` (oldest first). A file holding more than
        this buffer's capacity keeps its newest transitions."""
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in FIELDS if k not in z]
            if missing:
                raise ValueError(f"{path} is not a replay buffer file (missing {missing})")
            data = {k: z[k] for k in FIELDS}
        self.ptr = self.size = 0
        self.add(**data)

    def _chronological(self) -> np.ndarray:
        """Indices of the stored transitions, oldest first."""
        start = self.ptr if self.size == self.capacity else 0
        return (start + np.arange(self.size)) % self.capacity
