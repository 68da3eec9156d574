"""Events the practice loop yields (Algorithm 2 as a stream). The loop owns no I/O: the CLI writes
these to JSONL, the server's job runner stores them in SQLite and forwards them to the browser."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Event:
    def to_dict(self) -> dict[str, Any]:
        return {"type": type(self).__name__, **asdict(self)}


@dataclass(frozen=True)
class Pretrained(Event):
    updates: int
    losses: dict[str, float]
    wall_s: float
    cached: bool = False  # the policy was loaded from the pretrained cache, not trained again
    processes: int = 1  # the processes its updates ran on (2: split, core/split_update.py)


@dataclass(frozen=True)
class EpisodeEnded(Event):
    episode: int  # 1-based practice episode index
    commanded_goal: int
    start_state: int
    end_state: int
    reached: bool
    ret: float
    steps: int
    entropy: float  # bits, of the practice density after this episode
    density: list[int]  # visit counts per goal state (rho)
    human_resets: int
    env_steps: int
    updates: int
    wall_s: float
    # The episode's state observations, its start state first then one per step ((steps + 1, D)
    # float32): what an episode replay is made of. Not part of to_dict(): JSON consumers (the CLI's
    # JSONL, the stored episode fields) keep the episode's figures, the server keeps a compact replay.
    states: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        del data["states"]
        return data


@dataclass(frozen=True)
class ResetDue(Event):
    episode: int
    episodes_since_last: int
    reason: str | None = None  # why the loop asks, shown to the operator; None: the fixed schedule


@dataclass(frozen=True)
class ResetDone(Event):
    episode: int
    human_resets: int


@dataclass(frozen=True)
class SetupDue(Event):
    """An evaluation task's start state, for a human to set on an env that cannot place its scene
    itself (no RESET_TO capability: a robot). Asked again, with `reason`, while the robot's own
    reading disagrees."""

    episode: int  # practice episodes done
    goal_state: int
    label: str  # the goal state in words: "slider open · cabinet closed"
    attempt: int  # 1, then 2, 3, ... while the robot reads another state
    reading: int  # the goal state the robot reads when asked
    reason: str | None = None  # why it is asked again


@dataclass(frozen=True)
class EpisodeAborted(Event):
    """A practice episode the env failed under (core.interfaces.EnvFault): its data are kept out of
    the replay buffer, the density and the task graph, and the next episode takes its index."""

    episode: int  # the index it would have had
    commanded_goal: int
    start_state: int
    steps: int  # steps it ran before the fault
    reason: str


@dataclass(frozen=True)
class RobotLost(Event):
    """The env's robot stopped answering (or restarted): the run waits for it, reconnecting."""

    episode: int
    reason: str
    restarted: bool


@dataclass(frozen=True)
class RobotBack(Event):
    """The robot answers again after `down_s` seconds; `restarted`: a new session, the scene unknown
    (a human reset follows)."""

    episode: int
    restarted: bool
    down_s: float


@dataclass(frozen=True)
class TaskResult:
    start: int
    goal: int
    success: bool
    path: list[int]  # goal states actually visited, start first
    subgoals: list[int]  # sub-goals commanded, in order
    path_length: int  # number of sub-goals commanded


@dataclass(frozen=True)
class Evaluated(Event):
    episode: int
    success_rate: float
    path_length: float
    tasks: list[TaskResult] = field(default_factory=list)


@dataclass(frozen=True)
class Checkpointed(Event):
    episode: int
    path: str


@dataclass(frozen=True)
class Finished(Event):
    summary: dict[str, Any]
