"""Episode replays as the 3D view asks for them: the stored episode built into a replay for the tab
that opens it (app/viz/viewer.py `ReplaySource`).

The replay link (GET /api/runs/{id}/episodes/{n}/replay) only checks that the episode has a
trajectory and redirects: a GET, which any page can make the browser send (an `<img>` tag, no
CORS needed), must change no viewer's state and cost next to nothing. The kitchen a replay poses
(a MuJoCo model of the run's elements), the run's curves and its graph are read here, when a tab
of the view connects on the replay's path, for that tab alone, in viser's thread pool."""
from __future__ import annotations

from typing import TYPE_CHECKING

from sqlalchemy.orm import Session, sessionmaker

from app.api.public import stored_trajectory
from app.api.schemas import GraphEdgePublic
from core.config import RunConfig
from storage import records
from storage import runs as run_store

if TYPE_CHECKING:  # viser and MuJoCo load only with the 3D view on
    from app.viz.plots import CurveData
    from app.viz.replay import OfferedReplay


def replay_key(run_id: int, index: int) -> str:
    """How the replay is listed in its tab's run picker."""
    return f"run {run_id} · episode {index} (replay)"


class StoredReplays:
    """The replays of the episodes stored in the database `sessions` opens."""

    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self._sessions = sessions

    def __call__(self, run_id: str, index: int) -> OfferedReplay | None:
        """Episode `index` of run `run_id` as a replay with the run's curves, or None when the run,
        the episode or its trajectory is not stored."""
        from app.viz.replay import EpisodeReplay, OfferedReplay

        if not run_id.isdigit():
            return None
        with self._sessions() as session:
            run = run_store.get_run(session, int(run_id))
            episode = records.get_episode(session, run.id, index) if run is not None else None
            trajectory = stored_trajectory(session, episode) if episode is not None else None
            if trajectory is None:
                return None
            config = RunConfig.model_validate(run.config)
            edges = [GraphEdgePublic.model_validate(e).model_dump() for e in records.graph_edges(session, run.id)]
            curves = stored_curves(session, run.id, config.n_goals)
            replay = EpisodeReplay(config.elements, trajectory, episode.commanded_goal, edges, episode.density)
        return OfferedReplay(replay_key(run.id, index), replay, str(run.id), curves)


def stored_curves(session: Session, run_id: int, n_goals: int) -> CurveData:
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
