"""What a practice run leaves behind, written as its events arrive and read back for the API:
episodes (with the goal density after each, their replay trajectories and the operator's flags),
task-graph edges, evaluations and checkpoints.

Writes are idempotent on their natural keys (run, episode index / edge / evaluation episode), so a
run resumed from a checkpoint that replays an episode already recorded stores it once."""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.models import Checkpoint, Episode, EpisodeTrajectory, Evaluation, EvaluationTask, GraphEdge

_EPISODE_FIELDS = ("commanded_goal", "start_state", "end_state", "reached", "ret", "steps", "entropy", "density",
                   "human_resets", "env_steps", "updates", "wall_s")
_TASK_FIELDS = ("start", "goal", "success", "path", "subgoals", "path_length")


def record_episode(session: Session, run_id: int, episode: Mapping[str, Any],
                   trajectory: tuple[int, bytes] | None = None) -> bool:
    """Store one EpisodeEnded (its `episode` field is the index) with its replay trajectory
    (stride, frames; app/runs/trajectories.py) when there is one; False if it was already stored."""
    index = int(episode["episode"])
    if session.scalar(select(Episode.id).where(Episode.run_id == run_id, Episode.index == index)) is not None:
        return False
    row = Episode(run_id=run_id, index=index, **{k: episode[k] for k in _EPISODE_FIELDS})
    session.add(row)
    if trajectory is not None:
        session.flush()
        session.add(EpisodeTrajectory(episode_id=row.id, stride=trajectory[0], frames=trajectory[1]))
    return True


def get_trajectory(session: Session, episode: Episode) -> EpisodeTrajectory | None:
    return session.get(EpisodeTrajectory, episode.id)


def mark_episode(session: Session, episode: Episode, **fields: Any) -> None:
    """An operator's `flagged` and / or `note` on a stored episode (the fields given change)."""
    for key, value in fields.items():
        if key not in ("flagged", "note"):
            raise ValueError(f"an operator marks an episode's flagged and note, not {key!r}")
        setattr(episode, key, value)


def get_episode(session: Session, run_id: int, index: int) -> Episode | None:
    return session.scalars(select(Episode).where(Episode.run_id == run_id, Episode.index == index)).first()


def episode_fields(episode: Episode) -> dict[str, Any]:
    """A stored episode as the EpisodeEnded event that recorded it (`episode` is its index)."""
    return {"episode": episode.index, **{k: getattr(episode, k) for k in _EPISODE_FIELDS}}


def set_graph_edges(session: Session, run_id: int, edges: Iterable[Mapping[str, Any]]) -> None:
    """Bring the stored task graph up to the loop's counts (core.graph.TaskGraph.edges())."""
    stored = {(e.source, e.target): e for e in session.scalars(select(GraphEdge).where(GraphEdge.run_id == run_id))}
    for edge in edges:
        row = stored.get((edge["source"], edge["target"]))
        if row is None:
            row = GraphEdge(run_id=run_id, source=edge["source"], target=edge["target"])
            session.add(row)
        row.demo_count, row.practice_count = edge["demo_count"], edge["practice_count"]
        row.in_graph, row.p_hat = edge["in_graph"], edge.get("p_hat")


def graph_edges(session: Session, run_id: int) -> list[GraphEdge]:
    return list(session.scalars(select(GraphEdge).where(GraphEdge.run_id == run_id)
                                .order_by(GraphEdge.source, GraphEdge.target)))


def record_evaluation(session: Session, run_id: int, episode: int, success_rate: float, path_length: float,
                      tasks: Iterable[Mapping[str, Any]]) -> Evaluation | None:
    """Store one Evaluated event with its per-task results; None if that episode's was stored."""
    if session.scalar(select(Evaluation.id).where(Evaluation.run_id == run_id, Evaluation.episode == episode)):
        return None
    evaluation = Evaluation(run_id=run_id, episode=episode, success_rate=success_rate, path_length=path_length,
                            tasks=[EvaluationTask(**{k: t[k] for k in _TASK_FIELDS}) for t in tasks])
    session.add(evaluation)
    session.flush()
    return evaluation


def get_evaluation(session: Session, run_id: int, episode: int) -> Evaluation | None:
    return session.scalars(select(Evaluation).where(Evaluation.run_id == run_id, Evaluation.episode == episode)).first()


def evaluation_fields(evaluation: Evaluation) -> dict[str, Any]:
    """A stored evaluation as the Evaluated event that recorded it."""
    return {"episode": evaluation.episode, "success_rate": evaluation.success_rate,
            "path_length": evaluation.path_length,
            "tasks": [{k: getattr(t, k) for k in _TASK_FIELDS} for t in evaluation.tasks]}


def record_checkpoint(session: Session, run_id: int, episode: int, path: str) -> None:
    """Remember where the checkpoint of `episode` went (the final one may rewrite that episode's), and
    forget those whose directory the loop has deleted since (core/checkpoint.py keeps the last two),
    so the table holds what is on disk, not every checkpoint ever written."""
    rows = list(session.scalars(select(Checkpoint).where(Checkpoint.run_id == run_id)))
    current = next((row for row in rows if row.episode == episode), None)
    if current is None:
        session.add(Checkpoint(run_id=run_id, episode=episode, path=path))
    else:
        current.path = path
    for row in rows:
        if row is not current and not Path(row.path).exists():
            session.delete(row)


def _page(session: Session, query: Any, order: Any, offset: int, limit: int) -> tuple[list[Any], int]:
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    return list(session.scalars(query.order_by(order).offset(offset).limit(limit))), total


def list_episodes(session: Session, run_id: int, *, offset: int, limit: int,
                  flagged: bool | None = None) -> tuple[list[Episode], int]:
    """In practice order (episode 1 first); `flagged` keeps only the (un)flagged ones."""
    query = select(Episode).where(Episode.run_id == run_id)
    if flagged is not None:
        query = query.where(Episode.flagged == flagged)
    return _page(session, query, Episode.index, offset, limit)


def list_evaluations(session: Session, run_id: int, *, offset: int, limit: int) -> tuple[list[Evaluation], int]:
    """In practice order, each with its tasks."""
    return _page(session, select(Evaluation).where(Evaluation.run_id == run_id), Evaluation.episode, offset, limit)


def episode_series(session: Session, run_id: int) -> list[tuple[int, float, int]]:
    """(episode index, entropy in bits after it, human resets by then) for every stored episode."""
    return [tuple(row) for row in session.execute(select(Episode.index, Episode.entropy, Episode.human_resets)
                                                  .where(Episode.run_id == run_id).order_by(Episode.index))]


def latest_density(session: Session, run_id: int) -> list[int] | None:
    return session.scalar(select(Episode.density).where(Episode.run_id == run_id)
                          .order_by(Episode.index.desc()).limit(1))
