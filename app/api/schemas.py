"""What the REST API takes in (XCreate / XRequest) and gives out (XPublic). Field names here are the
contract the browser UI, viser views and scripts rely on."""
from __future__ import annotations

from datetime import datetime
from typing import Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from core.config import RunConfig
from storage.models import NAME_MAX, NOTES_MAX

T = TypeVar("T")

RunStatus = Literal["queued", "running", "waiting_for_reset", "waiting_for_robot", "paused", "stopped", "finished",
                    "failed", "interrupted"]
ResetStatus = Literal["pending", "acknowledged", "cancelled"]
JobStatus = Literal["queued", "running", "done", "failed"]


class Page(BaseModel, Generic[T]):
    """One page of a list: `items` from `offset`, and how many there are in all."""

    items: list[T]
    total: int


class Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


RunPhase = Literal["queued", "starting", "demos", "pretraining", "practising", "evaluating", "waiting_for_reset",
                   "waiting_for_robot", "paused", "stopping", "stopped", "finished", "failed", "interrupted"]


class PhaseProgress(BaseModel):
    """demos: toggles played; pretraining: the learner's (or BC's) updates; practising: episodes; evaluating: passes over the tasks."""

    done: int
    total: int
    phase: str | None = Field(None, description="the phase these counts are of: the run's phase, or while "
                              "paused or waiting for a reset, the phase it was in")


class ResetPublic(Public):
    id: int
    run_id: int
    number: int = Field(description="the run's n-th reset, or n-th setup (1 = first)")
    kind: Literal["reset", "setup"] = Field("reset", description="reset: put the scene back (the paper's human "
                                            "reset); setup: set the scene to `target_state` for an evaluation task "
                                            "(a robot cannot place its scene itself)")
    target_state: int | None = Field(None, description="a setup's goal state (bit i = element i open)")
    target_label: str | None = Field(None, description='a setup\'s goal state in words: "slider open · cabinet closed"')
    reading: int | None = Field(None, description="the goal state the robot read when the setup was asked")
    status: ResetStatus = Field(description="cancelled: the run stopped before anyone acknowledged it")
    episode: int = Field(description="practice episodes done when the reset was asked for")
    episodes_since_last: int
    requested_at: datetime
    acknowledged_at: datetime | None
    acknowledged_by: str | None = Field(description='operator name, or "auto" for auto_reset runs')
    reason: str | None = Field(None, description='why the run asked, e.g. "scheduled: every 10 episodes" '
                               "(null: asked for before reasons were kept)")
    waited_s: float | None = Field(None, description="seconds from the request to its acknowledgement "
                                   "(so far, while pending; null when cancelled)")


class ElementReading(BaseModel):
    element: str
    value: float = Field(description="the element's position θ as the robot reads it")
    open: bool = Field(description="past halfway from closed to open (the task space's threshold)")


class RobotLinkPublic(BaseModel):
    """A robot run's link (app/robot/remote_env.py robot_report)."""

    model_config = ConfigDict(extra="allow")

    name: str | None = Field(None, description="the robot's name in this server's settings (RunConfig.robot)")
    robot_id: str | None = None
    session_id: str | None = Field(None, description="new at each start of the robot's server")
    state: str | None = Field(None, description="connected, unreachable or closed")
    since: str | None = Field(None, description="when the link entered its state")
    rtt_p50_ms: float | None = None
    rtt_p99_ms: float | None = None
    reading: list[ElementReading] | None = Field(None, description="the robot's reading of each element now")
    reads: int | None = Field(None, description="the goal state the robot reads now")


class RobotFaultPublic(Public):
    """A time the run's robot stopped answering or restarted, and the practice episode it cost."""

    id: int
    run_id: int
    episode: int = Field(description="practice episodes done when it happened")
    reason: str
    restarted: bool = Field(description="the robot came back as a new session: a human reset followed")
    aborted_episode: int | None = Field(None, description="the index of the episode it aborted (kept out of the "
                                        "replay buffer and the density; the next episode took its index)")
    aborted_steps: int | None = None
    started_at: datetime
    resolved_at: datetime | None


