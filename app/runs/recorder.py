"""From a practice loop's events to storage, and from storage to the event bus.

`store_built` and `store_event` are the one mapping of events to tables, used by the server's
runner and by the reproduction suites (app/reproduce/recording.py). `Recorder` is the server's side:
it stores, then publishes what it stored — an episode a resumed run replays from its checkpoint
is published with the values first recorded, as GET /api/runs/{id}/episodes shows it.

No event is ever dropped. A write that fails for a reason that passes (another process holds the
SQLite file's lock past the busy timeout, the connection pool is exhausted) is retried with backoff
for `retry_s` (60 s by default: longer than any lock a backup or an operator's sqlite3 should
hold). Meanwhile the worker's next events wait in its pipe, in order, and the worker pauses on a
full pipe: training waits for storage. A write that still fails, or fails for another reason,
raises `StorageFailed`; the runner then stops the run as `failed` with that reason and stores
none of its later events, so the stored episodes stay 1..n without a gap.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from sqlalchemy.orm import Session, sessionmaker

from app.api.bus import EventBus
from app.api.public import reset_public, run_public
from app.api.schemas import RobotFaultPublic
from app.runs.messages import Built, LoopEvent, LoopState, Progress
from app.runs.phases import STAGE_PHASE, progress_fields, progress_kept, with_took
from app.runs.trajectories import Trajectory
from core.events import (Checkpointed, EpisodeAborted, EpisodeEnded, Evaluated, Event, Finished, Pretrained, ResetDone,
                         RobotBack, RobotLost)
from storage import faults, records, resets
from storage import runs as run_store
from storage.models import utcnow

log = logging.getLogger(__name__)

RUN_STATUS = "run_status"  # the SSE event that carries the run itself
# SSE events about a run's robot; each changes the run too, so the run is published after it.
ROBOT_EVENTS = ("episode_aborted", "robot_lost", "robot_back")
RETRY_S = 60.0  # how long a write that meets a lock (or a full pool) is retried before its run fails
BACKOFF_S = (0.05, 2.0)  # the first wait between tries, doubled up to the second
T = TypeVar("T")


class StorageFailed(RuntimeError):
    """A run's event could not be stored: its run ends `failed` with this message."""


def store_built(session: Session, run_id: int, built: Built) -> None:
    """What is known once the loop exists: goal-state labels, the demonstrated task graph, the state.
    The phase the loop was built in (demos) stays shown, done, until the next begins: phases only
    move forward, never back to "starting"."""
    run = run_store.get_run(session, run_id)
    progress = run.progress if run else None
    kept = progress_kept(with_took(progress, utcnow())) if run else {}  # play done before the loop was built
    if progress and progress.get("phase"):  # without its start: it has no pace, and its time is taken
        kept = {"phase": progress["phase"], "done": progress["done"], "total": progress["total"], **kept}
    run_store.update_run(session, run_id, progress=kept or None,
                         current_state=built.state.current_state, goal_labels=built.goal_labels)
    records.set_graph_edges(session, run_id, built.state.edges)


def store_phase(session: Session, run_id: int, phase: str, done: int, total: int) -> dict[str, Any]:
    """The run's current phase and its progress (app/runs/phases.py), as stored."""
    run = run_store.get_run(session, run_id)
    fields = progress_fields(run.progress if run is not None else None, phase, done, total)
    run_store.update_run(session, run_id, progress=fields)
    return fields


def _practising(session: Session, run_id: int, episodes: int) -> None:
    run = run_store.get_run(session, run_id)
    store_phase(session, run_id, "practising", episodes, int(run.config.get("episodes", episodes)))


def store_event(session: Session, run_id: int, event: Event, state: LoopState,
                trajectory: Trajectory | None = None) -> tuple[str, dict[str, Any]] | None:
    """Store one loop event (an EpisodeEnded with its replay `trajectory`); returns the SSE event to
    publish and its data as stored (RUN_STATUS with no data: publish the run), or None (ResetDue:
    the reset gate records that one)."""
    data = event.to_dict()
    data.pop("type")
    if isinstance(event, EpisodeEnded):
        records.record_episode(session, run_id, data,
                               None if trajectory is None else (trajectory.stride, trajectory.to_bytes()))
        records.set_graph_edges(session, run_id, state.edges)
        run_store.update_run(session, run_id, episodes=event.episode, human_resets=event.human_resets,
                             current_state=event.end_state, commanded_goal=event.commanded_goal)
        _practising(session, run_id, event.episode)
        session.flush()
        return "episode_ended", records.episode_fields(records.get_episode(session, run_id, event.episode))
    if isinstance(event, ResetDone):
        run_store.update_run(session, run_id, human_resets=event.human_resets, current_state=state.current_state)
        return RUN_STATUS, {}
    if isinstance(event, Evaluated):
        records.record_evaluation(session, run_id, event.episode, event.success_rate, event.path_length, data["tasks"])
        run_store.update_run(session, run_id, success_rate=event.success_rate, path_length=event.path_length)
        _practising(session, run_id, run_store.get_run(session, run_id).episodes)
        session.flush()
        return "evaluation", records.evaluation_fields(records.get_evaluation(session, run_id, event.episode))
    if isinstance(event, Checkpointed):
        records.record_checkpoint(session, run_id, event.episode, event.path)
        return "checkpoint", data
    if isinstance(event, Pretrained):
        run_store.update_run(session, run_id, pretrain={k: data[k] for k in ("updates", "losses", "wall_s")})
        _practising(session, run_id, 0)
        return "pretrained", data
    if isinstance(event, Finished):
        run_store.update_run(session, run_id, summary=data["summary"])
        return None
    return _store_robot_event(session, run_id, event)


