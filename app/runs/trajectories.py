"""An episode's replay, compact: from the state observations the practice loop emits
(core.events.EpisodeEnded.states) to the joint positions a 3D view needs, and to the bytes stored.

A replay draws the kitchen, so it keeps only what poses it: the arm's 9 joint positions and the k
elements' positions (sim/layout.py), as float32, at most `MAX_FRAMES` states an episode (every
`stride`-th, the last always kept). An episode of T = 200 steps over two elements is then 67 frames ×
11 floats: about 3 kB (docs/server.md, "Episode replay").
"""
from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from core.events import EpisodeEnded, Event
from sim.layout import ROBOT_QPOS, theta_slice

STEP_S = 0.08  # sim.env's dt: 40 substeps of 2 ms (tests/test_episode_replay.py holds it to the env's)
MAX_FRAMES = 100  # states kept of an episode; T = 200 steps of 0.08 s are then shown at ≥ 4 frames/s
ARM_JOINTS = ROBOT_QPOS.stop - ROBOT_QPOS.start


@dataclass(frozen=True)
class Trajectory:
    """Frames of an episode: `frames[:, :9]` the arm's joint positions, `frames[:, 9:]` the
    elements' (in the run's element order); frame i is the state after i·stride steps (the last
    frame is the episode's last state)."""

    stride: int
    frames: np.ndarray  # (n, 9 + k) float32

    @classmethod
    def of_states(cls, states: np.ndarray, k: int) -> Trajectory:
        """From (steps + 1, D) state observations over k elements."""
        states = np.asarray(states)
        stride = max(1, -(-len(states) // MAX_FRAMES))
        kept = np.unique(np.r_[np.arange(0, len(states), stride), len(states) - 1])
        frames = np.concatenate([states[kept, ROBOT_QPOS], states[kept, theta_slice(k)]], axis=1)
        return cls(stride, frames.astype(np.float32))

    @property
    def arm(self) -> np.ndarray:
        return self.frames[:, :ARM_JOINTS]

    @property
    def elements(self) -> np.ndarray:
        return self.frames[:, ARM_JOINTS:]

    def to_bytes(self) -> bytes:
        """The frames as .npy bytes: they say their own shape and dtype."""
        buffer = io.BytesIO()
        np.save(buffer, self.frames, allow_pickle=False)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, stride: int, data: bytes) -> Trajectory:
        return cls(stride, np.load(io.BytesIO(data), allow_pickle=False))


def episode_trajectory(event: Event, k: int) -> Trajectory | None:
    """The replay of an EpisodeEnded that carries its states (over k elements); None for any other event."""
    if isinstance(event, EpisodeEnded) and event.states is not None:
        return Trajectory.of_states(event.states, k)
    return None
