"""Practice runs as jobs: the runner schedules them and turns the operator's requests into status
changes and into messages to their workers. Each run trains in a worker of its own
(app/runs/worker.py; a process of the server's, or a Ray actor: app/runs/executor.py), and the
runner talks to it through the run's link (app/runs/worker_link.py), which turns the worker's
reports into stored rows and published events and answers the live queries.

- At most `max_concurrent_runs` runs train at once; the others wait as `queued`, first come first
  served. The API's process never trains, so it answers while runs train.
- Pause holds the worker at the next event (or demo/pretraining progress step); stop asks it to end
  and ends the process if it has not after `STOP_GRACE_S` — in every phase.
- A human reset is asked for by the worker; the reset ledger (app/runs/reset_ledger.py) records it
  and the link tells the worker when the operator acknowledges it.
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
from pathlib import Path
from typing import Any

from sqlalchemy import func
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.runs.errors import RunConflict, RunNotFound
from app.runs.executor import WorkerFactory
from app.runs.local_executor import LocalWorker
from app.runs.messages import PracticeHistory, RunSpec
from app.runs.observers import Observers, RunObserver
from app.runs.phases import with_pause
from app.robot.target import RobotTarget
from app.runs.recorder import Recorder, StorageFailed
from app.runs.reset_ledger import ResetLedger
from app.runs.worker_link import STOP_GRACE_S, WorkerLink
from core.config import RunConfig
from storage import records, resets
from storage import runs as run_store
from storage.models import FINAL_STATUSES, Run, utcnow
from storage.resets import AckResult

log = logging.getLogger(__name__)


def make_executor(settings: Settings) -> WorkerFactory:
    """The workers' factory for `settings.executor` (Ray is imported, and connected to, only for `ray`)."""
    if settings.executor == "ray":
        from app.runs import ray_executor

        ray_executor.connect(settings.ray_address)
        return ray_executor.RayWorker
    return LocalWorker


def _history(session: Session, run: Run) -> PracticeHistory:
    """A run's stored practice, for a worker that goes on after it without a checkpoint."""
    episodes, _ = records.list_episodes(session, run.id, offset=0, limit=run.episodes)
    done, _ = resets.list_resets(session, offset=0, limit=1, status="acknowledged", run_id=run.id, kind="reset")
    fields = ("index", "start_state", "commanded_goal", "end_state", "reached", "env_steps")
    evaluated = (run.success_rate, run.path_length) if run.success_rate is not None else None
    return PracticeHistory([{k: getattr(e, k) for k in fields} for e in episodes], run.human_resets,
                           run.episodes - (done[0].episode if done else 0),
                           run.current_state if run.current_state is not None else episodes[-1].end_state, evaluated)


