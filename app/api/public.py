"""Rows as the API shows them, for the routes and for what the server publishes on the event bus
(the same shape either way, so a browser can take a run from GET or from SSE), and for the export.

A run started over the API stores its dataset's full path on the server (the worker opens it), but
reads are open without a token: a run's config is shown with its dataset relative to the datasets
folder, the name a new run gives for it (`config_public`). The folder is the server's, which its
sessions carry (`DATASETS_FOLDER` in `Session.info`, set where the app makes its session factory),
so the recorder's publishing, the routes and the export all show the same name."""
from __future__ import annotations

from pathlib import PurePath
from typing import Any

from sqlalchemy.orm import Session

from app.api.schemas import PhaseProgress, ResetPublic, RobotFaultPublic, RobotLinkPublic, RunPublic, TrajectoryPublic
from app.runs.phases import timing
from app.runs.trajectories import STEP_S, Trajectory
from storage import faults, records
from storage import runs as run_store
from storage.models import Episode, Reset, Run, utcnow

DATASETS_FOLDER = "dbap.datasets_folder"  # the key of Session.info naming the server's datasets folder


def run_public(session: Session, run: Run) -> RunPublic:
    """A run with its phase, timing, the pending reset or setup, if one waits for the operator, and, on
    a robot, its link and the fault it waits on."""
    pending = run_store.pending_reset(session, run.id)
    fault = faults.open_fault(session, run.id) if run.robot is not None else None
    public = _dataset_shown(session, run, RunPublic.model_validate(run))
    public.robot = RobotLinkPublic.model_validate(run.robot) if run.robot else None
    public.robot_fault = RobotFaultPublic.model_validate(fault) if fault else None
    now = timing(run)
    public.phase, public.elapsed_s, public.eta_s = now["phase"], now["elapsed_s"], now["eta_s"]
    public.phase_progress = PhaseProgress(**now["phase_progress"]) if now["phase_progress"] else None
    public.pending_reset = reset_public(pending, run) if pending else None
    return public


def _dataset_shown(session: Session, run: Run, public: RunPublic) -> RunPublic:
    """`public` with the run's dataset named as the API shows it, in its config and in its error (a
    loader's error names the file it could not read)."""
    stored, shown = run.config.get("dataset"), config_public(session, run).get("dataset")
    if stored and shown != stored:
        public.config = public.config.model_copy(update={"dataset": shown})
        public.error = public.error.replace(stored, shown) if public.error else None
    return public


def reset_public(reset: Reset, run: Run | None = None) -> ResetPublic:
    """A reset with how long the robot waited for it (so far, while it is pending); a setup with its
    goal state in words (from `run`, or the reset's own run)."""
    public = ResetPublic.model_validate(reset)
    if reset.target_state is not None:
        labels = (run or reset.run).goal_labels or []
        public.target_label = labels[reset.target_state] if reset.target_state < len(labels) else None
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


def shown_dataset(path: str, folder: PurePath | None) -> str:
    """A stored dataset path as the API shows it: relative to the datasets `folder`; a path outside
    it (or with no folder known) by its file name alone, never where the server keeps it."""
    stored = PurePath(path)
    if not stored.is_absolute():
        return path
    if folder is not None and stored.is_relative_to(folder):
        return stored.relative_to(folder).as_posix()
    return stored.name


def config_public(session: Session, run: Run) -> dict[str, Any]:
    """The run's config as submitted, its dataset (if any) named as the API shows it."""
    config = dict(run.config)
    if config.get("dataset"):
        config["dataset"] = shown_dataset(config["dataset"], session.info.get(DATASETS_FOLDER))
    return config
