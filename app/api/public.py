"""Rows as the API shows them, for the routes and for what the server publishes on the event bus
(the same shape either way, so a browser can take a run from GET or from SSE)."""
from __future__ import annotations

from sqlalchemy.orm import Session

from app.api.schemas import ResetPublic, RunPublic
from storage import runs as run_store
from storage.models import Reset, Run


def run_public(session: Session, run: Run) -> RunPublic:
    """A run with its pending reset if one waits for the operator."""
    pending = run_store.pending_reset(session, run.id)
    public = RunPublic.model_validate(run)
    public.pending_reset = ResetPublic.model_validate(pending) if pending else None
    return public


def reset_public(reset: Reset) -> ResetPublic:
    return ResetPublic.model_validate(reset)
