"""The supervisor's history as tables: runs, every practice episode with the goal density
after it, every reset request, the task graph's edges, evaluations, long-horizon queries and
checkpoint locations. The schema itself is owned by the Alembic migrations in storage/migrations;
these classes must match the latest revision (tests/test_api_storage.py checks that they do)."""
from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import JSON, DateTime, ForeignKey, LargeBinary, String, Text, TypeDecorator, UniqueConstraint, false
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

RUN_STATUSES = ("queued", "running", "waiting_for_reset", "waiting_for_robot", "paused", "stopped", "finished", "failed",
                "interrupted")
# a worker owns (or will own) the run
ACTIVE_STATUSES = ("queued", "running", "waiting_for_reset", "waiting_for_robot", "paused")
FINAL_STATUSES = ("stopped", "finished", "failed", "interrupted")  # no worker: the run may be deleted
RESET_STATUSES = ("pending", "acknowledged", "cancelled")
# What a human is asked to do: a reset (the paper's), or the setup of an evaluation task's start
# state on a robot that cannot place its scene itself (core.events.SetupDue).
RESET_KINDS = ("reset", "setup")
JOB_STATUSES = ("queued", "running", "done", "failed")
NAME_MAX, NOTES_MAX = 100, 4000  # a run's name and notes, as the operator gives them
REASON_MAX = 200  # why a reset was asked for (core.events.ResetDue.reason)


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """SQLite keeps no time zone; times are written in UTC and read back as aware UTC datetimes, so
    the JSON the browser parses says "+00:00" instead of a naive time it would take for local."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        return value.astimezone(UTC).replace(tzinfo=None) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None else None


class Base(DeclarativeBase):
    type_annotation_map = {datetime: UTCDateTime, dict[str, Any]: JSON, list[Any]: JSON}


class Run(Base):
    """A practice run: its RunConfig as submitted and the live figures the runs list shows."""

    __tablename__ = "runs"
    __table_args__ = {"sqlite_autoincrement": True}  # a deleted run's id never names another run (0006)

    id: Mapped[int] = mapped_column(primary_key=True)
    status: Mapped[str] = mapped_column(String(32), index=True)
    config: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    episodes: Mapped[int] = mapped_column(default=0)
    human_resets: Mapped[int] = mapped_column(default=0)
    current_state: Mapped[int | None]
    commanded_goal: Mapped[int | None]
    success_rate: Mapped[float | None]
    path_length: Mapped[float | None]
    stop_requested: Mapped[bool] = mapped_column(default=False)
    error: Mapped[str | None] = mapped_column(Text)
    progress: Mapped[dict[str, Any] | None]  # what the worker does now: {"phase", "done", "total", "since", "done_since"}
    pretrain: Mapped[dict[str, Any] | None]  # the Pretrained event: updates, final losses, wall time
    summary: Mapped[dict[str, Any] | None]  # the Finished event's summary
    goal_labels: Mapped[list[Any] | None]  # task_space.label(g) for every goal id, once the run is built
    work_dir: Mapped[str | None] = mapped_column(String(4096))
    name: Mapped[str | None] = mapped_column(String(NAME_MAX))  # the operator's label for the run
    notes: Mapped[str | None] = mapped_column(Text)  # the operator's notes (at most NOTES_MAX characters)
    robot: Mapped[dict[str, Any] | None]  # a robot run's link as its worker last reported it (app/runs/robot_link.py)


class Episode(Base):
    """One practice episode and the goal density ρ after it (Algorithm 2's visitation counts)."""

    __tablename__ = "episodes"
    __table_args__ = (UniqueConstraint("run_id", "index", name="uq_episodes_run_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    index: Mapped[int]  # 1-based practice episode number, as EpisodeEnded.episode
    commanded_goal: Mapped[int]
    start_state: Mapped[int]
    end_state: Mapped[int]
    reached: Mapped[bool]
    ret: Mapped[float]
    steps: Mapped[int]
    entropy: Mapped[float]  # bits, of the density after this episode
    density: Mapped[list[Any]]
    human_resets: Mapped[int]
    env_steps: Mapped[int]
    updates: Mapped[int]
    wall_s: Mapped[float]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    flagged: Mapped[bool] = mapped_column(default=False, server_default=false())  # an operator marked it
    note: Mapped[str | None] = mapped_column(Text)  # the operator's note on it


class EpisodeTrajectory(Base):
    """What a replay of an episode draws: the arm's 9 joint positions and the elements' k positions
    at every `stride`-th state (its start first, its last state always), float32 as .npy bytes
    (app/runs/trajectories.py). A row of its own, so listing episodes never reads these bytes; it lives
    and dies with its episode (ON DELETE CASCADE), in the same transaction as the episode's row."""

    __tablename__ = "episode_trajectories"

    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True)
    stride: Mapped[int]
    frames: Mapped[bytes] = mapped_column(LargeBinary)


class Reset(Base):
    """What the run asked a human to do: a reset, or (`kind` "setup") an evaluation task's start
    state set by hand. `number` is the run's ordinal of its kind (1 = first), so a run resumed from a
    checkpoint that asks for the same reset again finds this row instead of a new one; every setup
    asked is a row of its own."""

    __tablename__ = "resets"
    __table_args__ = (UniqueConstraint("run_id", "kind", "number", name="uq_resets_run_kind_number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    number: Mapped[int]
    status: Mapped[str] = mapped_column(String(16), index=True)
    episode: Mapped[int]  # practice episodes done when the reset was requested
    episodes_since_last: Mapped[int]
    requested_at: Mapped[datetime] = mapped_column(default=utcnow)
    acknowledged_at: Mapped[datetime | None]
    acknowledged_by: Mapped[str | None] = mapped_column(String(200))
    reason: Mapped[str | None] = mapped_column(String(REASON_MAX))  # None: asked for before reasons were kept
    kind: Mapped[str] = mapped_column(String(16), default="reset", server_default="reset")
    target_state: Mapped[int | None]  # a setup's goal state
    reading: Mapped[int | None]  # the goal state the robot read when the setup was asked
    run: Mapped[Run] = relationship(lazy="select", viewonly=True)


class RobotFault(Base):
    """A time the run's robot stopped answering (or restarted): the practice episode it cost, if any
    (aborted, kept out of the replay buffer and the density; the next episode took its index), and
    how long the run waited."""

    __tablename__ = "robot_faults"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    episode: Mapped[int]  # practice episodes done when it happened
    reason: Mapped[str] = mapped_column(String(REASON_MAX))
    restarted: Mapped[bool] = mapped_column(default=False)
    aborted_episode: Mapped[int | None]  # the index of the episode it cost
    aborted_steps: Mapped[int | None]
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    resolved_at: Mapped[datetime | None]


class GraphEdge(Base):
    """A counted transition of the task graph (paper, "Task Sequencing via Graph Search");
    in_graph says whether the planner uses it (demonstrated, or practiced with practice_edges or learned
    weights); p_hat is its posterior practice success, the learned weight's −log."""

    __tablename__ = "graph_edges"
    __table_args__ = (UniqueConstraint("run_id", "source", "target", name="uq_graph_edges_run_edge"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    source: Mapped[int]
    target: Mapped[int]
    demo_count: Mapped[int] = mapped_column(default=0)
    practice_count: Mapped[int] = mapped_column(default=0)
    in_graph: Mapped[bool] = mapped_column(default=False)
    p_hat: Mapped[float | None]  # posterior practice success (core.graph); null in rows stored without it


class Evaluation(Base):
    """The loop's long-horizon evaluation over all inverted-goal tasks (paper, Section 6)."""

    __tablename__ = "evaluations"
    __table_args__ = (UniqueConstraint("run_id", "episode", name="uq_evaluations_run_episode"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    episode: Mapped[int]
    success_rate: Mapped[float]
    path_length: Mapped[float]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    tasks: Mapped[list[EvaluationTask]] = relationship(cascade="all, delete-orphan", passive_deletes=True,
                                                       order_by="EvaluationTask.id", lazy="selectin")


class EvaluationTask(Base):
    """One task of an evaluation: from `start` to `goal`, the goal states visited and the sub-goals
    commanded."""

    __tablename__ = "evaluation_tasks"

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluations.id", ondelete="CASCADE"), index=True)
    start: Mapped[int]
    goal: Mapped[int]
    success: Mapped[bool]
    path: Mapped[list[Any]]
    subgoals: Mapped[list[Any]]
    path_length: Mapped[int]


class LongHorizonJob(Base):
    """An operator's long-horizon query (POST /api/runs/{id}/long-horizon), polled until done."""

    __tablename__ = "long_horizon_jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    start: Mapped[int]
    goal: Mapped[int]
    status: Mapped[str] = mapped_column(String(16))
    success: Mapped[bool | None]
    path: Mapped[list[Any] | None]
    subgoals: Mapped[list[Any] | None]
    path_length: Mapped[int | None]
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    finished_at: Mapped[datetime | None]


class Checkpoint(Base):
    """Where the loop wrote a checkpoint (policy, critic, optimizers, replay, counters)."""

    __tablename__ = "checkpoints"
    __table_args__ = (UniqueConstraint("run_id", "episode", name="uq_checkpoints_run_episode"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    episode: Mapped[int]
    path: Mapped[str] = mapped_column(String(4096))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class OperatorToken(Base):
    """An operator's bearer token, kept only as its SHA-256: a copy of the database gives
    no one the right to change state. `name` is what reset records show as acknowledged by."""

    __tablename__ = "operator_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
