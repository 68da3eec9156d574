"""Rows as the API shows them, for the routes and for what the server publishes on the event bus
(the same shape either way, so a browser can take a run from GET or from SSE)."""
from __future__ import annotations

from sqlalchemy.orm import Session

from app.api.schemas import PhaseProgress, ResetPublic, RunPublic, TrajectoryPublic
from app.runs.phases import timing
from app.runs.trajectories import STEP_S, Trajectory
from storage import records
from storage import runs as run_store
from storage.models import Episode, Reset, Run, utcnow


def run_public(session: Session, run: Run) -> RunPublic:
    """A run with its phase, timing and pending reset, if one waits for the operator."""
    pending = run_store.pending_reset(session, run.id)
    public = RunPublic.model_validate(run)
    now = timing(run)
    public.phase, public.elapsed_s, public.eta_s = now["phase"], now["elapsed_s"], now["eta_s"]
    public.phase_progress = PhaseProgress(**now["phase_progress"]) if now["phase_progress"] else None
    public.pending_reset = reset_public(pending) if pending else None
    return public


def reset_public(reset: Reset) -> ResetPublic:
    """A reset with how long the robot waited for it (so far, while it is pending)."""
    public = ResetPublic.model_validate(reset)
    if reset.status != "cancelled":
        public.waited_s = max(0.0, ((reset.acknowledged_at or utcnow()) - reset.requested_at).total_seconds())
    return public


def stored_trajectory(session: Session, episode: Episode) -> Trajectory | None:
    row = records.get_trajectory(session, episode)
    return None if row is None else Trajectory.from_bytes(row.stride, row.frames)


def trajectory_public(elements: list[str], episode: Episode, trajectory: Trajectory) -> TrajectoryPublic:
    """An episode's replay frames as the API and the export show them."""
    return TrajectoryPublic(commanded_goal=episode.commanded_goal, elements=elements, stride=trajectory.stride,
                            step_s=STEP_S, arm_qpos=trajectory.arm.tolist(), element_qpos=trajectory.elements.tolist())
