"""Queries on human resets (paper, Algorithm 2: a reset every `reset_every` episodes).

The acknowledgement is a single conditional UPDATE (`WHERE status = 'pending'`): of two concurrent
acks exactly one changes a row, so a reset can never be acknowledged twice."""
from __future__ import annotations

from enum import Enum

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from storage import runs as run_store
from storage.models import REASON_MAX, Reset, utcnow


class AckResult(Enum):
    ACKNOWLEDGED = "acknowledged"
    NOT_FOUND = "not_found"
    NOT_PENDING = "not_pending"


def request_reset(session: Session, run_id: int, number: int, episode: int, episodes_since_last: int,
                  reason: str | None = None) -> Reset:
    """The run's `number`-th reset: created pending, or the existing row if a run resumed from a
    checkpoint asks for a reset it had already asked for (never a second record). `reason` is kept
    to its column's length."""
    existing = session.scalars(select(Reset).where(Reset.run_id == run_id, Reset.kind == "reset",
                                                   Reset.number == number)).first()
    if existing is not None:
        return existing
    return _pending(session, Reset(run_id=run_id, number=number, kind="reset", episode=episode,
                                   episodes_since_last=episodes_since_last), reason)


def request_setup(session: Session, run_id: int, episode: int, target_state: int, reading: int,
                  reason: str | None = None) -> Reset:
    """A setup of goal state `target_state` for an evaluation task, pending: always a new row (a
    resumed run's evaluation asks a human again, the scene having changed since)."""
    last = session.scalar(select(func.max(Reset.number)).where(Reset.run_id == run_id, Reset.kind == "setup"))
    return _pending(session, Reset(run_id=run_id, number=(last or 0) + 1, kind="setup", episode=episode,
                                   episodes_since_last=0, target_state=target_state, reading=reading), reason)


def _pending(session: Session, reset: Reset, reason: str | None) -> Reset:
    reset.status, reset.reason = "pending", reason[:REASON_MAX] if reason else None
    session.add(reset)
    session.flush()
    return reset


def acknowledge(session: Session, run_id: int, reset_id: int, by: str) -> AckResult:
    """Mark a pending reset done by `by`; a run waiting for it goes back to `running`."""
    changed = session.execute(
        update(Reset).where(Reset.id == reset_id, Reset.run_id == run_id, Reset.status == "pending")
        .values(status="acknowledged", acknowledged_at=utcnow(), acknowledged_by=by)
        .execution_options(synchronize_session=False)).rowcount
    if changed == 1:
        run_store.transition(session, run_id, "running", only_from=("waiting_for_reset",))
        return AckResult.ACKNOWLEDGED
    exists = session.scalar(select(func.count()).where(Reset.id == reset_id, Reset.run_id == run_id))
    return AckResult.NOT_PENDING if exists else AckResult.NOT_FOUND


def cancel_pending(session: Session, run_id: int) -> int:
    """A stopped run will never use its pending reset: mark it cancelled so no banner asks for it."""
    return session.execute(update(Reset).where(Reset.run_id == run_id, Reset.status == "pending")
                           .values(status="cancelled").execution_options(synchronize_session=False)).rowcount


def reopen_cancelled(session: Session, run_id: int, after_episode: int) -> int:
    """A failed run resumed from the checkpoint of `after_episode` owes again the resets its failure
    cancelled after that episode: its loop asks for them again, as the same resets."""
    return session.execute(update(Reset).where(Reset.run_id == run_id, Reset.kind == "reset",
                                               Reset.status == "cancelled", Reset.episode > after_episode)
                           .values(status="pending").execution_options(synchronize_session=False)).rowcount


def get_reset(session: Session, reset_id: int) -> Reset | None:
    return session.get(Reset, reset_id)


def list_resets(session: Session, *, offset: int, limit: int, status: str | None = None,
                run_id: int | None = None, kind: str | None = None) -> tuple[list[Reset], int]:
    """Newest first, optionally only one status, one run and/or one kind (reset, setup)."""
    query = select(Reset)
    if kind is not None:
        query = query.where(Reset.kind == kind)
    if status is not None:
        query = query.where(Reset.status == status)
    if run_id is not None:
        query = query.where(Reset.run_id == run_id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Reset.id.desc()).offset(offset).limit(limit)).all()
    return list(rows), total
