"""Runs: start, history, control, and what each run recorded (episodes, task graph, density, evaluations)."""
from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Request, Response, status
from sqlalchemy.orm import Session

from app.api import dataset_folder
from app.api.deps import Limit, Offset, OperatorDep, RunId, RunnerDep, SessionDep, SettingsDep, stored_run
from app.api.public import run_public
from app.api.read_cache import CONDITIONAL, cached
from app.api.schemas import (DensityPublic, EvaluationPublic, GraphEdgePublic, GraphNode, GraphPublic,
                             Message, Page, RunAnnotation, RunPublic, RunStatus)
from core.config import RunConfig
from core.presets import PRESETS
from storage import records
from storage import runs as run_store

router = APIRouter(prefix="/runs", tags=["runs"], responses={404: {"model": Message}})

@router.post("", status_code=status.HTTP_201_CREATED, response_model=RunPublic,
             responses={422: {"description": "invalid run configuration"}})
def start_run(config: RunConfig, runner: RunnerDep, settings: SettingsDep, session: SessionDep,
              _: OperatorDep) -> RunPublic:
    """Queue a practice run; it starts training as soon as a training slot is free. `dataset` names a
    file of the datasets folder (GET /api/datasets); the run records its full path on the server."""
    try:  # what the named preset refuses (an anchor on a preset whose learner is not IQL), before it is queued
        PRESETS[config.preset].low_level_config(config)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    if config.dataset is not None:
        try:
            path = dataset_folder.resolve(config.dataset, settings.datasets_folder,
                                          dataset_folder.database_file(settings.db_url))
        except dataset_folder.DatasetRefused as e:
            raise HTTPException(422, str(e)) from None
        config = config.model_copy(update={"dataset": str(path)})
    try:
        run_id = runner.submit(config)
    except ValueError as e:  # a robot this server does not declare
        raise HTTPException(422, f"robot: {e}") from None
    return _now(session, run_id)


def _now(session: Session, run_id: int) -> RunPublic:
    """The run as it is after the runner acted on it."""
    session.expire_all()
    return run_public(session, stored_run(session, run_id))


def _runs_page(session: Session, offset: int, limit: int, status: str | None) -> Page[RunPublic]:
    rows, total = run_store.list_runs(session, offset=offset, limit=limit, status=status)
    return Page(items=[run_public(session, run) for run in rows], total=total)


@router.get("", response_model=Page[RunPublic], responses=CONDITIONAL)
async def list_runs(request: Request, offset: Offset = 0, limit: Limit = 50,
                    status: RunStatus | None = None) -> Response:
    """Run history, newest first. With an `ETag` (`If-None-Match` gets 304 while it holds), as
    `GET /api/runs/{id}` has."""
    return await cached(request, ("runs", offset, limit, status), lambda s: _runs_page(s, offset, limit, status))


@router.get("/{run_id}", response_model=RunPublic, responses=CONDITIONAL)
async def get_run(run_id: RunId, request: Request) -> Response:
    """The run now. The answer carries an `ETag`; a request whose `If-None-Match` names it gets 304
    with no body until the run changes (and, for a run under way, at least every half second:
    `elapsed_s` and `eta_s` move on). Answers are shared by every client (app/api/read_cache.py)."""
    return await cached(request, ("run", run_id), lambda s: run_public(s, stored_run(s, run_id)))


@router.patch("/{run_id}", response_model=RunPublic, responses={422: {"description": "a field too long, or unknown"}})
def annotate_run(run_id: RunId, annotation: RunAnnotation, runner: RunnerDep, session: SessionDep,
                 _: OperatorDep) -> RunPublic:
    """Name a run or write notes on it, in any status; only the fields sent change ("" or null clears)."""
    runner.annotate(run_id, annotation.model_dump(exclude_unset=True))
    return _now(session, run_id)


