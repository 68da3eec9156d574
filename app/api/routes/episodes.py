"""A run's practice episodes: the list (flagged ones on their own), one episode with its replay
trajectory, an operator's flag and note, and the replay in the viser 3D view."""
from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import RedirectResponse
from sqlalchemy.orm import Session

if TYPE_CHECKING:
    from app.viz.plots import CurveData

from app.api.deps import EpisodeIndex, Limit, Offset, OperatorDep, RunId, SessionDep, SettingsDep, stored_run
from app.api.public import stored_trajectory, trajectory_public
from app.api.schemas import EpisodeDetail, EpisodeMark, EpisodePublic, GraphEdgePublic, Message, Page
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
            responses={307: {"description": "to the viser 3D view, playing this episode in the tab that opens it"},
                       404: {"model": Message, "description": "unknown run or episode, no trajectory, or no 3D view"}})
def replay_episode(run_id: RunId, index: EpisodeIndex, request: Request, session: SessionDep,
                   settings: SettingsDep) -> RedirectResponse:
    """The episodes table's "Replay": offers the episode to viser (play / pause and a scrubber there)
    and redirects to a 3D view that opens it. Only the tab that follows the redirect plays it; what
    other tabs show does not change."""
    config, episode = _episode(session, run_id, index)
    viewer = request.app.state.viewer
    if viewer is None:
        raise HTTPException(404, "the 3D view is off on this server (started with --no-viser)")
    trajectory = stored_trajectory(session, episode)
    if trajectory is None:
        raise HTTPException(404, f"episode {index} of run {run_id} was recorded without a trajectory")
    from app.viz.replay import EpisodeReplay

    edges = [GraphEdgePublic.model_validate(e).model_dump() for e in records.graph_edges(session, run_id)]
    path = viewer.offer_replay(f"run {run_id} · episode {index} (replay)",
                               EpisodeReplay(config.elements, trajectory, episode.commanded_goal, edges, episode.density),
                               run_id, _stored_curves(session, run_id, config.n_goals))
    return RedirectResponse(viewer.link(settings.viser_address(viewer.port), path), status_code=307)


def _stored_curves(session: Session, run_id: int, n_goals: int) -> CurveData:
    """The run's practice curves as stored (entropy and human resets per episode, success per
    evaluation): what the replay's tab draws beside the episode."""
    from app.viz.plots import CurveData

    curves = CurveData(n_goals)
    for index, entropy, resets in records.episode_series(session, run_id):
        curves.entropy_episode.append(index)
        curves.entropy_bits.append(entropy)
        curves.reset_episode.append(index)
        curves.human_resets.append(resets)
    for evaluation in records.list_evaluations(session, run_id, offset=0, limit=10_000)[0]:
        curves.eval_episode.append(evaluation.episode)
        curves.success_rate.append(evaluation.success_rate)
    return curves
