"""Operator long-horizon queries (paper, Section 6: command the planner's sub-goals one after the
other with the goal-conditioned policy): queued from the API, run one at a time on their own thread
so they never hold up the API, polled by the client, announced on the bus. A training run's worker
answers them with its live policy; other runs are restored from their newest checkpoint."""
from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy.orm import Session, sessionmaker

from app.api.bus import EventBus
from app.api.schemas import LongHorizonJobPublic
from app.config import Settings
from app.runs.errors import RunConflict
from app.runs.scheduler import JobRunner
from core.config import RunConfig
from storage import long_horizon as lh_store
from storage import runs as run_store

if TYPE_CHECKING:
    from core.practice import PracticeLoop

log = logging.getLogger(__name__)


QUERY_TIMEOUT_S = 600.0  # a worker that has not answered by then fails the query


class LongHorizonQueries:
    """Runs each query on the run's current policy: the worker's while it trains (a policy snapshot
    there, beside practice), else a loop restored here from its newest checkpoint (kept for the next
    query of the same run)."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], bus: EventBus, runner: JobRunner) -> None:
        self._settings, self._sessions, self._bus, self._runner = settings, sessions, bus, runner
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="long-horizon")
        self._offline: tuple[int, str, PracticeLoop] | None = None  # (run, checkpoint, loop) last restored

    def submit(self, run_id: int, start: int, goal: int) -> LongHorizonJobPublic:
        with self._sessions.begin() as s:
            if not self._runner.has_policy(run_id) and run_store.latest_checkpoint(s, run_id) is None:
                raise RunConflict(f"run {run_id} has no policy to query yet: it is still preparing, "
                                  "or it ended without a checkpoint")
            job = LongHorizonJobPublic.model_validate(lh_store.create_job(s, run_id, start, goal))
        self._pool.submit(self._run, job.id, run_id, start, goal)
        return job

    def get(self, run_id: int, job_id: int) -> LongHorizonJobPublic | None:
        with self._sessions() as s:
            job = lh_store.get_job(s, run_id, job_id)
            return LongHorizonJobPublic.model_validate(job) if job else None

    def shutdown(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    def _run(self, job_id: int, run_id: int, start: int, goal: int) -> None:
        with self._sessions.begin() as s:
            lh_store.set_job(s, job_id, "running")
        try:
            live = self._runner.query(run_id, start, goal)
            result = (live.result(QUERY_TIMEOUT_S) if live is not None
                      else asdict(self._offline_loop(run_id).long_horizon(start, goal)))
            with self._sessions.begin() as s:
                lh_store.set_job(s, job_id, "done", result=result)
        except Exception as e:  # reported on the job; the server goes on
            log.exception("long-horizon query %s of run %s failed", job_id, run_id)
            with self._sessions.begin() as s:
                lh_store.set_job(s, job_id, "failed", error=f"{type(e).__name__}: {e}")
        job = self.get(run_id, job_id)
        if job is not None:
            self._bus.publish("long_horizon", job.model_dump(mode="json"))
            if job.path:
                self._runner.observers.notify("show_path", run_id, job.path)

    def _offline_loop(self, run_id: int) -> PracticeLoop:
        from app.assembly import build_loop  # torch and MuJoCo, only for a run that is not training
        from core.practice import ImmediateResetGate

        with self._sessions() as s:
            run = run_store.get_run(s, run_id)
            checkpoint = run_store.latest_checkpoint(s, run_id)
            if run is None or checkpoint is None:
                raise RunConflict(f"run {run_id} has no checkpoint to restore a policy from")
            config, work_dir = RunConfig.model_validate(run.config), Path(run.work_dir)
        if self._offline is None or self._offline[:2] != (run_id, checkpoint.path):
            from app.assembly import build_loop  # the training stack, only once a query needs a policy
            from core.practice import ImmediateResetGate

            loop = build_loop(config, work_dir, ImmediateResetGate(), cache_dir=self._settings.cache_dir,
                              resume_from=Path(checkpoint.path))
            self._offline = (run_id, checkpoint.path, loop)
        return self._offline[2]
