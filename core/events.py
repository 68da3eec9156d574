"""Events the practice loop yields (Algorithm 2 as a stream). The loop owns no I/O: the CLI writes
these to JSONL, the server's job runner stores them in SQLite and forwards them to the browser."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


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


@dataclass(frozen=True)
class ResetDue(Event):
    episode: int
    episodes_since_last: int
    reason: str | None = None  # why a human is asked, for the operator; None = the fixed schedule


@dataclass(frozen=True)
class ResetDone(Event):
    episode: int
    human_resets: int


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
