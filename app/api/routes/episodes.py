"""A run's practice episodes: the list (flagged ones on their own), one episode with its replay
trajectory, an operator's flag and note, and the replay in the viser 3D view."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import RedirectResponse
from sqlalchemy.orm import Session

from app.api.deps import (EpisodeIndex, Limit, Offset, OperatorDep, ReplayRateDep, RunId, SessionDep, SettingsDep,
                          stored_run)
from app.api.public import stored_trajectory, trajectory_public
from app.api.schemas import EpisodeDetail, EpisodeMark, EpisodePublic, Message, Page
from core.config import RunConfig
from storage import records
from storage.models import Episode

router = APIRouter(prefix="/runs/{run_id}/episodes", tags=["episodes"], responses={404: {"model": Message}})


def _episode(session: Session, run_id: int, index: int) -> tuple[RunConfig, Episode]:
    """The run's config and its episode `index`, or a 404 naming what is missing."""
    config = RunConfig.model_validate(stored_run(session, run_id).config)
    episode = records.get_episode(session, run_id, index)
    if episode is None:
        raise HTTPException(404, f"run {run_id} has no episode {index}")
    return config, episode


@router.get("", response_model=Page[EpisodePublic])
def list_episodes(run_id: RunId, session: SessionDep, offset: Offset = 0, limit: Limit = 100,
                  flagged: bool | None = None) -> Page[EpisodePublic]:
    """Practice episodes in order (episode 1 first); `?flagged=true` lists the flagged ones."""
    stored_run(session, run_id)
    rows, total = records.list_episodes(session, run_id, offset=offset, limit=limit, flagged=flagged)
    return Page(items=[EpisodePublic.model_validate(e) for e in rows], total=total)


@router.get("/{index}", response_model=EpisodeDetail)
def get_episode(run_id: RunId, index: EpisodeIndex, session: SessionDep) -> EpisodeDetail:
    """One episode with its trajectory: the arm's and the elements' joint positions per frame."""
    config, episode = _episode(session, run_id, index)
    detail = EpisodeDetail.model_validate(episode)
    trajectory = stored_trajectory(session, episode)
    if trajectory is not None:
        detail.trajectory = trajectory_public(config.elements, episode, trajectory)
    return detail


@router.patch("/{index}", response_model=EpisodePublic, responses={422: {"description": "invalid flag or note"}})
def mark_episode(run_id: RunId, index: EpisodeIndex, mark: EpisodeMark, session: SessionDep,
                 _: OperatorDep) -> EpisodePublic:
    """Flag an episode (to come back to it) and / or note on it."""
    _, episode = _episode(session, run_id, index)
    records.mark_episode(session, episode, **mark.model_dump(exclude_unset=True))
    session.commit()
    return EpisodePublic.model_validate(episode)


@router.get("/{index}/replay", response_class=RedirectResponse, status_code=307,
            responses={307: {"description": "to the viser 3D view, whose tab that opens plays this episode"},
                       404: {"model": Message, "description": "unknown run or episode, no trajectory, or no 3D view"},
                       429: {"model": Message, "description": "too many replay links followed (Retry-After)"}})
def replay_episode(run_id: RunId, index: EpisodeIndex, request: Request, session: SessionDep,
                   settings: SettingsDep, _: ReplayRateDep) -> RedirectResponse:
    """The episodes table's "Replay": redirects to a 3D view tab that plays the episode (play /
    pause and a scrubber there), built when that tab connects (app/api/replays.py). The GET itself
    changes nothing, in no viewer; at most `replays_per_minute` a minute per client and
    `replays_per_minute_in_all` in all: 429 beyond."""
    _, episode = _episode(session, run_id, index)
    viewer = request.app.state.viewer
    if viewer is None:
        raise HTTPException(404, "the 3D view is off on this server (started with --no-viser)")
    if records.get_trajectory(session, episode) is None:
        raise HTTPException(404, f"episode {index} of run {run_id} was recorded without a trajectory")
    return RedirectResponse(viewer.link(settings.viser_address(viewer.port), viewer.replay_path(str(run_id), index)),
                            status_code=307)
