"""What crosses the pipe between the server and a run's worker process (app/runs/worker.py).

The worker trains; the server is the one place that writes a run's status and publishes on SSE and
to viser. So the worker reports everything it learns (`ToServer`) and the server tells it what the
operator asked for (`ToWorker`). Every message is a small picklable dataclass: this module imports
neither torch nor MuJoCo, so the server can read them cheaply.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from app.robot.target import RobotTarget
from core.events import Event, ResetDue, SetupDue


@dataclass(frozen=True)
class LoopState:
    """What the server stores beside an event and cannot ask the loop for: the task graph's edges
    (core.graph.TaskGraph.edges()) and the goal state the robot is in."""

    current_state: int
    edges: list[dict[str, Any]]

    @classmethod
    def of(cls, loop: Any) -> LoopState:
        """The state of a core.practice.PracticeLoop (duck-typed: this module stays torch-free)."""
        return cls(int(loop.current_state), loop.graph.edges())


@dataclass(frozen=True)
class PracticeHistory:
    """What a run resumed without a checkpoint keeps of its stored practice: the arguments of
    core.practice.PracticeLoop.continue_after (its episodes as their stored fields)."""

    episodes: list[dict[str, Any]]
    human_resets: int
    episodes_since_reset: int
    current_state: int
    last_evaluation: tuple[float, float] | None


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to build and run one practice run."""

    run_id: int
    config: dict[str, Any]  # core.config.RunConfig as JSON
    work_dir: Path
    cache_dir: Path
    resume_from: Path | None
    torch_threads: int
    view_rate_hz: float | None  # send poses this often for the 3D view; None: no view is open
    history: PracticeHistory | None = None  # no checkpoint to resume from: go on after these episodes
    robot: RobotTarget | None = None  # practise on this robot (RunConfig.robot, resolved by the server)
    cores: int = 1  # what the run may use while nothing else runs (app.assembly.build_loop)


# -- worker → server ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Progress:
    phase: str  # "demos" | "pretrain"
    done: int
    total: int


@dataclass(frozen=True)
class Built:
    """The loop exists: its goal-state labels, the demonstrated task graph and the state."""

    goal_labels: list[str]
    elements: list[str]
    state: LoopState

    @classmethod
    def of(cls, loop: Any) -> Built:
        space = loop.task_space
        return cls([space.label(g) for g in range(space.n_goals)], list(space.elements), LoopState.of(loop))


@dataclass(frozen=True)
class LoopEvent:
    """A loop event; an EpisodeEnded comes without its states, made compact into `trajectory`
    (app.runs.trajectories.Trajectory) by the worker, so the pipe carries a few kB per episode."""

    event: Event
    state: LoopState
    trajectory: Any = None


@dataclass(frozen=True)
class ResetAsked:
    """The loop's reset gate waits: the run's `number`-th reset (resets done + 1); or its setup gate
    waits for a human to set an evaluation task's start state (a SetupDue; `number` unused)."""

    request: ResetDue | SetupDue
    number: int


@dataclass(frozen=True)
class RobotReport:
    """A robot run's link as the worker sees it, about once a second (app/robot/remote_env.py
    `robot_report`): the robot, its session, link state and round trips, and its reading of each
    element, live while a human sets the scene."""

    robot: dict[str, Any]


@dataclass(frozen=True)
class Pose:
    """The kitchen as the 3D view draws it (MjData's world-frame geom poses and joint positions)."""

    geom_xpos: Any  # np.ndarray (ngeom, 3)
    geom_xmat: Any  # np.ndarray (ngeom, 9)
    qpos: Any  # np.ndarray (nq,)
    current_state: int
    commanded_goal: int | None


@dataclass(frozen=True)
class QueryAnswered:
    query_id: int
    result: dict[str, Any] | None  # core.events.TaskResult as a dict
    error: str | None = None


@dataclass(frozen=True)
class Ended:
    """The loop returned (finished, or ended early because it was asked to stop) or raised."""

    outcome: Literal["finished", "stopped", "failed"]
    error: str | None = None


ToServer = Progress | Built | LoopEvent | ResetAsked | RobotReport | Pose | QueryAnswered | Ended


# -- server → worker ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Control:
    action: Literal["stop", "pause", "resume"]


@dataclass(frozen=True)
class ResetOpened:
    """The answer to ResetAsked: the reset's id and whether it is still pending."""

    reset_id: int
    status: str


@dataclass(frozen=True)
class ResetAcknowledged:
    reset_id: int


@dataclass(frozen=True)
class Query:
    """A long-horizon query on the live policy (core.practice.PracticeLoop.long_horizon)."""

    query_id: int
    start: int
    goal: int


ToWorker = Control | ResetOpened | ResetAcknowledged | Query

