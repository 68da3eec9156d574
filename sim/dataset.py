"""Play demonstrations as stored on disk (.npz): one continuous stream of toggles.

Arrays (N = steps, D = state dimension, A = 9 joint-velocity actions):
  observations (N, D) float32   state observation before the action (no goal in it)
  actions      (N, A) float32
  rewards      (N,)   float32   the sim's reward for the segment's target goal (appendix reward)
  next_observations (N, D) float32
  states       (N,)   int64     discretized goal state of next_observations
  segment      (N,)   int64     index of the toggle (demonstration) the step belongs to
Per segment (S = attempted toggles):
  seg_start, seg_end (S,) int64  step range [start, end)
  seg_from, seg_target (S,) int64 goal state at the start, goal state the toggle aims for
  seg_success  (S,)   bool      the target was reached (a changepoint was marked at seg_end - 1)
Changepoints (C): changepoint_step (C,) int64 and changepoint_state (C,) int64 — the step at which
the demonstrator marked a goal state as reached and which one; the first entry (step -1) is the
start state. Failed toggles have no changepoint.
Episodes (E): episode_start (E,) int64 — the first step of each episode of a recorded dataset (its
start state is a changepoint at that step - 1); scripted play is one episode per shard (one, [0],
unless it was made on several cores: sim.demos.generate_play), and files without the array are read so.
Metadata: elements (k,) str, goal_encoding str, source str ("scripted" | "minari" | "d4rl").
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np


@dataclass
class Demonstrations:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    states: np.ndarray
    segment: np.ndarray
    seg_start: np.ndarray
    seg_end: np.ndarray
    seg_from: np.ndarray
    seg_target: np.ndarray
    seg_success: np.ndarray
    changepoint_step: np.ndarray
    changepoint_state: np.ndarray
    elements: tuple[str, ...]
    source: str = "scripted"
    episode_start: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def goal_sequence(self) -> list[int]:
        """The changepoint labels in order: the goal states the play visited."""
        return [int(s) for s in self.changepoint_state]

    @property
    def goal_sequences(self) -> list[list[int]]:
        """The changepoint labels cut wherever a failed toggle lies between two of them, and where an
        episode begins. A failed toggle leaves an element astray and the next one starts from there,
        so the labels on either side (e.g. 0, then 3 after a half-opened slider) were never one
        demonstrated transition; counting them as one put edges such as 0 → 3 into the task graph
        that no skill can follow (measured: a practice run commanded 0 → 3 111 times, never reaching
        it). Between episodes the scene was reset, which is no skill either."""
        failed_ends = np.sort(self.seg_end[~self.seg_success] - 1)
        steps, labels = self.changepoint_step, self.goal_sequence
        # an episode's start changepoint is the last one at the step before its first step (an
        # episode that ended on reaching a goal has its own changepoint at that step too)
        episode_firsts = {int(i) for i in np.searchsorted(steps, self.episode_start[1:] - 1, side="right") - 1}
        sequences = [labels[:1]]
        for k in range(1, len(labels)):
            if (k in episode_firsts or np.searchsorted(failed_ends, steps[k - 1], side="right")
                    < np.searchsorted(failed_ends, steps[k])):
                sequences.append([])
            sequences[-1].append(labels[k])
        return sequences

    @classmethod
    def concatenate(cls, parts: "list[Demonstrations]") -> "Demonstrations":
        """`parts` one after another as the episodes of one dataset: step, segment and changepoint
        indices moved by what comes before each part."""
        if not parts:
            raise ValueError("nothing to concatenate")
        if len({p.elements for p in parts}) > 1:
            raise ValueError("the parts hold different elements")
        steps = np.cumsum([0] + [len(p) for p in parts[:-1]])
        segments = np.cumsum([0] + [len(p.seg_start) for p in parts[:-1]])
        joined = {}
        for f in fields(cls):
            if f.name in ("elements", "source"):
                continue
            moved = []
            for p, step0, seg0 in zip(parts, steps, segments):
                a = getattr(p, f.name)
                if f.name in ("seg_start", "seg_end", "changepoint_step", "episode_start"):
                    a = a + step0
                elif f.name == "segment":
                    a = a + seg0
                moved.append(a)
            joined[f.name] = np.concatenate(moved)
        return cls(**joined, elements=parts[0].elements, source=parts[0].source)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f.name: getattr(self, f.name) for f in fields(self)}
        arrays["elements"] = np.array(self.elements)
        arrays["source"] = np.array(self.source)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Demonstrations":
        with np.load(path, allow_pickle=False) as z:
            kw = {f.name: z[f.name] for f in fields(cls) if f.name not in ("elements", "source") and f.name in z}
            kw["elements"] = tuple(str(e) for e in z["elements"])
            kw["source"] = str(z["source"])
        return cls(**kw)
