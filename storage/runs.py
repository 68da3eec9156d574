"""Queries on runs: create, read, list, status changes and start-up recovery.

Status changes are conditional UPDATEs (`WHERE status IN (...)`), so a worker thread and an API
request racing on the same run can never both win (e.g. a stop and a reset acknowledgement)."""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from storage.models import Checkpoint, LongHorizonJob, Reset, Run, utcnow


def create_run(session: Session, config: dict[str, Any]) -> Run:
    run = Run(status="queued", config=config)
    session.add(run)
    session.flush()
    return run


def get_run(session: Session, run_id: int) -> Run | None:
    return session.get(Run, run_id)


def list_runs(session: Session, *, offset: int, limit: int, status: str | None = None) -> tuple[list[Run], int]:
    """Newest first; `status` filters. Returns (page, total matching)."""
    query = select(Run)
    if status is not None:
        query = query.where(Run.status == status)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Run.id.desc()).offset(offset).limit(limit)).all()
    return list(rows), total


def transition(session: Session, run_id: int, to: str, allowed_from: Iterable[str], **fields: Any) -> bool:
    """Set the run's status to `to` only if it is now one of `allowed_from`; True if it changed."""
    result = session.execute(update(Run).where(Run.id == run_id, Run.status.in_(tuple(allowed_from)))
                             .values(status=to, **fields).execution_options(synchronize_session=False))
    return result.rowcount == 1


def update_run(session: Session, run_id: int, **fields: Any) -> None:
    session.execute(update(Run).where(Run.id == run_id).values(**fields).execution_options(synchronize_session=False))


def queued_run_ids(session: Session) -> list[int]:
    """Runs waiting for a training slot, oldest first (first come, first served)."""
    return list(session.scalars(select(Run.id).where(Run.status == "queued").order_by(Run.id)))


def mark_dead_runs_interrupted(session: Session) -> list[int]:
    """At start-up no worker owns any run: those a dead process left running, waiting for a reset or
    paused become `interrupted` (resumable from their last checkpoint, issue 7), and long-horizon
    queries it left unfinished fail. Queued runs stay queued: they had not started and simply start now."""
    dead = list(session.scalars(select(Run.id).where(Run.status.in_(("running", "waiting_for_reset", "paused")))))
    if dead:
        session.execute(update(Run).where(Run.id.in_(dead))
                        .values(status="interrupted", progress=None, error="the server stopped while the run was active")
                        .execution_options(synchronize_session=False))
    session.execute(update(LongHorizonJob).where(LongHorizonJob.status.in_(("queued", "running")))
                    .values(status="failed", error="the server stopped before the query finished", finished_at=utcnow())
                    .execution_options(synchronize_session=False))
    return dead


def latest_checkpoint(session: Session, run_id: int) -> Checkpoint | None:
    """The newest checkpoint whose directory still exists (the loop keeps only the last few)."""
    for checkpoint in session.scalars(select(Checkpoint).where(Checkpoint.run_id == run_id)
                                      .order_by(Checkpoint.episode.desc(), Checkpoint.id.desc())):
        if Path(checkpoint.path).exists():
            return checkpoint
    return None


def pending_reset(session: Session, run_id: int) -> Reset | None:
    return session.scalars(select(Reset).where(Reset.run_id == run_id, Reset.status == "pending")
                           .order_by(Reset.id.desc()).limit(1)).first()


def delete_run(session: Session, run: Run) -> None:
    """Delete the run and, through ON DELETE CASCADE, everything recorded about it."""
    session.delete(run)
