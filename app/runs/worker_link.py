"""The server's side of one active run: its worker (app/runs/executor.py), what the worker has said
so far, and what becomes of each report — rows stored and events published (app/runs/recorder.py),
a reset opened in the ledger (app/runs/reset_ledger.py), a live query answered
(app/runs/live_queries.py), the 3D view's kitchen moved — and, once the worker is gone, the run's
final status.

The scheduler (app/runs/scheduler.py) makes a link for each run it starts and forgets it when the
link calls `on_gone`; the operator's requests reach the worker through the link. The scheduler's lock
guards the link's state as well as its own table, so an operator's request and the worker's report
on one run never interleave: an acknowledgement of the reset just opened waits until it is booked.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.runs.executor import Worker, WorkerFactory
from app.runs.live_queries import LiveQueries
from app.runs.messages import (Built, Control, Ended, LoopEvent, Pose, Progress, QueryAnswered, ResetAcknowledged,
                               ResetAsked, ResetOpened, RobotReport, RunSpec, ToServer)
from app.runs.observers import Observers
from app.runs.phases import ended_progress
from app.runs.recorder import RETRY_S, Recorder, StorageFailed
from app.runs.reset_ledger import ResetLedger
from core.config import RunConfig
from core.events import RobotBack, RobotLost, SetupDue
from storage import resets
from storage import runs as run_store
from storage.models import utcnow
from storage.resets import AckResult

log = logging.getLogger(__name__)

STOP_GRACE_S = 4.0  # a worker asked to stop is ended if it has not stopped by then (Stop takes < 5 s)


class WorkerLink:
    """One run's worker and what it has told: built, waiting for a reset, ended, failed to store."""

    def __init__(self, spec: RunSpec, recorder: Recorder, ledger: ResetLedger, sessions: sessionmaker[Session],
                 observers: Observers, lock: threading.RLock, on_gone: Callable[[WorkerLink], None]) -> None:
        self.run_id, self.config = spec.run_id, RunConfig.model_validate(spec.config)
        self._spec, self._recorder, self._ledger, self._sessions = spec, recorder, ledger, sessions
        self._observers, self._lock, self._on_gone = observers, lock, on_gone
        self.worker: Worker | None = None
        self.built = False
        self.view: Any = None  # app.viz.remote.RemoteLoop, while a 3D view watches
        self.waiting_reset: int | None = None  # id of the reset (or setup) the worker waits for
        self.waiting_robot = False  # the worker waits for its robot to answer again
        self.ended: Ended | None = None
        self.storage_error: str | None = None  # an event could not be stored: the run fails, nothing later is stored
        self.stop_requested = False
        self.shutting_down = False
        self.queries = LiveQueries(lambda query: self.worker.send(query))

    def start(self, new_worker: WorkerFactory) -> None:
        """Start the run's worker; from now on its reports arrive here, on its reader thread."""
        self.worker = new_worker(self._spec, self._on_message, self._on_exit)
        self.worker.start()

    # -- the operator's side ---------------------------------------------------------------------
    @property
    def has_policy(self) -> bool:
        """Whether the worker has a built loop that can answer a long-horizon query."""
        return self.built and self.ended is None

    def pause(self) -> None:
        self.worker.send(Control("pause"))

    def resume(self) -> None:
        self.worker.send(Control("resume"))

    def stop(self) -> None:
        """Ask the worker to stop; end it if it has not within `STOP_GRACE_S` (asked once)."""
        with self._lock:
            if self.stop_requested:
                return
            self.stop_requested = True
        self._stop_within_grace()

    def interrupt(self) -> None:
        """The server shuts down: stop at an episode boundary; the run ends `interrupted` unless an
        operator had stopped it."""
        with self._lock:
            self.shutting_down = not self.stop_requested  # an operator's stop stays a stop
        self.worker.send(Control("stop"))

    def acknowledge(self, reset_id: int, by: str) -> AckResult:
        """The reset is done (`by` the operator, or "auto"); a worker waiting for it goes on."""
        result = self._ledger.acknowledge(self.run_id, reset_id, by)
        if result is AckResult.ACKNOWLEDGED:
            with self._lock:
                if self.waiting_reset == reset_id:
                    self.waiting_reset = None
            self.worker.send(ResetAcknowledged(reset_id))
            self._observers.notify("setup", self.run_id, None)  # a setup the 3D view shows is done (a reset: no-op)
        return result

    def ask(self, start: int, goal: int) -> Future[dict[str, Any]] | None:
        """A long-horizon query on the live policy (None: no live policy)."""
        with self._lock:
            if not self.has_policy:
                return None
        return self.queries.ask(start, goal)

    def _stop_within_grace(self) -> None:
        self.worker.send(Control("stop"))
        ender = threading.Timer(STOP_GRACE_S, self.worker.end)
        ender.daemon = True
        ender.start()

    # -- what the worker reports (its reader thread) ---------------------------------------------
    def _on_message(self, message: ToServer) -> None:
        if self.storage_error is not None and not isinstance(message, (Ended, QueryAnswered)):
            return  # the run fails: an event stored after the one that was not would leave a gap
        try:
            self._handle(message)
        except StorageFailed as e:
            self._storage_failed(str(e))

    def _storage_failed(self, reason: str) -> None:
        """The run's events can no longer be stored: end its worker; the run ends `failed` with `reason`."""
        log.error("run %s fails: %s", self.run_id, reason)
        with self._lock:
            self.storage_error = reason
            self.stop_requested = True
        self._stop_within_grace()

    def _handle(self, message: ToServer) -> None:
        if isinstance(message, Pose):
            if self.view is not None:
                self.view.pose(message)
        elif isinstance(message, LoopEvent):
            if isinstance(message.event, (RobotLost, RobotBack)):
                with self._lock:  # before the status changes, so a resume in between goes back to the right one
                    self.waiting_robot = isinstance(message.event, RobotLost)
            self._recorder.event(self.run_id, message)
            if self.view is not None:
                self.view.update(message.state)
                self._observers.notify("on_event", self.run_id, message.event)
        elif isinstance(message, Progress):
            self._recorder.progress(self.run_id, message)
        elif isinstance(message, ResetAsked):
            with self._lock:  # an acknowledgement of the reset just opened waits until it is booked here
                reset_id, status = self._ledger.open(self.run_id, message.number, message.request)
                self.waiting_reset = reset_id if status == "pending" else None
            self.worker.send(ResetOpened(reset_id, status))
            if status == "pending" and isinstance(message.request, SetupDue):
                self._observers.notify("setup", self.run_id, message.request)
            automatic = self.config.auto_setup if isinstance(message.request, SetupDue) else self.config.auto_reset
            if status == "pending" and automatic:
                self.acknowledge(reset_id, by="auto")
        elif isinstance(message, RobotReport):
            report = {"name": self.config.robot, **message.robot}
            self._recorder.robot(self.run_id, report)
            self._observers.notify("robot_link", self.run_id, report)
        elif isinstance(message, Built):
            self._recorder.built(self.run_id, message)
            self.built = True
            self._watch(message)
        elif isinstance(message, QueryAnswered):
            self.queries.answer(message)
        elif isinstance(message, Ended):
            self.ended = message

    def _watch(self, built: Built) -> None:
        """Show the run in the 3D view: a kitchen here that mirrors the worker's."""
        if not self._observers:
            return
        from app.viz.remote import RemoteLoop  # MuJoCo, only for a server with a 3D view

        self.view = RemoteLoop(self.config, built)
        self._observers.notify("watch", self.run_id, self.view)
        with self._sessions() as s:
            self._observers.notify("rename", self.run_id, run_store.get_run(s, self.run_id).name)

    def outcome(self, death: str) -> tuple[str, str | None]:
        """The run's final status and its error, from what the worker said last (or how it died: `death`)."""
        if self.storage_error is not None:
            return "failed", self.storage_error
        if self.ended is not None and self.ended.outcome != "stopped":
            return self.ended.outcome, self.ended.error
        if self.shutting_down:
            return "interrupted", None
        if self.stop_requested:
            return "stopped", None
        return "failed", death

    def _on_exit(self, death: str) -> None:
        """The worker is gone: store the run's final status, fail the queries it left, tell the scheduler."""
        outcome, error = self.outcome(death)

        def write(s: Session) -> None:  # an error, or the note a resume left (what it lost), stays shown
            progress = ended_progress(run_store.get_run(s, self.run_id).progress)  # its pauses, for its duration
            run_store.transition(s, self.run_id, outcome, finished_at=utcnow(), progress=progress,
                                 **({"error": error} if error else {}))
            if outcome != "interrupted":  # an interrupted run still owes its pending reset when resumed
                resets.cancel_pending(s, self.run_id)

        try:  # retried at least the default minute however short the events' retries, so the run does not stay active
            self._recorder.store(f"run {self.run_id}'s end", write, retry_s=max(self._recorder.retry_s, RETRY_S))
        except StorageFailed:  # the database is gone: the next start-up shows the run interrupted
            log.exception("run %s ended %s, but that could not be stored", self.run_id, outcome)
        self.queries.close(f"run {self.run_id} ended before the query was answered")
        self._observers.notify("ended", self.run_id, outcome)  # the 3D view lists it after the live runs
        self._on_gone(self)