@router.post("/{run_id}/pause", response_model=RunPublic, responses={409: {"model": Message}})
def pause_run(run_id: RunId, runner: RunnerDep, session: SessionDep, _: OperatorDep) -> RunPublic:
    """No new episode starts until resume (the current one finishes)."""
    runner.pause(run_id)
    return _now(session, run_id)


@router.post("/{run_id}/resume", response_model=RunPublic, responses={409: {"model": Message}})
def resume_run(run_id: RunId, runner: RunnerDep, session: SessionDep, _: OperatorDep) -> RunPublic:
    """Continue a paused run, or queue an interrupted one to continue from its last checkpoint."""
    runner.resume(run_id)
    return _now(session, run_id)


@router.post("/{run_id}/stop", response_model=RunPublic, responses={409: {"model": Message}})
def stop_run(run_id: RunId, runner: RunnerDep, session: SessionDep, _: OperatorDep) -> RunPublic:
    """End the run: at the next episode boundary, or within a few seconds in any phase (status
    `stopped` then; `stop_requested` until)."""
    runner.stop(run_id)
    return _now(session, run_id)


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT, response_class=Response,
               responses={409: {"model": Message}})
def delete_run(run_id: RunId, runner: RunnerDep, _: OperatorDep) -> Response:
    """Delete a finished, stopped, failed or interrupted run with its history and checkpoints."""
    runner.delete(run_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{run_id}/graph", response_model=GraphPublic, responses=CONDITIONAL)
async def get_graph(run_id: RunId, request: Request) -> Response:
    """The task graph: one node per goal state, every counted transition with its counts (an ETag, as
    `GET /api/runs/{id}` has)."""
    return await cached(request, ("graph", run_id), lambda s: graph_public(s, run_id))


def graph_public(session: Session, run_id: int) -> GraphPublic:
    run = stored_run(session, run_id)
    n_goals = RunConfig.model_validate(run.config).n_goals
    labels = run.goal_labels or [None] * n_goals
    return GraphPublic(n_goals=n_goals, nodes=[GraphNode(id=g, label=labels[g]) for g in range(n_goals)],
                       edges=[GraphEdgePublic.model_validate(e) for e in records.graph_edges(session, run_id)],
                       current_state=run.current_state, commanded_goal=run.commanded_goal)


@router.get("/{run_id}/density", response_model=DensityPublic, responses=CONDITIONAL)
async def get_density(run_id: RunId, request: Request) -> Response:
    """The practice goal density's entropy after every episode, its maximum, and the latest density
    (an ETag, as `GET /api/runs/{id}` has)."""
    return await cached(request, ("density", run_id), lambda s: density_public(s, run_id))


def density_public(session: Session, run_id: int) -> DensityPublic:
    run = stored_run(session, run_id)
    n_goals = RunConfig.model_validate(run.config).n_goals
    curve = records.episode_series(session, run_id)
    return DensityPublic(n_goals=n_goals, max_entropy=math.log2(n_goals), episodes=[i for i, _, _ in curve],
                         entropy=[h for _, h, _ in curve], density=records.latest_density(session, run_id))


@router.get("/{run_id}/evaluations", response_model=Page[EvaluationPublic], responses=CONDITIONAL)
async def list_evaluations(run_id: RunId, request: Request, offset: Offset = 0, limit: Limit = 100) -> Response:
    """Long-horizon evaluations over all inverted-goal tasks, in practice order (an ETag, as
    `GET /api/runs/{id}` has)."""
    return await cached(request, ("evaluations", run_id, offset, limit),
                        lambda s: _evaluations(s, run_id, offset, limit))


def _evaluations(session: Session, run_id: int, offset: int, limit: int) -> Page[EvaluationPublic]:
    stored_run(session, run_id)
    rows, total = records.list_evaluations(session, run_id, offset=offset, limit=limit)
    return Page(items=[EvaluationPublic.model_validate(e) for e in rows], total=total)