class RunPublic(Public):
    id: int
    status: RunStatus
    config: RunConfig
    episodes: int = Field(description="practice episodes done")
    human_resets: int
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    current_state: int | None = Field(description="goal state the world is in now")
    commanded_goal: int | None = Field(description="goal of the latest practice episode")
    success_rate: float | None = Field(description="latest long-horizon evaluation's success rate")
    path_length: float | None = Field(description="latest evaluation's mean sub-goals commanded")
    stop_requested: bool
    error: str | None
    name: str | None = Field(None, description="the operator's name for the run (PATCH /api/runs/{id})")
    notes: str | None = Field(None, description="the operator's notes on the run")
    phase: RunPhase = Field("queued", description="what the run does now: starting (its worker process starts), "
                            "demos, pretraining, practising, evaluating, waiting_for_reset, paused, stopping, "
                            "or its final status")
    phase_progress: PhaseProgress | None = Field(None, description="how far the current (or, paused or waiting, "
                                                 "the last) phase has come")
    elapsed_s: float | None = Field(None, description="seconds since the run started (to its end, once ended)")
    eta_s: float | None = Field(None, description="about how many seconds the current phase has left, at the pace "
                                "it has gone so far (null: no pace yet, or the run is not moving)")
    pending_reset: ResetPublic | None = None
    robot: RobotLinkPublic | None = Field(None, description="a robot run's link, as its worker last reported it")
    robot_fault: RobotFaultPublic | None = Field(None, description="the robot fault the run waits on, if any")



class RunAnnotation(BaseModel):
    """PATCH /api/runs/{id}: the fields given are set; an empty string or null clears one."""

    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(None, max_length=NAME_MAX, description=f"at most {NAME_MAX} characters")
    notes: str | None = Field(None, max_length=NOTES_MAX, description=f"at most {NOTES_MAX} characters")


class Operator(BaseModel):
    name: str = Field(description="the name the token was created for (`dbap token create NAME`)")


class EpisodePublic(Public):
    index: int = Field(description="1-based practice episode number")
    commanded_goal: int
    start_state: int
    end_state: int
    reached: bool
    ret: float
    steps: int
    entropy: float = Field(description="bits, of the goal density after this episode")
    human_resets: int
    env_steps: int
    updates: int
    wall_s: float
    created_at: datetime
    flagged: bool = Field(description="an operator flagged it (PATCH …/episodes/{n})")
    note: str | None = Field(description="the operator's note on it")


class TrajectoryPublic(BaseModel):
    """What a replay draws: frame i is the state after i·stride environment steps of `step_s`
    seconds (the last frame is the episode's last state)."""

    commanded_goal: int
    elements: list[str] = Field(description="the run's elements, in the order of `element_qpos`'s columns")
    stride: int = Field(description="environment steps between frames")
    step_s: float = Field(description="seconds one environment step takes in the simulation")
    arm_qpos: list[list[float]] = Field(description="per frame: the arm's 7 joint and 2 finger positions")
    element_qpos: list[list[float]] = Field(description="per frame: each element's joint position")


class EpisodeDetail(EpisodePublic):
    trajectory: TrajectoryPublic | None = Field(default=None, description="null for an episode recorded without one")


