"""Practice runs as background jobs (issue 4): a worker thread per run iterates the practice loop's
events (Algorithm 2 as a stream), writes each to SQLite and publishes it on the event bus.

- At most `max_concurrent_runs` runs train at once; the others wait as `queued`, first come first
  served. Training never runs on the asyncio loop, and torch is held to `torch_threads` threads, so
  the API answers while a run trains.
- Pause and resume act between events (a `threading.Event` the worker waits on); stop asks the loop
  to end at the next episode boundary and releases a reset gate that is waiting.
- A human reset goes through `ServerResetGate`: it records a pending reset, publishes it and blocks
  the worker until the operator acknowledges (or the run stops); `auto_reset` runs acknowledge by
  themselves as "auto".
- Server shutdown stops runs at an episode boundary and leaves them `interrupted`, resumable from
  their last checkpoint like a run the server was killed under.
"""
from __future__ import annotations

import logging
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any, Protocol

import torch
from sqlalchemy import func
from sqlalchemy.orm import Session, sessionmaker

from app.api.schemas import ResetPublic, RunPublic
from app.assembly import build_loop
from app.bus import EventBus
from app.config import Settings
from app.reset_gate import ServerResetGate
from core.checkpoint import CheckpointError, verify_checkpoint
from core.config import RunConfig
from core.events import Checkpointed, EpisodeEnded, Evaluated, Event, Finished, Pretrained, ResetDone, ResetDue
from storage import records, resets
from storage import runs as run_store
from storage.models import ACTIVE_STATUSES, FINAL_STATUSES, Run, utcnow
from storage.resets import AckResult

log = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 0.5  # demo/pretrain progress is written and published at most this often


class RunObserver(Protocol):
    """Something that watches live runs beside the database, e.g. the viser 3D view (app/viz). Its
    methods are called from worker threads and must return quickly."""

    def watch(self, run_id: str, loop: Any) -> None: ...

    def on_event(self, run_id: str, event: Event) -> None: ...

    def forget(self, run_id: str) -> None: ...

    def show_path(self, run_id: str, path: Sequence[int]) -> None: ...


class RunNotFound(LookupError):
    """No run with that id (the API answers 404)."""


class RunConflict(RuntimeError):
    """The run's state does not allow the request (the API answers 409 with this message)."""


def run_public(session: Session, run: Run) -> RunPublic:
    """A run as the API shows it, with its pending reset if one waits for the operator."""
    pending = run_store.pending_reset(session, run.id)
    public = RunPublic.model_validate(run)
    public.pending_reset = ResetPublic.model_validate(pending) if pending else None
    return public


@dataclass
class _Job:
    """The in-memory side of an active run: its worker thread, loop (once built) and controls."""

    run_id: int
    config: RunConfig
    gate: ServerResetGate
    thread: threading.Thread | None = None
    loop: Any = None  # core.practice.PracticeLoop, once build_loop returned
    go: threading.Event = field(default_factory=threading.Event)  # cleared while paused
    stop_requested: bool = False
    shutting_down: bool = False

    def stop(self) -> None:
        self.stop_requested = True
        if self.loop is not None:
            self.loop.request_stop()
        self.gate.cancel()
        self.go.set()


