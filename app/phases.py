"""What a run is doing now, for the operator: its phase, how far the phase has come, how long the
run has taken and about how long the phase has left.

The worker reports its loop's stages over the pipe (app/messages.py Progress: "demos", "pretrain",
"offline", "evaluate"); the recorder stores them as phases in `Run.progress` with the time the phase
began, and episodes keep the "practising" phase up to date. The status says the rest (queued,
waiting for a reset, paused, stopping, and the final statuses)."""
from __future__ import annotations

from datetime import datetime
from typing import Any

from storage.models import FINAL_STATUSES, Run, utcnow

PHASES = ("queued", "starting", "demos", "pretraining", "practising", "evaluating", "waiting_for_reset", "paused",
          "stopping", *FINAL_STATUSES)
STAGE_PHASE = {"demos": "demos", "pretrain": "pretraining", "offline": "pretraining", "evaluate": "evaluating"}


def progress_fields(previous: dict[str, Any] | None, phase: str, done: int, total: int,
                    now: datetime | None = None) -> dict[str, Any]:
    """`Run.progress` for `phase` at `done` of `total`: a phase that goes on keeps the time and count
    it began at (its pace gives the estimate), a new one begins now."""
    now = now or utcnow()
    if previous and previous.get("phase") == phase and "since" in previous:
        since, done_since = previous["since"], previous["done_since"]
    else:
        since, done_since = now.isoformat(), done
    return {"phase": phase, "done": int(done), "total": int(total), "since": since, "done_since": done_since}


def phase_of(run: Run) -> str:
    """The run's phase: its final status, or what its worker does now (see the module's docstring)."""
    if run.status in FINAL_STATUSES:
        return run.status
    if run.stop_requested:
        return "stopping"
    if run.status != "running":
        return run.status  # queued, waiting_for_reset, paused
    phase = (run.progress or {}).get("phase")
    return phase or ("practising" if run.episodes else "starting")


def timing(run: Run, now: datetime | None = None) -> dict[str, Any]:
    """phase, phase_progress ({done, total} or None), elapsed_s (since the run started, to its end)
    and eta_s (seconds the current phase has left at the pace it has gone since it began; None when
    there is no pace yet or the run is not moving)."""
    now = now or utcnow()
    phase = phase_of(run)
    started = run.started_at
    elapsed = ((run.finished_at or now) - started).total_seconds() if started else None
    progress = run.progress if run.status not in FINAL_STATUSES else None
    eta = None
    if progress and phase == progress.get("phase") and "since" in progress:
        moved = progress["done"] - progress["done_since"]
        spent = (now - datetime.fromisoformat(progress["since"])).total_seconds()
        if moved > 0 and spent > 0:
            eta = max(0.0, (progress["total"] - progress["done"]) * spent / moved)
    return {"phase": phase, "elapsed_s": None if elapsed is None else max(0.0, elapsed), "eta_s": eta,
            "phase_progress": {"done": progress["done"], "total": progress["total"]} if progress else None}