class EpisodeMark(BaseModel):
    """An operator's flag and note on an episode; the fields given change (a null note clears it,
    a null flag is refused: the flag is true or false)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    # Omitted: unchanged. Not `bool | None`: null is no flag; the schema leaves out the None default.
    flagged: bool = Field(default=None, json_schema_extra=lambda schema: schema.pop("default"))  # type: ignore[assignment]
    note: str | None = Field(default=None, max_length=2000)


class GraphNode(BaseModel):
    id: int
    label: str | None = Field(description="element states, e.g. 'slider open · cabinet closed' (null until built)")


class GraphEdgePublic(Public):
    source: int
    target: int
    demo_count: int
    practice_count: int
    in_graph: bool = Field(description="whether the planner uses this edge")
    p_hat: float | None = Field(None, description="posterior mean success of the practice commands along this "
                                "edge under a Beta prior from its demonstrations (core/graph.py); with "
                                "graph_weights learned the planner's weight is -log p_hat")


class GraphPublic(BaseModel):
    n_goals: int
    nodes: list[GraphNode]
    edges: list[GraphEdgePublic]
    current_state: int | None
    commanded_goal: int | None


class DensityPublic(BaseModel):
    """The entropy curve of the practice goal density (paper, Fig. on entropy over practice)."""

    n_goals: int
    max_entropy: float = Field(description="log2(n_goals): the uniform density's entropy")
    episodes: list[int]
    entropy: list[float] = Field(description="bits after each episode in `episodes`")
    density: list[int] | None = Field(description="visit counts per goal state after the latest episode")


class TaskResultPublic(Public):
    start: int
    goal: int
    success: bool
    path: list[int] = Field(description="goal states visited, start first")
    subgoals: list[int] = Field(description="sub-goals commanded, in order")
    path_length: int


class EvaluationPublic(Public):
    episode: int
    success_rate: float
    path_length: float
    created_at: datetime
    tasks: list[TaskResultPublic]


class GoalQuery(BaseModel):
    """A start and a goal state of the run (ids 0 .. 2**len(elements) - 1; checked per run)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    start: int = Field(ge=0, le=31)
    goal: int = Field(ge=0, le=31)


class PlanPublic(BaseModel):
    start: int
    goal: int
    subgoals: list[int] = Field(description="sub-goals to command, start excluded, goal included")
    path_length: int


class LongHorizonJobPublic(Public):
    id: int
    run_id: int
    start: int
    goal: int
    status: JobStatus
    success: bool | None
    subgoals: list[int] | None
    path: list[int] | None
    path_length: int | None
    error: str | None
    created_at: datetime
    finished_at: datetime | None


class Message(BaseModel):
    """Every 404 and 409 (and, with `errors`, every 422) answers with a readable `detail`."""

    detail: str


class PresetFacts(BaseModel):
    """The preset's schedule as the UI states it: when the run evaluates and a failed task's path length."""
    eval_every: int = Field(description="episodes between long-horizon evaluations; 0: only once, at the end")
    max_high_level_steps: int = Field(description="sub-goals a task may command; a failed task counts this many")


class ServerInfo(BaseModel):
    version: str
    viser: bool = Field(description="whether the viser 3D view runs beside the API")
    viser_port: int = Field(description="the port viser really bound (it moves on when the asked one is taken)")
    viser_url: str = Field(description="where a browser reaches the 3D view (DBAP_VISER_URL, or this server's host)")
    max_concurrent_runs: int = Field(description="runs that train at once; the others wait as queued")
    max_concurrent_runs_reason: str = Field("", description="why that many: DBAP_MAX_CONCURRENT_RUNS, or "
                                            "chosen from the machine's cores and DBAP_TORCH_THREADS")
    presets: dict[str, PresetFacts] = Field(default_factory=dict, description="what each preset does that "
                                              "a run's own config does not say (core/presets.py)")


class PresetCost(BaseModel):
    """What a preset's fixed phases took on this machine: the median over its newest finished runs
    that ran them (a run that found its play or pretrained policy cached did not)."""

    demos_s: float | None = Field(None, description="seconds of scripted play")
    pretraining_s: float | None = Field(None, description="seconds of pretraining")
    runs: list[int] = Field(description="the runs measured")


class Estimates(BaseModel):
    presets: dict[str, PresetCost] = Field(description="by preset; a preset with no measured run is absent")


class DatasetPublic(BaseModel):
    name: str = Field(description="the path relative to the datasets folder: what a run's `dataset` names")
    bytes: int
    modified_at: datetime
