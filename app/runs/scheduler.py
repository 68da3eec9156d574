"""Practice runs as jobs: each run trains in a worker of its own (app/runs/worker.py; a process of the
server's, or a Ray actor: app/runs/executor.py); the runner schedules them and turns the operator's requests into messages to the
worker, and the worker's reports into stored rows and published events (app/runs/recorder.py).

- At most `max_concurrent_runs` runs train at once; the others wait as `queued`, first come first
  served. The API's process never trains, so it answers while runs train.
- Pause holds the worker at the next event (or demo/pretraining progress step); stop asks it to end
  and ends the process if it has not after `STOP_GRACE_S` — in every phase.
- A human reset is asked for by the worker; the reset ledger (app/runs/reset_ledger.py) records it and the
  runner tells the worker when the operator acknowledges it.
- A worker that dies leaves its run `failed` with the reason; server shutdown stops runs at an
  episode boundary and leaves them `interrupted`, resumable from their last checkpoint like a run
  the server was killed under (its workers see their parent gone and exit).
"""
from __future__ import annotations

import logging
import shutil
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from sqlalchemy import func
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.runs.executor import Worker, WorkerFactory
from app.runs.local_executor import LocalWorker
from app.runs.messages import (Built, Control, Ended, LoopEvent, Pose, PracticeHistory, Progress, Query, QueryAnswered,
                               ResetAcknowledged, ResetAsked, ResetOpened, RunSpec, ToServer)
from app.runs.phases import ended_progress, with_pause
from app.runs.recorder import RETRY_S, Recorder, StorageFailed
from app.runs.reset_ledger import ResetLedger
from core.config import RunConfig
from core.events import Event
from storage import records, resets
from storage import runs as run_store
from storage.models import FINAL_STATUSES, Run, utcnow
from storage.resets import AckResult

log = logging.getLogger(__name__)

STOP_GRACE_S = 4.0  # a worker asked to stop is ended if it has not stopped by then (Stop takes < 5 s)


def make_executor(settings: Settings) -> WorkerFactory:
    """The workers' factory for `settings.executor` (Ray is imported, and connected to, only for `ray`)."""
    if settings.executor == "ray":
        from app.runs import ray_executor

        ray_executor.connect(settings.ray_address)
        return ray_executor.RayWorker
    return LocalWorker


class RunObserver(Protocol):
    """Something that watches live runs beside the database, e.g. the viser 3D view (app/viz). Its
    methods are called from the runner's threads and must return quickly."""

    rate_hz: float  # how often it wants the kitchen's pose

    def watch(self, run_id: str, loop: Any) -> None: ...

    def on_event(self, run_id: str, event: Event) -> None: ...

    def forget(self, run_id: str) -> None: ...

    def show_path(self, run_id: str, path: Sequence[int]) -> None: ...

    def rename(self, run_id: str, name: str | None) -> None: ...


class RunNotFound(LookupError):
    """No run with that id (the API answers 404)."""


class RunConflict(RuntimeError):
    """The run's state does not allow the request (the API answers 409 with this message)."""


@dataclass
class _Job:
    """The server's side of an active run: its worker and what the worker has told so far."""

    run_id: int
    config: RunConfig
    worker: Worker | None = None
    built: bool = False
    view: Any = None  # app.viz.remote.RemoteLoop, while a 3D view watches
    waiting_reset: int | None = None  # id of the reset the worker waits for
    ended: Ended | None = None
    storage_error: str | None = None  # an event could not be stored: the run fails, and nothing after it is stored
    stop_requested: bool = False
    shutting_down: bool = False
    queries: dict[int, Future[dict[str, Any]]] = field(default_factory=dict)


def _history(session: Session, run: Run) -> PracticeHistory:
    """A run's stored practice, for a worker that goes on after it without a checkpoint."""
    episodes, _ = records.list_episodes(session, run.id, offset=0, limit=run.episodes)
    done, _ = resets.list_resets(session, offset=0, limit=1, status="acknowledged", run_id=run.id)
    fields = ("index", "start_state", "commanded_goal", "end_state", "reached", "env_steps")
    evaluated = (run.success_rate, run.path_length) if run.success_rate is not None else None
    return PracticeHistory([{k: getattr(e, k) for k in fields} for e in episodes], run.human_resets,
                           run.episodes - (done[0].episode if done else 0),
                           run.current_state if run.current_state is not None else episodes[-1].end_state, evaluated)


