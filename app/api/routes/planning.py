"""Test-time planning on a run's task graph (paper, "Task Sequencing via Graph Search"): the sub-goal
path now, and a long-horizon query executed in simulation with the run's current policy."""
from __future__ import annotations

import numpy as np
from fastapi import APIRouter, HTTPException, status
from sqlalchemy.orm import Session

from app.api.deps import JobId, OperatorDep, QueriesDep, RunId, SessionDep, stored_run
from app.api.schemas import GoalQuery, LongHorizonJobPublic, Message, PlanPublic
from core.config import RunConfig
from core.graph import ShortestPaths, Unreachable, edge_weights
from storage import records
from storage.models import Run

router = APIRouter(prefix="/runs", tags=["planning"],
                   responses={404: {"model": Message}, 409: {"model": Message}, 422: {"model": Message}})


def _checked(run: Run, query: GoalQuery) -> None:
    """Goal ids must name goal states of this run's elements."""
    n_goals = RunConfig.model_validate(run.config).n_goals
    for name in ("start", "goal"):
        if getattr(query, name) >= n_goals:
            raise HTTPException(422, f"{name}: goal state {getattr(query, name)} is out of range; "
                                     f"run {run.id} has goal states 0..{n_goals - 1}")


def _planner(session: Session, run: Run) -> ShortestPaths:
    """The run's planner now, from its stored edges: those marked in_graph, weighted as the run's
    graph_weights say (learned: −log of each edge's stored p̂), so this plans exactly as the live
    loop's TaskGraph does."""
    if run.goal_labels is None:
        raise HTTPException(409, f"run {run.id} has no task graph yet: it is still preparing its demonstrations")
    config = RunConfig.model_validate(run.config)
    adjacency = np.zeros((config.n_goals, config.n_goals), dtype=bool)
    p_hat = np.ones(adjacency.shape)
    for edge in records.graph_edges(session, run.id):
        adjacency[edge.source, edge.target] = edge.in_graph
        if edge.p_hat is not None:
            p_hat[edge.source, edge.target] = edge.p_hat
    return ShortestPaths(edge_weights(adjacency, p_hat if config.graph_weights == "learned" else None))


def _planned(session: Session, run: Run, query: GoalQuery) -> list[int]:
    """The sub-goals the task graph plans for `query`; 409 when the graph does not lead there."""
    try:
        return _planner(session, run).plan(query.start, query.goal)
    except Unreachable as e:
        raise HTTPException(409, f"{e} of run {run.id}") from None


@router.post("/{run_id}/plan", response_model=PlanPublic)
def plan(run_id: RunId, query: GoalQuery, session: SessionDep) -> PlanPublic:
    """The shortest sub-goal sequence from `start` to `goal` (start excluded, goal included), in the
    run's edge weights."""
    run = stored_run(session, run_id)
    _checked(run, query)
    subgoals = _planned(session, run, query)
    return PlanPublic(start=query.start, goal=query.goal, subgoals=subgoals, path_length=len(subgoals))


@router.post("/{run_id}/long-horizon", status_code=status.HTTP_202_ACCEPTED, response_model=LongHorizonJobPublic)
def start_long_horizon(run_id: RunId, query: GoalQuery, session: SessionDep, queries: QueriesDep,
                       _: OperatorDep) -> LongHorizonJobPublic:
    """Run the task in simulation with the run's current policy, as a job: poll its URL for the outcome.
    A run that plans on its task graph (graph_search) is refused, as `/plan` is, a goal the graph
    does not reach: 409 with the same message, and no job."""
    run = stored_run(session, run_id)
    _checked(run, query)
    if RunConfig.model_validate(run.config).selector == "graph_search":
        _planned(session, run, query)
    return queries.submit(run_id, query.start, query.goal)


@router.get("/{run_id}/long-horizon/{job_id}", response_model=LongHorizonJobPublic)
def get_long_horizon(run_id: RunId, job_id: JobId,
                     queries: QueriesDep) -> LongHorizonJobPublic:
    job = queries.get(run_id, job_id)
    if job is None:
        raise HTTPException(404, f"run {run_id} has no long-horizon query {job_id}")
    return job
