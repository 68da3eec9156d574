"""Human resets: the list the pending-reset banner polls, a run's reset history, and the operator's
"Reset done"."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.api.deps import Limit, Offset, OperatorDep, ResetId, RunFilter, RunId, RunnerDep, SessionDep, stored_run
from app.api.public import reset_public
from app.api.schemas import Message, Page, ResetPublic, ResetStatus
from storage import resets
from storage.resets import AckResult

router = APIRouter(tags=["resets"], responses={404: {"model": Message}})


@router.get("/resets", response_model=Page[ResetPublic])
def list_resets(session: SessionDep, status: ResetStatus | None = None,
                run_id: RunFilter = None, offset: Offset = 0, limit: Limit = 100) -> Page[ResetPublic]:
    """Resets, newest first; `?status=pending` is what the operator still has to do."""
    rows, total = resets.list_resets(session, offset=offset, limit=limit, status=status, run_id=run_id)
    return Page(items=[reset_public(r) for r in rows], total=total)


@router.get("/runs/{run_id}/resets", response_model=Page[ResetPublic])
def run_reset_history(run_id: RunId, session: SessionDep, offset: Offset = 0,
                      limit: Limit = 100) -> Page[ResetPublic]:
    """The run's resets, newest first: when each was asked for and why, who acknowledged it and when,
    and how long the robot waited."""
    stored_run(session, run_id)
    rows, total = resets.list_resets(session, offset=offset, limit=limit, run_id=run_id)
    return Page(items=[reset_public(r) for r in rows], total=total)


@router.post("/runs/{run_id}/resets/{reset_id}/ack", response_model=ResetPublic, responses={409: {"model": Message}})
def acknowledge_reset(run_id: RunId, reset_id: ResetId, runner: RunnerDep,
                      session: SessionDep, operator: OperatorDep) -> ResetPublic:
    """The operator has reset the scene (in simulation the run now performs env.reset()) and the
    run goes on. Acknowledging twice, or a reset that is not pending, is a 409 that says who
    acknowledged it and when."""
    result = runner.acknowledge(run_id, reset_id, by=operator)
    if result is AckResult.NOT_FOUND:
        raise HTTPException(404, f"run {run_id} has no reset {reset_id}")
    reset = reset_public(resets.get_reset(session, reset_id))
    if result is AckResult.NOT_PENDING:
        by = f" by {reset.acknowledged_by}" if reset.acknowledged_by else ""
        at = f" at {reset.acknowledged_at.isoformat(timespec='seconds')}" if reset.acknowledged_at else ""
        raise HTTPException(409, f"reset {reset_id} of run {run_id} is already {reset.status}{by}{at}")
    return reset
