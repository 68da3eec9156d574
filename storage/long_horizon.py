"""Queries on operator long-horizon queries: queued → running → done | failed, polled by the client."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from storage.models import LongHorizonJob, utcnow


def create_job(session: Session, run_id: int, start: int, goal: int) -> LongHorizonJob:
    job = LongHorizonJob(run_id=run_id, start=start, goal=goal, status="queued")
    session.add(job)
    session.flush()
    return job


def get_job(session: Session, run_id: int, job_id: int) -> LongHorizonJob | None:
    return session.scalars(select(LongHorizonJob).where(LongHorizonJob.id == job_id,
                                                        LongHorizonJob.run_id == run_id)).first()


def set_job(session: Session, job_id: int, status: str, *, result: Mapping[str, Any] | None = None,
            error: str | None = None) -> None:
    """Move a job on; `result` is a core.events.TaskResult as a dict (success, path, subgoals, path_length)."""
    values: dict[str, Any] = {"status": status, "error": error}
    if result is not None:
        values.update({k: result[k] for k in ("success", "path", "subgoals", "path_length")})
    if status in ("done", "failed"):
        values["finished_at"] = utcnow()
    session.execute(update(LongHorizonJob).where(LongHorizonJob.id == job_id).values(**values)
                    .execution_options(synchronize_session=False))