class JobRunner:
    """Owns every active run of this server; created and shut down by the app's lifespan."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], recorder: Recorder,
                 observers: Sequence[RunObserver] = ()) -> None:
        """app.runs.executor.ExecutorError if the configured executor cannot run workers."""
        self.settings, self._sessions, self._recorder = settings, sessions, recorder
        self._new_worker: WorkerFactory = make_executor(settings)
        self._observers = tuple(observers)
        self._resets = ResetLedger(recorder)
        self._lock = threading.RLock()
        self._jobs: dict[int, _Job] = {}
        self._closed = False
        self._next_query = 1

    def notify(self, method: str, run_id: int, *args: Any) -> None:
        """Tell the observers; a failing view is logged and never stops a run."""
        for observer in self._observers:
            try:
                getattr(observer, method)(str(run_id), *args)
            except Exception:
                log.exception("run observer %r failed in %s", observer, method)

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> list[int]:
        """Recover from a dead predecessor (its active runs become interrupted), then start queued runs."""
        with self._sessions.begin() as s:
            interrupted = run_store.mark_dead_runs_interrupted(s)
        self._schedule()
        return interrupted

    def shutdown(self, timeout_s: float = 60.0) -> None:
        """Ask every worker to stop at an episode boundary (a checkpoint there); those still going after
        `timeout_s` are ended. Either way their runs are `interrupted`, unless an operator stopped them."""
        with self._lock:
            self._closed = True
            jobs = list(self._jobs.values())
            for job in jobs:
                job.shutting_down = not job.stop_requested  # an operator's stop stays a stop
                job.worker.send(Control("stop"))
        deadline = time.monotonic() + timeout_s
        for job in jobs:
            if not job.worker.join(max(0.0, deadline - time.monotonic())):
                job.worker.end()
        for job in jobs:
            job.worker.join(STOP_GRACE_S + 10)

    def _schedule(self) -> None:
        """Start queued runs while training slots are free."""
        with self._lock:
            if self._closed:
                return
            free = self.settings.max_concurrent_runs - len(self._jobs)
            if free <= 0:
                return
            with self._sessions.begin() as s:
                queued = run_store.queued_run_ids(s)[:free]
                specs = [self._spec(s, rid) for rid in queued
                         if run_store.transition(s, rid, "running", started_at=func.coalesce(Run.started_at, utcnow()))]
            for spec in specs:
                job = _Job(spec.run_id, RunConfig.model_validate(spec.config))
                self._jobs[spec.run_id] = job
                job.worker = self._new_worker(spec, lambda m, job=job: self._on_message(job, m),
                                              lambda death, job=job: self._on_exit(job, death))
                job.worker.start()
        for spec in specs:
            self._recorder.publish_run(spec.run_id)

    def _spec(self, session: Session, run_id: int) -> RunSpec:
        """How the worker builds the run: from its last checkpoint if it has one (a resumed run), else
        after the episodes it stored, if any (a run ended before its first checkpoint)."""
        run = run_store.get_run(session, run_id)
        checkpoint = run_store.latest_checkpoint(session, run_id)
        rates = [o.rate_hz for o in self._observers]
        return RunSpec(run_id, run.config, Path(run.work_dir), self.settings.cache_dir.resolve(),
                       Path(checkpoint.path) if checkpoint else None, self.settings.torch_threads,
                       max(rates) if rates else None,
                       _history(session, run) if checkpoint is None and run.episodes else None)

    # -- operator requests ----------------------------------------------------------------------
    def submit(self, config: RunConfig) -> int:
        """Queue a run; its id. Its files go to a folder of its own (storage.runs.create_run)."""
        with self._sessions.begin() as s:
            run_id = run_store.create_run(s, config.model_dump(mode="json"), self.settings.runs_dir).id
        self._recorder.publish_run(run_id)
        self._schedule()
        return run_id

    def _status(self, run_id: int) -> str:
        with self._sessions() as s:
            run = run_store.get_run(s, run_id)
            if run is None:
                raise RunNotFound(f"run {run_id} does not exist")
            return run.status

    def pause(self, run_id: int) -> None:
        """No new episode (or demo, or pretraining step) starts until resume."""
        with self._lock:
            job = self._jobs.get(run_id)
            with self._sessions.begin() as s:
                run = run_store.get_run(s, run_id)
                progress = with_pause(run.progress if run is not None else None, paused=True)
                paused = (job is not None and not job.stop_requested
                          and run_store.transition(s, run_id, "paused", only_from=("running", "waiting_for_reset"),
                                                   progress=progress))
            if not paused:
                raise RunConflict(f"run {run_id} is {self._status(run_id)}"
                                  f"{' and stopping' if job and job.stop_requested else ''}: "
                                  "only a running run can be paused")
            job.worker.send(Control("pause"))
        self._recorder.publish_run(run_id)

    def resume(self, run_id: int) -> None:
        """A paused run goes on; an interrupted one, or a failed one with a checkpoint, is queued to
        continue from its last checkpoint."""
        with self._lock:
            job = self._jobs.get(run_id)
            status = self._status(run_id)
            if status == "paused" and job is not None:
                to = "waiting_for_reset" if job.waiting_reset is not None else "running"
                with self._sessions.begin() as s:
                    progress = with_pause(run_store.get_run(s, run_id).progress, paused=False)
                    run_store.transition(s, run_id, to, only_from=("paused",), progress=progress)
                job.worker.send(Control("resume"))
            elif status in ("interrupted", "failed"):
                with self._sessions.begin() as s:
                    note = self._check_resumable(s, run_id) if status == "interrupted" else self._after_failure(s, run_id)
                    run_store.transition(s, run_id, "queued", only_from=(status,), error=note, finished_at=None,
                                         stop_requested=False)
            else:
                raise RunConflict(f"run {run_id} is {status}: only a paused, interrupted or failed run can be resumed")
        self._schedule()
        self._recorder.publish_run(run_id)

    @staticmethod
    def _check_resumable(session: Session, run_id: int) -> str | None:
        """RunConflict if the newest checkpoint is damaged; what the resume loses if there is none."""
        from core.checkpoint import CheckpointError, verify_checkpoint  # torch: only when a run resumes

        run = run_store.get_run(session, run_id)
        checkpoint = run_store.latest_checkpoint(session, run_id)
        if run.episodes and checkpoint is None:
            last, _ = records.list_episodes(session, run_id, offset=run.episodes - 1, limit=1)
            lost = (last[0].updates if last else 0) - (run.pretrain or {}).get("updates", 0)
            return (f"resumed without a checkpoint, from the pretrained policy: episodes 1..{run.episodes} are "
                    f"kept, the {lost} updates of practice since pretraining and its replay data are lost")
        if checkpoint is not None:
            try:
                verify_checkpoint(Path(checkpoint.path))
            except CheckpointError as e:
                raise RunConflict(f"run {run_id} cannot resume: {e} (the run stays interrupted, "
                                  f"episodes 1..{run.episodes} are kept)") from None
        return None

    def _after_failure(self, session: Session, run_id: int) -> str:
        """A failed run goes on only from a sound checkpoint (RunConflict otherwise); the note its error
        becomes, which keeps why it failed."""
        run = run_store.get_run(session, run_id)
        checkpoint = run_store.latest_checkpoint(session, run_id)
        if checkpoint is None:
            raise RunConflict(f"run {run_id} failed before its first checkpoint: it cannot be resumed "
                              f"({run.error or 'no reason recorded'})")
        self._check_resumable(session, run_id)
        resets.reopen_cancelled(session, run_id, checkpoint.episode)
        return f"resumed from the checkpoint of episode {checkpoint.episode} after it failed: {run.error}"

    def stop(self, run_id: int) -> None:
        """Queued and interrupted runs stop at once; a training run within `STOP_GRACE_S` (its status
        turns `stopped` then; `stop_requested` shows the request meanwhile), whatever it is doing."""
        with self._lock:
            job = self._jobs.get(run_id)
            with self._sessions.begin() as s:
                if job is not None:
                    run_store.update_run(s, run_id, stop_requested=True)
                elif run_store.transition(s, run_id, "stopped", only_from=("queued", "interrupted"),
                                          stop_requested=True, finished_at=utcnow()):
                    resets.cancel_pending(s, run_id)
                else:
                    raise RunConflict(f"run {run_id} is {self._status(run_id)}: it cannot be stopped")
            if job is not None and not job.stop_requested:
                job.stop_requested = True
                job.worker.send(Control("stop"))
                ender = threading.Timer(STOP_GRACE_S, job.worker.end)
                ender.daemon = True
                ender.start()
        self._recorder.publish_run(run_id)

    def delete(self, run_id: int) -> None:
        with self._lock:
            status = self._status(run_id)
            if run_id in self._jobs or status not in FINAL_STATUSES:
                raise RunConflict(f"run {run_id} is {status}: only a finished, stopped, failed or interrupted "
                                  "run can be deleted (stop it first)")
            with self._sessions.begin() as s:
                run = run_store.get_run(s, run_id)
                work_dir = Path(run.work_dir) if run.work_dir else None
                run_store.delete_run(s, run)
        runs_dir = self.settings.runs_dir.resolve()
        if work_dir is not None and work_dir.resolve().is_relative_to(runs_dir):
            shutil.rmtree(work_dir, ignore_errors=True)
        self.notify("forget", run_id)
        self._recorder.publish("run_deleted", {"run_id": run_id})

    def annotate(self, run_id: int, fields: dict[str, str | None]) -> None:
        """Set the run's name and/or notes (blank clears); the 3D view's run picker shows the name."""
        cleaned = {k: (v.strip() or None) if v is not None else None for k, v in fields.items()}
        with self._sessions.begin() as s:
            run = run_store.get_run(s, run_id)
            if run is None:
                raise RunNotFound(f"run {run_id} does not exist")
            name = cleaned.get("name", run.name)
            if cleaned:
                run_store.update_run(s, run_id, **cleaned)
        self.notify("rename", run_id, name)
        self._recorder.publish_run(run_id)

    def acknowledge(self, run_id: int, reset_id: int, by: str) -> AckResult:
        """The operator (or "auto") says the reset is done; the waiting worker goes on."""
        result = self._resets.acknowledge(run_id, reset_id, by)
        if result is AckResult.ACKNOWLEDGED:
            with self._lock:
                job = self._jobs.get(run_id)
                if job is not None and job.waiting_reset == reset_id:
                    job.waiting_reset = None
            if job is not None:
                job.worker.send(ResetAcknowledged(reset_id))
        return result

    def worker_pid(self, run_id: int) -> int | None:
        """The process id of the run's worker while it trains (for an operator's `ps`, and the tests)."""
        with self._lock:
            job = self._jobs.get(run_id)
            return job.worker.pid if job is not None else None

    def has_policy(self, run_id: int) -> bool:
        """Whether the run trains now with a built loop that can answer a long-horizon query."""
        with self._lock:
            job = self._jobs.get(run_id)
            return job is not None and job.built and job.ended is None

    def query(self, run_id: int, start: int, goal: int) -> Future[dict[str, Any]] | None:
        """A long-horizon query on the live policy, answered by the worker (None: no live policy)."""
        with self._lock:
            job = self._jobs.get(run_id)
            if job is None or not job.built or job.ended is not None:
                return None
            query_id, self._next_query = self._next_query, self._next_query + 1
            future: Future[dict[str, Any]] = Future()
            job.queries[query_id] = future
        job.worker.send(Query(query_id, start, goal))
        return future

    # -- what the worker reports (its reader thread) --------------------------------------------
    def _on_message(self, job: _Job, message: ToServer) -> None:
        if job.storage_error is not None and not isinstance(message, (Ended, QueryAnswered)):
            return  # the run fails: an event stored after the one that was not would leave a gap
        try:
            self._handle(job, message)
        except StorageFailed as e:
            self._storage_failed(job, str(e))

    def _storage_failed(self, job: _Job, reason: str) -> None:
        """The run's events can no longer be stored: end its worker; the run ends `failed` with `reason`."""
        log.error("run %s fails: %s", job.run_id, reason)
        with self._lock:
            job.storage_error = reason
            job.stop_requested = True
        job.worker.send(Control("stop"))
        ender = threading.Timer(STOP_GRACE_S, job.worker.end)
        ender.daemon = True
        ender.start()

    def _handle(self, job: _Job, message: ToServer) -> None:
        if isinstance(message, Pose):
            if job.view is not None:
                job.view.pose(message)
        elif isinstance(message, LoopEvent):
            self._recorder.event(job.run_id, message)
            if job.view is not None:
                job.view.update(message.state)
                self.notify("on_event", job.run_id, message.event)
        elif isinstance(message, Progress):
            self._recorder.progress(job.run_id, message)
        elif isinstance(message, ResetAsked):
            with self._lock:  # an acknowledgement of the reset just opened waits until it is booked here
                reset_id, status = self._resets.open(job.run_id, message.number, message.request)
                job.waiting_reset = reset_id if status == "pending" else None
            job.worker.send(ResetOpened(reset_id, status))
            if status == "pending" and job.config.auto_reset:
                self.acknowledge(job.run_id, reset_id, by="auto")
        elif isinstance(message, Built):
            self._recorder.built(job.run_id, message)
            job.built = True
            self._watch(job, message)
        elif isinstance(message, QueryAnswered):
            future = job.queries.pop(message.query_id, None)
            if future is not None:
                if message.error is None:
                    future.set_result(message.result)
                else:
                    future.set_exception(RuntimeError(message.error))
        elif isinstance(message, Ended):
            job.ended = message

    def _watch(self, job: _Job, built: Built) -> None:
        """Show the run in the 3D view: a kitchen here that mirrors the worker's."""
        if not self._observers:
            return
        from app.viz.remote import RemoteLoop  # MuJoCo, only for a server with a 3D view

        job.view = RemoteLoop(job.config, built)
        self.notify("watch", job.run_id, job.view)
        with self._sessions() as s:
            self.notify("rename", job.run_id, run_store.get_run(s, job.run_id).name)

    def _on_exit(self, job: _Job, death: str) -> None:
        """The worker is gone: the run's final status, from what it said last (or how it died)."""
        ended, error = job.ended, None
        if job.storage_error is not None:
            outcome, error = "failed", job.storage_error
        elif ended is not None and ended.outcome != "stopped":
            outcome, error = ended.outcome, ended.error
        elif job.shutting_down:
            outcome = "interrupted"
        elif job.stop_requested:
            outcome = "stopped"
        else:
            outcome, error = "failed", death

        def write(s: Session) -> None:  # an error, or the note a resume left (what it lost), stays shown
            progress = ended_progress(run_store.get_run(s, job.run_id).progress)  # its pauses, for its duration
            run_store.transition(s, job.run_id, outcome, finished_at=utcnow(), progress=progress,
                                 **({"error": error} if error else {}))
            if outcome != "interrupted":  # an interrupted run still owes its pending reset when resumed
                resets.cancel_pending(s, job.run_id)

        try:  # retried at least the default minute however short the events' retries, so the run does not stay active
            self._recorder.store(f"run {job.run_id}'s end", write, retry_s=max(self._recorder.retry_s, RETRY_S))
        except StorageFailed:  # the database is gone: the next start-up shows the run interrupted
            log.exception("run %s ended %s, but that could not be stored", job.run_id, outcome)
        with self._lock:
            self._jobs.pop(job.run_id, None)
            queries, job.queries = job.queries, {}
        for future in queries.values():
            future.set_exception(RunConflict(f"run {job.run_id} ended before the query was answered"))
        try:
            self._recorder.publish_run(job.run_id)
        except StorageFailed:
            log.exception("run %s's end could not be published", job.run_id)
        self._schedule()