def _store_robot_event(session: Session, run_id: int, event: Event) -> tuple[str, dict[str, Any]] | None:
    """A robot's fault, the episode it cost and its return (app/robot: the run waits meanwhile)."""
    if isinstance(event, EpisodeAborted):
        fault = faults.record_fault(session, run_id, event.episode - 1, event.reason,
                                    aborted_episode=event.episode, aborted_steps=event.steps)
        name = "episode_aborted"
    elif isinstance(event, RobotLost):
        fault = faults.record_fault(session, run_id, event.episode, event.reason, event.restarted)
        run_store.transition(session, run_id, "waiting_for_robot", only_from=("running",))
        name = "robot_lost"
    elif isinstance(event, RobotBack):
        fault = faults.resolve_fault(session, run_id, event.restarted)
        run_store.transition(session, run_id, "running", only_from=("waiting_for_robot",))
        name = "robot_back"
    else:
        return None
    robot = run_store.get_run(session, run_id).config.get("robot")
    return name, {"robot": robot, **(RobotFaultPublic.model_validate(fault).model_dump(mode="json") if fault else {})}


def store_robot_link(session: Session, run_id: int, report: dict[str, Any]) -> None:
    """A robot run's link as its worker reports it (app/runs/messages.RobotReport)."""
    run_store.update_run(session, run_id, robot=report)


class Recorder:
    """The server's writer and publisher: every status change and every event of a served run goes
    through here, so what SSE says is what the database holds."""

    def __init__(self, sessions: sessionmaker[Session], bus: EventBus, retry_s: float = RETRY_S) -> None:
        self._sessions, self._bus, self.retry_s = sessions, bus, retry_s

    def store(self, what: str, write: Callable[[Session], T], retry_s: float | None = None) -> T:
        """`write` in a transaction of its own, retried while the database is locked or the pool is
        full, for `retry_s` (default: the recorder's) at most; StorageFailed naming `what` if it does
        not succeed."""
        retry_s = self.retry_s if retry_s is None else retry_s
        deadline, wait = time.monotonic() + retry_s, BACKOFF_S[0]
        while True:
            try:
                with self._sessions.begin() as s:
                    return write(s)
            except (OperationalError, PoolTimeout) as e:
                reason = str(getattr(e, "orig", None) or e).splitlines()[0]
                if time.monotonic() + wait > deadline:
                    raise StorageFailed(f"storing {what} failed for {retry_s:.0f} s: {reason}") from e
                log.warning("storing %s: %s; trying again in %.2f s", what, reason, wait)
            except Exception as e:
                raise StorageFailed(f"storing {what} failed: {type(e).__name__}: {e}") from e
            time.sleep(wait)
            wait = min(2 * wait, BACKOFF_S[1])

    def publish_run(self, run_id: int) -> None:
        """The run as GET /api/runs/{id} shows it now (nothing once it is deleted)."""
        def read(s: Session) -> Any:
            run = run_store.get_run(s, run_id)
            return run_public(s, run) if run is not None else None

        public = self.store(f"run {run_id}'s status", read)
        if public is not None:
            self._bus.publish(RUN_STATUS, public.model_dump(mode="json"))

    def publish_reset(self, event: str, reset_id: int) -> None:
        reset = self.store(f"reset {reset_id}", lambda s: reset_public(resets.get_reset(s, reset_id)))
        self._bus.publish(event, reset.model_dump(mode="json"))

    def publish(self, event: str, data: dict[str, Any]) -> None:
        self._bus.publish(event, data)

    def progress(self, run_id: int, progress: Progress) -> None:
        """A stage of the worker's loop (demos, pretraining, evaluation) as the run's phase; the run's
        own event carries phase, elapsed time and estimate, so a page that listens need not refetch."""
        self.store(f"run {run_id}'s progress", lambda s: store_phase(
            s, run_id, STAGE_PHASE.get(progress.phase, progress.phase), progress.done, progress.total))
        self.publish_run(run_id)

    def built(self, run_id: int, built: Built) -> None:
        self.store(f"run {run_id}'s task graph", lambda s: store_built(s, run_id, built))
        self.publish_run(run_id)

    def event(self, run_id: int, message: LoopEvent) -> None:
        published = self.store(f"run {run_id}'s {type(message.event).__name__}", lambda s: store_event(
            s, run_id, message.event, message.state, message.trajectory))
        if published is None:
            return
        name, data = published
        if name == RUN_STATUS:
            self.publish_run(run_id)
        else:
            self._bus.publish(name, {"run_id": run_id, **data})
            if name in ROBOT_EVENTS:
                self.publish_run(run_id)

    def robot(self, run_id: int, report: dict[str, Any]) -> None:
        """A robot run's link, stored and published as `robot_link` (not the whole run: the page
        patches its robot panel only)."""
        self.store(f"run {run_id}'s robot link", lambda s: store_robot_link(s, run_id, report))
        self._bus.publish("robot_link", {"run_id": run_id, "robot": report})