class JobRunner:
    """Owns every active run of this process; created and shut down by the app's lifespan."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], bus: EventBus,
                 observers: Sequence[RunObserver] = ()) -> None:
        self.settings, self._sessions, self._bus, self._observers = settings, sessions, bus, tuple(observers)
        torch.set_num_threads(settings.torch_threads)
        self._lock = threading.RLock()
        self._jobs: dict[int, _Job] = {}
        self._closed = False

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
        """Stop every run at an episode boundary; those still going after `timeout_s` are marked
        interrupted here (their daemon threads die with the process)."""
        with self._lock:
            self._closed = True
            jobs = list(self._jobs.values())
            for job in jobs:
                job.shutting_down = not job.stop_requested  # an operator's stop stays a stop
                job.stop()
        deadline = time.monotonic() + timeout_s
        for job in jobs:
            if job.thread is not None:
                job.thread.join(max(0.0, deadline - time.monotonic()))
        with self._sessions.begin() as s:
            for job in jobs:
                if job.thread is not None and job.thread.is_alive():
                    run_store.transition(s, job.run_id, "interrupted", ACTIVE_STATUSES, finished_at=utcnow())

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
                started = [(rid, s.get(Run, rid)) for rid in queued
                           if run_store.transition(s, rid, "running", ("queued",),
                                                     started_at=func.coalesce(Run.started_at, utcnow()))]
                configs = {rid: RunConfig.model_validate(run.config) for rid, run in started}
            for rid in configs:
                job = _Job(rid, configs[rid], ServerResetGate(self, rid, configs[rid].auto_reset))
                job.go.set()
                job.thread = threading.Thread(target=self._work, args=(job,), name=f"run-{rid}", daemon=True)
                self._jobs[rid] = job
                job.thread.start()
        for rid in configs:
            self._publish_run(rid)

    # -- operator requests ----------------------------------------------------------------------
    def submit(self, config: RunConfig) -> RunPublic:
        with self._sessions.begin() as s:
            run = run_store.create_run(s, config.model_dump(mode="json"))
            run.work_dir = str(self.settings.runs_dir.resolve() / str(run.id))
            public = run_public(s, run)
        self._bus.publish("run_status", public.model_dump(mode="json"))
        self._schedule()
        return self.get(public.id)

    def get(self, run_id: int) -> RunPublic:
        with self._sessions() as s:
            run = run_store.get_run(s, run_id)
            if run is None:
                raise RunNotFound(f"run {run_id} does not exist")
            return run_public(s, run)

    def pause(self, run_id: int) -> RunPublic:
        with self._lock:
            job = self._jobs.get(run_id)
            with self._sessions.begin() as s:
                paused = (job is not None and not job.stop_requested
                          and run_store.transition(s, run_id, "paused", ("running", "waiting_for_reset")))
            if not paused:
                raise RunConflict(f"run {run_id} is {self.get(run_id).status}: only a running run can be paused")
            job.go.clear()
        return self._publish_run(run_id)

    def resume(self, run_id: int) -> RunPublic:
        """A paused run goes on; an interrupted one is queued to continue from its last checkpoint."""
        with self._lock:
            job = self._jobs.get(run_id)
            status = self.get(run_id).status
            if status == "paused" and job is not None:
                to = "waiting_for_reset" if job.gate.waiting_for is not None else "running"
                with self._sessions.begin() as s:
                    run_store.transition(s, run_id, to, ("paused",))
                job.go.set()
            elif status == "interrupted":
                with self._sessions.begin() as s:
                    run = run_store.get_run(s, run_id)
                    checkpoint = run_store.latest_checkpoint(s, run_id)
                    if run.episodes and checkpoint is None:
                        raise RunConflict(f"run {run_id} has no checkpoint to resume from "
                                          f"(episodes 1..{run.episodes} are kept); delete it or start a new run")
                    if checkpoint is not None:
                        try:
                            verify_checkpoint(Path(checkpoint.path))
                        except CheckpointError as e:
                            raise RunConflict(f"run {run_id} cannot resume: {e} (the run stays interrupted, "
                                              f"episodes 1..{run.episodes} are kept)") from None
                    run_store.transition(s, run_id, "queued", ("interrupted",), error=None, finished_at=None,
                                         stop_requested=False)
            else:
                raise RunConflict(f"run {run_id} is {status}: only a paused or interrupted run can be resumed")
        self._schedule()
        return self._publish_run(run_id)

    def stop(self, run_id: int) -> RunPublic:
        """Queued and interrupted runs stop at once; a training run at its next episode boundary
        (its status turns `stopped` then; `stop_requested` shows the request meanwhile)."""
        with self._lock:
            job = self._jobs.get(run_id)
            with self._sessions.begin() as s:
                if job is not None:
                    run_store.update_run(s, run_id, stop_requested=True)
                elif run_store.transition(s, run_id, "stopped", ("queued", "interrupted"), stop_requested=True,
                                          finished_at=utcnow()):
                    resets.cancel_pending(s, run_id)
                else:
                    raise RunConflict(f"run {run_id} is {self.get(run_id).status}: it cannot be stopped")
            if job is not None:
                job.stop()
        return self._publish_run(run_id)

    def delete(self, run_id: int) -> None:
        with self._lock:
            status = self.get(run_id).status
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
        self._bus.publish("run_deleted", {"run_id": run_id})

    def acknowledge(self, run_id: int, reset_id: int, by: str) -> AckResult:
        """The operator (or "auto") says the reset is done; the waiting worker goes on."""
        with self._sessions.begin() as s:
            result = resets.acknowledge(s, run_id, reset_id, by)
        if result is AckResult.ACKNOWLEDGED:
            with self._lock:
                job = self._jobs.get(run_id)
            if job is not None:
                job.gate.acknowledged(reset_id)
            with self._sessions() as s:
                reset = ResetPublic.model_validate(resets.get_reset(s, reset_id))
            self._bus.publish("reset_acknowledged", reset.model_dump(mode="json"))
            self._publish_run(run_id)
        return result

    def live_loop(self, run_id: int) -> Any:
        """The practice loop of a run training in this process (None before it is built)."""
        with self._lock:
            job = self._jobs.get(run_id)
            return job.loop if job is not None else None

    # -- the worker -----------------------------------------------------------------------------
    def _work(self, job: _Job) -> None:
        outcome, error = "failed", None
        try:
            loop = self._build(job)
            with self._lock:
                job.loop = loop
                if job.stop_requested:
                    loop.request_stop()
            self._record_built(job.run_id, loop)
            self.notify("watch", job.run_id, loop)
            if not job.stop_requested:
                for event in loop.run():
                    self._record(job.run_id, loop, event)
                    self.notify("on_event", job.run_id, event)
                    job.go.wait()  # paused: no new episode starts until resume or stop
            outcome = "interrupted" if job.shutting_down else "stopped" if job.stop_requested else "finished"
        except Exception as e:  # a failed run is shown with its error; the server goes on
            log.exception("run %s failed", job.run_id)
            error = f"{type(e).__name__}: {e}"
        with self._sessions.begin() as s:
            run_store.transition(s, job.run_id, outcome, ACTIVE_STATUSES, finished_at=utcnow(), progress=None,
                                 error=error)
            if outcome != "interrupted":  # an interrupted run still owes its pending reset when resumed
                resets.cancel_pending(s, job.run_id)
        with self._lock:
            self._jobs.pop(job.run_id, None)
        self._publish_run(job.run_id)
        self._schedule()

    def _build(self, job: _Job) -> Any:
        """build_loop from the run's last checkpoint if it has one (a resumed run), else from scratch."""
        with self._sessions() as s:
            checkpoint = run_store.latest_checkpoint(s, job.run_id)
            work_dir = Path(run_store.get_run(s, job.run_id).work_dir)
        resume = {"resume_from": Path(checkpoint.path)} if checkpoint else {}
        return build_loop(job.config, work_dir, job.gate, cache_dir=self.settings.cache_dir,
                          on_progress=self._progress_writer(job.run_id), **resume)

    def _progress_writer(self, run_id: int):
        last = {"phase": None, "at": 0.0}

        def on_progress(phase: str, done: int, total: int) -> None:
            now = time.monotonic()
            if phase == last["phase"] and done < total and now - last["at"] < PROGRESS_INTERVAL_S:
                return
            last.update(phase=phase, at=now)
            progress = {"phase": phase, "done": int(done), "total": int(total)}
            with self._sessions.begin() as s:
                run_store.update_run(s, run_id, progress=progress)
            self._bus.publish("progress", {"run_id": run_id, **progress})

        return on_progress

    def _record_built(self, run_id: int, loop: Any) -> None:
        """What is known once the loop exists: goal-state labels, the demonstrated task graph, the state."""
        space = loop.task_space
        with self._sessions.begin() as s:
            run_store.update_run(s, run_id, progress=None, current_state=int(loop.current_state),
                                 goal_labels=[space.label(g) for g in range(space.n_goals)])
            records.set_graph_edges(s, run_id, loop.graph.edges())
        self._publish_run(run_id)

    def _record(self, run_id: int, loop: Any, event: Event) -> None:
        """Store one loop event and tell the subscribers (ResetDue is the gate's: it happens in wait)."""
        data = {"run_id": run_id, **event.to_dict()}
        data.pop("type")
        if isinstance(event, EpisodeEnded):
            with self._sessions.begin() as s:
                records.record_episode(s, run_id, data)
                records.set_graph_edges(s, run_id, loop.graph.edges())
                run_store.update_run(s, run_id, episodes=event.episode, human_resets=event.human_resets,
                                     current_state=event.end_state, commanded_goal=event.commanded_goal)
            self._bus.publish("episode_ended", data)
        elif isinstance(event, ResetDone):
            with self._sessions.begin() as s:
                run_store.update_run(s, run_id, human_resets=event.human_resets, current_state=int(loop.current_state))
            self._publish_run(run_id)
        elif isinstance(event, Evaluated):
            with self._sessions.begin() as s:
                records.record_evaluation(s, run_id, event.episode, event.success_rate, event.path_length,
                                          data["tasks"])
                run_store.update_run(s, run_id, success_rate=event.success_rate, path_length=event.path_length)
            self._bus.publish("evaluation", data)
        elif isinstance(event, Checkpointed):
            with self._sessions.begin() as s:
                records.record_checkpoint(s, run_id, event.episode, event.path)
            self._bus.publish("checkpoint", data)
        elif isinstance(event, Pretrained):
            with self._sessions.begin() as s:
                run_store.update_run(s, run_id, pretrain={k: data[k] for k in ("updates", "losses", "wall_s")})
            self._bus.publish("pretrained", data)
        elif isinstance(event, Finished):
            with self._sessions.begin() as s:
                run_store.update_run(s, run_id, summary=data["summary"])

    def open_reset(self, run_id: int, request: ResetDue) -> ResetPublic:
        """Record the reset the loop asks for (the run's n-th, n = resets done + 1) and announce it."""
        number = self.live_loop(run_id).human_resets + 1
        with self._sessions.begin() as s:
            reset = ResetPublic.model_validate(resets.request_reset(s, run_id, number, request.episode,
                                                                    request.episodes_since_last))
            if reset.status == "pending":
                run_store.transition(s, run_id, "waiting_for_reset", ("running",))
        if reset.status == "pending":
            self._bus.publish("reset_due", reset.model_dump(mode="json"))
            self._publish_run(run_id)
        return reset

    def _publish_run(self, run_id: int) -> RunPublic:
        public = self.get(run_id)
        self._bus.publish("run_status", public.model_dump(mode="json"))
        return public
