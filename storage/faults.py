"""Queries on a run's robot faults (storage.models.RobotFault): opened when the robot stops answering
(or the episode it cost is aborted), resolved when it answers again."""
from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.models import REASON_MAX, RobotFault, utcnow


def open_fault(session: Session, run_id: int) -> RobotFault | None:
    """The run's unresolved fault, if it has one."""
    return session.scalars(select(RobotFault).where(RobotFault.run_id == run_id, RobotFault.resolved_at.is_(None))
                           .order_by(RobotFault.id.desc())).first()


def record_fault(session: Session, run_id: int, episode: int, reason: str, restarted: bool = False,
                 aborted_episode: int | None = None, aborted_steps: int | None = None) -> RobotFault:
    """The run's robot failed: the open fault takes what is new (the aborted episode comes first, the
    loop's word that the run waits next), or a fault is opened."""
    fault = open_fault(session, run_id)
    if fault is None:
        fault = RobotFault(run_id=run_id, episode=episode, reason=reason[:REASON_MAX], restarted=restarted)
        session.add(fault)
    fault.restarted = fault.restarted or restarted
    if aborted_episode is not None:
        fault.aborted_episode, fault.aborted_steps = aborted_episode, aborted_steps
    session.flush()
    return fault


def resolve_fault(session: Session, run_id: int, restarted: bool) -> RobotFault | None:
    """The robot answers again: the open fault ends now."""
    fault = open_fault(session, run_id)
    if fault is not None:
        fault.resolved_at = utcnow()
        fault.restarted = fault.restarted or restarted
        session.flush()
    return fault


def list_faults(session: Session, run_id: int, *, offset: int, limit: int) -> tuple[list[RobotFault], int]:
    """The run's faults, newest first."""
    query = select(RobotFault).where(RobotFault.run_id == run_id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    return list(session.scalars(query.order_by(RobotFault.id.desc()).offset(offset).limit(limit))), total
