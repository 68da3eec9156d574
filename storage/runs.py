"""Queries on runs: create, read, list, status changes and start-up recovery.

Every status change goes through `transition`, which allows only the moves in `TRANSITIONS` and is
a conditional UPDATE (`WHERE status IN (...)`), so the server's runner and an API request racing on
the same run can never both win (e.g. a stop and a reset acknowledgement)."""
from __future__ import annotations

import secrets

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from storage.models import Checkpoint, LongHorizonJob, Reset, Run, utcnow


def create_run(session: Session, config: dict[str, Any], runs_dir: Path | None = None) -> Run:
    """A new queued run. With `runs_dir`, its files go to a folder of its own there that no other
    database names (the id with a random suffix), so a run never finds another run's checkpoints in
    it — the server's runs and the reproduction suites' alike."""
    run = Run(status="queued", config=config)
    session.add(run)
    session.flush()
    if runs_dir is not None:
        run.work_dir = str(Path(runs_dir).resolve() / f"{run.id}-{secrets.token_hex(4)}")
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


# status -> the statuses it may become. A run is queued, trains (running, waiting for a human reset
# or setup, waiting for its robot to answer again, paused) and ends stopped, finished or failed; a server that stops under it leaves it interrupted,
# and resume queues it again. An interrupted run may also end finished or failed: a reproduce suite
# (app/reproduce) owns its runs outside any server, and a server started meanwhile marks them interrupted.
# A failed run with a checkpoint may be queued again too (resume: its worker died, or storage failed).
_TRAINING_ENDS = {"finished", "stopped", "failed", "interrupted"}
TRANSITIONS: dict[str, frozenset[str]] = {
    "queued": frozenset({"running", "stopped"}),
    "running": frozenset({"waiting_for_reset", "waiting_for_robot", "paused", *_TRAINING_ENDS}),
    "waiting_for_reset": frozenset({"running", "waiting_for_robot", "paused", *_TRAINING_ENDS}),
    "waiting_for_robot": frozenset({"running", "waiting_for_reset", "paused", *_TRAINING_ENDS}),
    "paused": frozenset({"running", "waiting_for_reset", "waiting_for_robot", *_TRAINING_ENDS}),
    "interrupted": frozenset({"queued", "stopped", "finished", "failed"}),
    "failed": frozenset({"queued"}),
    "stopped": frozenset(), "finished": frozenset(),
}


def sources_of(to: str) -> tuple[str, ...]:
    """Every status a run may leave for `to`."""
    return tuple(source for source, targets in TRANSITIONS.items() if to in targets)


def transition(session: Session, run_id: int, to: str, only_from: Iterable[str] | None = None, **fields: Any) -> bool:
    """Set the run's status to `to` if `TRANSITIONS` allows it from the status it has now (narrowed to
    `only_from` when given); True if it changed."""
    allowed = sources_of(to)
    if only_from is not None:
        narrowed = tuple(only_from)
        if not set(narrowed) <= set(allowed):
            raise ValueError(f"a run cannot go from {sorted(set(narrowed) - set(allowed))} to {to!r}")
        allowed = narrowed
    result = session.execute(update(Run).where(Run.id == run_id, Run.status.in_(allowed))
                             .values(status=to, **fields).execution_options(synchronize_session=False))
    return result.rowcount == 1


def update_run(session: Session, run_id: int, **fields: Any) -> None:
    session.execute(update(Run).where(Run.id == run_id).values(**fields).execution_options(synchronize_session=False))


def queued_run_ids(session: Session) -> list[int]:
    """Runs waiting for a training slot, oldest first (first come, first served)."""
    return list(session.scalars(select(Run.id).where(Run.status == "queued").order_by(Run.id)))


def mark_dead_runs_interrupted(session: Session) -> list[int]:
    """At start-up no worker owns any run: those a dead process left running, waiting for a reset or
    paused become `interrupted` (resumable from their last checkpoint), and long-horizon
    queries it left unfinished fail. Queued runs stay queued: they had not started and simply start now."""
    dead = list(session.scalars(select(Run.id).where(Run.status.in_(sources_of("interrupted")))))
    for run_id in dead:
        transition(session, run_id, "interrupted", progress=None, error="the server stopped while the run was active")
    session.execute(update(LongHorizonJob).where(LongHorizonJob.status.in_(("queued", "running")))
                    .values(status="failed", error="the server stopped before the query finished", finished_at=utcnow())
                    .execution_options(synchronize_session=False))
    return dead


def latest_checkpoint(session: Session, run_id: int) -> Checkpoint | None:
    """The newest checkpoint this database recorded whose directory still exists inside the run's own
    folder (the loop keeps only the last few). Files it did not record are never taken for the run's."""
    run = session.get(Run, run_id)
    work_dir = Path(run.work_dir).resolve() if run is not None and run.work_dir else None
    for checkpoint in session.scalars(select(Checkpoint).where(Checkpoint.run_id == run_id)
                                      .order_by(Checkpoint.episode.desc(), Checkpoint.id.desc())):
        path = Path(checkpoint.path).resolve()
        if path.exists() and (work_dir is None or path.is_relative_to(work_dir)):
            return checkpoint
    return None


def pending_reset(session: Session, run_id: int) -> Reset | None:
    return session.scalars(select(Reset).where(Reset.run_id == run_id, Reset.status == "pending")
                           .order_by(Reset.id.desc()).limit(1)).first()


def delete_run(session: Session, run: Run) -> None:
    """Delete the run and, through ON DELETE CASCADE, everything recorded about it."""
    session.delete(run)
