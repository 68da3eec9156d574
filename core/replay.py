"""The replay buffer of Algorithm 2: the relabelled demonstrations, then every practice episode's
transitions, sampled uniformly for AWAC updates (appendix: capacity 500,000).

A numpy ring buffer: once full, the oldest transitions are overwritten first. Observations are
concat(state, goal encoding) as the agents take them; `done` marks a terminal (commanded goal reached),
never a time-limit truncation. `horizon` is how many environment steps a transition spans: 1 for an
ordinary one, k for an n-step one (`n_step_returns`: its reward is the discounted sum of k rewards and
its next_obs the state k steps on, so the critic bootstraps with γ^k). `offline` marks the
demonstrations' transitions, so a batch can be drawn a given fraction from them and the rest from
practice (RLPD's symmetric sampling, `sample(demo_fraction=)`).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

FIELDS = ("obs", "action", "reward", "next_obs", "done", "horizon")


class ReplayBuffer:
    """`device`: where `sample` puts its minibatch tensors (the agent's device; the storage stays numpy
    in host memory)."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int = 500_000,
                 device: str | torch.device = "cpu") -> None:
        if capacity < 1 or obs_dim < 1 or act_dim < 1:
            raise ValueError(f"capacity, obs_dim and act_dim must be >= 1; got {capacity}, {obs_dim}, {act_dim}")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.device = torch.device(device)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.horizon = np.ones(capacity, np.float32)
        self.offline = np.zeros(capacity, bool)
        self._split: tuple[np.ndarray, np.ndarray] | None = None  # (offline, online) slots, made on demand
        self.ptr = 0  # next slot to write
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray | float, next_obs: np.ndarray,
            done: np.ndarray | bool, horizon: np.ndarray | float = 1.0,
            offline: np.ndarray | bool = False) -> None:
        """Store one transition (obs of shape (obs_dim,)) or a batch (obs of shape (N, obs_dim));
        `offline`: they are demonstrations (one flag for all, or one per row)."""
        given = (obs, action, reward, next_obs, done)  # horizon joins below: a scalar stands for every row
        batch = {name: np.asarray(x, np.float32) for name, x in zip(FIELDS[:len(given)], given, strict=True)}
        if batch["obs"].ndim == 1:
            batch = {name: a[None] for name, a in batch.items()}  # one transition: a batch of 1
        n = batch["obs"].shape[0] if batch["obs"].ndim == 2 else -1
        batch["horizon"] = (np.full(max(n, 0), horizon, np.float32) if np.ndim(horizon) == 0
                            else np.asarray(horizon, np.float32))
        want = {"obs": (n, self.obs_dim), "action": (n, self.act_dim), "reward": (n,),
                "next_obs": (n, self.obs_dim), "done": (n,), "horizon": (n,)}
        bad = [f"{name} {batch[name].shape} (want {w})" for name, w in want.items() if batch[name].shape != w]
        if bad:
            raise ValueError(f"transition shapes do not match obs_dim={self.obs_dim}, act_dim={self.act_dim}: "
                             + ", ".join(bad))
        flags = np.broadcast_to(np.asarray(offline, bool), (max(n, 0),))
        if n > self.capacity:  # only the newest `capacity` survive anyway
            batch = {name: a[-self.capacity:] for name, a in batch.items()}
            flags, n = flags[-self.capacity:], self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        for name, a in batch.items():
            getattr(self, name)[idx] = a
        self.offline[idx] = flags
        self._split = None
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator, demo_fraction: float = 0.0) -> dict[str, torch.Tensor]:
        """Minibatch (with replacement) as float32 tensors: obs (B, D), action (B, A), reward (B,),
        next_obs (B, D), done (B,), horizon (B,), on the buffer's device (on the CPU they share the
        gathered arrays' memory: no copy). Uniform over the buffer, or with `demo_fraction` > 0
        round(f·B) rows from the demonstrations and the rest from practice (uniform while the buffer
        holds only one of the two)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"demo_fraction must be in [0, 1], got {demo_fraction}")
        idx = self._indices(batch_size, rng, demo_fraction)
        batch = {name: torch.from_numpy(getattr(self, name)[idx]) for name in FIELDS}
        if self.device.type == "cpu":
            return batch
        return {name: t.pin_memory().to(self.device, non_blocking=True) for name, t in batch.items()}

    def _indices(self, batch_size: int, rng: np.random.Generator, demo_fraction: float) -> np.ndarray:
        if demo_fraction > 0.0:
            if self._split is None:
                flags = self.offline[:self.size]
                self._split = (np.flatnonzero(flags), np.flatnonzero(~flags))
            demos, practice = self._split
            if len(demos) and len(practice):
                n_demo = int(round(demo_fraction * batch_size))
                return np.concatenate([demos[rng.integers(0, len(demos), n_demo)],
                                       practice[rng.integers(0, len(practice), batch_size - n_demo)]])
        return rng.integers(0, self.size, batch_size)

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
                np.savez(f, **{name: getattr(self, name)[order] for name in (*FIELDS, "offline")})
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
            missing = [k for k in FIELDS if k not in z and k != "horizon"]
            if missing:
                raise ValueError(f"{path} is not a replay buffer file (missing {missing})")
            # files from before n-step returns: every horizon is 1; from before the demo flag: none is a demo
            data = {k: z[k] for k in (*FIELDS, "offline") if k in z}
        self.ptr = self.size = 0
        self.add(**data)

    def _chronological(self) -> np.ndarray:
        """Indices of the stored transitions, oldest first."""
        start = self.ptr if self.size == self.capacity else 0
        return (start + np.arange(self.size)) % self.capacity


def n_step_returns(rewards: np.ndarray, next_obs: np.ndarray, dones: np.ndarray, gamma: float,
                   n: int) -> dict[str, np.ndarray]:
    """One episode's transitions (in order) as n-step ones, for `ReplayBuffer.add(obs, action, **out)`:
    reward_t = Σ_{k<h} γ^k r_{t+k}, next_obs_t = next_obs_{t+h-1}, done_t = done_{t+h-1}, horizon_t = h,
    where h = n, or fewer where the episode reaches a terminal or ends (a time limit) first.

    Why (docs/design.md, "n-step returns on practice episodes only"): one-step targets move a 200-step task's value back one step
    per update, and the practice advantages hardly told episodes that reached their goal from those
    that did not; n steps of the episode's own rewards carry the outcome n times further per update.
    The returns are the behaviour policy's, so they are biased toward it off-policy; practice data
    comes from recent versions of the policy being trained, where that bias is smallest, so only it
    gets them (the demos keep one-step targets)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rewards, dones = np.asarray(rewards, np.float64), np.asarray(dones, bool)
    t_max = len(rewards)
    out = {"reward": np.zeros(t_max, np.float32), "next_obs": np.empty_like(np.asarray(next_obs, np.float32)),
           "done": np.zeros(t_max, np.float32), "horizon": np.zeros(t_max, np.float32)}
    for t in range(t_max):
        end = min(t + n, t_max)
        stop = t + int(np.argmax(dones[t:end])) if dones[t:end].any() else end - 1  # last step taken
        out["reward"][t] = np.sum(rewards[t:stop + 1] * gamma ** np.arange(stop + 1 - t))
        out["next_obs"][t] = next_obs[stop]
        out["done"][t] = float(dones[stop])
        out["horizon"][t] = stop + 1 - t
    return out