class JobRunner:
    """Owns every active run of this server, each through its WorkerLink; created and shut down by the
    app's lifespan."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], recorder: Recorder,
                 new_worker: WorkerFactory, observers: Sequence[RunObserver] = ()) -> None:
        """`new_worker` starts a run's worker where runs train (`make_executor(settings)`)."""
        self.settings, self._sessions, self._recorder = settings, sessions, recorder
        self._new_worker = new_worker
        self.observers = Observers(observers)
        self._resets = ResetLedger(recorder)
        self._lock = threading.RLock()  # guards the links' state too (app/runs/worker_link.py)
        self._links: dict[int, WorkerLink] = {}
        self._closed = False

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
            links = list(self._links.values())
            for link in links:
                link.interrupt()
        deadline = time.monotonic() + timeout_s
        for link in links:
            if not link.worker.join(max(0.0, deadline - time.monotonic())):
                link.worker.end()
        for link in links:
            link.worker.join(STOP_GRACE_S + 10)

    def _schedule(self) -> None:
        """Start queued runs while training slots are free."""
        with self._lock:
            if self._closed:
                return
            free = self.settings.max_concurrent_runs - len(self._links)
            if free <= 0:
                return
            with self._sessions.begin() as s:
                queued = run_store.queued_run_ids(s)[:free]
                specs = [spec for rid in queued
                         if run_store.transition(s, rid, "running", started_at=func.coalesce(Run.started_at, utcnow()))
                         and (spec := self._spec(s, rid)) is not None]
            for spec in specs:
                link = WorkerLink(spec, self._recorder, self._resets, self._sessions, self.observers, self._lock,
                                  self._gone)
                self._links[spec.run_id] = link
                link.start(self._new_worker)
        for run_id in queued:  # started, or failed for a robot no longer declared
            self._recorder.publish_run(run_id)

    def _spec(self, session: Session, run_id: int) -> RunSpec | None:
        """How the worker builds the run: from its last checkpoint if it has one (a resumed run), else
        after the episodes it stored, if any (a run ended before its first checkpoint). None, the run
        failed with the reason, when the robot it names is no longer declared or its token unreadable."""
        run = run_store.get_run(session, run_id)
        checkpoint = run_store.latest_checkpoint(session, run_id)
        try:
            robot = self._robot(run.config.get("robot"))
        except ValueError as e:
            run_store.transition(session, run_id, "failed", error=str(e), finished_at=utcnow())
            return None
        return RunSpec(run_id, run.config, Path(run.work_dir), self.settings.cache_dir.resolve(),
                       Path(checkpoint.path) if checkpoint else None, self.settings.torch_threads,
                       self.observers.rate_hz, _history(session, run) if checkpoint is None and run.episodes else None,
                       robot, self.settings.cores_per_run)

    def _robot(self, name: str | None) -> RobotTarget | None:
        """The robot a run names, from this server's settings (a request never gives an address)."""
        if name is None:
            return None
        declared = self.settings.robots.get(name)
        if declared is None:
            raise ValueError(f"robot {name!r} is not declared in this server's settings (DBAP_ROBOTS); declared: "
                             f"{sorted(self.settings.robots) or 'none'}")
        return declared.target(name)

    # -- operator requests ----------------------------------------------------------------------
    def submit(self, config: RunConfig) -> int:
        """Queue a run; its id. Its files go to a folder of its own (storage.runs.create_run). A robot
        this server does not declare is a ValueError naming the robots it does."""
        self._robot(config.robot)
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
            link = self._links.get(run_id)
            with self._sessions.begin() as s:
                run = run_store.get_run(s, run_id)
                progress = with_pause(run.progress if run is not None else None, paused=True)
                paused = (link is not None and not link.stop_requested
                          and run_store.transition(s, run_id, "paused",
                                                   only_from=("running", "waiting_for_reset", "waiting_for_robot"),
                                                   progress=progress))
            if not paused:
                raise RunConflict(f"run {run_id} is {self._status(run_id)}"
                                  f"{' and stopping' if link and link.stop_requested else ''}: "
                                  "only a running run can be paused")
            link.pause()
        self._recorder.publish_run(run_id)

    def resume(self, run_id: int) -> None:
        """A paused run goes on; an interrupted one, or a failed one with a checkpoint, is queued to
        continue from its last checkpoint."""
        with self._lock:
            link = self._links.get(run_id)
            status = self._status(run_id)
            if status == "paused" and link is not None:
                to = ("waiting_for_reset" if link.waiting_reset is not None
                      else "waiting_for_robot" if link.waiting_robot else "running")
                with self._sessions.begin() as s:
                    progress = with_pause(run_store.get_run(s, run_id).progress, paused=False)
                    run_store.transition(s, run_id, to, only_from=("paused",), progress=progress)
                link.resume()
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
            link = self._links.get(run_id)
            with self._sessions.begin() as s:
                if link is not None:
                    run_store.update_run(s, run_id, stop_requested=True)
                elif run_store.transition(s, run_id, "stopped", only_from=("queued", "interrupted"),
                                          stop_requested=True, finished_at=utcnow()):
                    resets.cancel_pending(s, run_id)
                else:
                    raise RunConflict(f"run {run_id} is {self._status(run_id)}: it cannot be stopped")
            if link is not None:
                link.stop()
        self._recorder.publish_run(run_id)

    def delete(self, run_id: int) -> None:
        with self._lock:
            status = self._status(run_id)
            if run_id in self._links or status not in FINAL_STATUSES:
                raise RunConflict(f"run {run_id} is {status}: only a finished, stopped, failed or interrupted "
                                  "run can be deleted (stop it first)")
            with self._sessions.begin() as s:
                run = run_store.get_run(s, run_id)
                work_dir = Path(run.work_dir) if run.work_dir else None
                run_store.delete_run(s, run)
        runs_dir = self.settings.runs_dir.resolve()
        if work_dir is not None and work_dir.resolve().is_relative_to(runs_dir):
            shutil.rmtree(work_dir, ignore_errors=True)
        self.observers.notify("forget", run_id)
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
        self.observers.notify("rename", run_id, name)
        self._recorder.publish_run(run_id)

    def acknowledge(self, run_id: int, reset_id: int, by: str) -> AckResult:
        """The operator (or "auto") says the reset is done; the waiting worker goes on."""
        with self._lock:
            link = self._links.get(run_id)
        return link.acknowledge(reset_id, by) if link is not None else self._resets.acknowledge(run_id, reset_id, by)

    # -- what the API asks of a training run ----------------------------------------------------
    def worker_pid(self, run_id: int) -> int | None:
        """The process id of the run's worker while it trains (for an operator's `ps`, and the tests)."""
        with self._lock:
            link = self._links.get(run_id)
            return link.worker.pid if link is not None else None

    def has_policy(self, run_id: int) -> bool:
        """Whether the run trains now with a built loop that can answer a long-horizon query."""
        with self._lock:
            link = self._links.get(run_id)
            return link is not None and link.has_policy

    def query(self, run_id: int, start: int, goal: int) -> Future[dict[str, Any]] | None:
        """A long-horizon query on the live policy, answered by the worker (None: no live policy)."""
        with self._lock:
            link = self._links.get(run_id)
        return link.ask(start, goal) if link is not None else None

    def _gone(self, link: WorkerLink) -> None:
        """A run's worker is gone and its end stored: its slot goes to the next queued run."""
        with self._lock:
            self._links.pop(link.run_id, None)
        try:
            self._recorder.publish_run(link.run_id)
        except StorageFailed:
            log.exception("run %s's end could not be published", link.run_id)
        self._schedule()
