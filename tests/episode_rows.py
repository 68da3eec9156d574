"""Practice episodes of the real kitchen written as the server writes them (app.runs.recorder.store_event),
for the tests of replay, export and the console's pages: no learning run needed."""
from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.runs.messages import LoopState
from app.runs.recorder import store_event
from app.runs.trajectories import episode_trajectory
from core.evaluation import rollout
from core.events import EpisodeEnded
from sim.env import make_env
from storage import records
from storage import runs as run_store


def random_episode(elements: list[str], index: int = 1, goal: int = 3, steps: int = 200, seed: int = 0) -> EpisodeEnded:
    """`steps` steps of a uniformly random policy commanded `goal`, as the practice loop emits them."""
    env = make_env(elements, seed=seed)
    rng = np.random.default_rng(seed)
    obs = {"observation": env.state.astype(np.float32), "desired_goal": env.task_space.encode_goal(0)}
    ep = rollout(env, obs, goal, lambda x: rng.uniform(-1, 1, 9).astype(np.float32), steps, stop_on_reach=False)
    density = [0] * env.task_space.n_goals
    density[ep.end_state] = index
    return EpisodeEnded(episode=index, commanded_goal=goal, start_state=0, end_state=ep.end_state, reached=ep.reached,
                        ret=ep.ret, steps=ep.steps, entropy=0.1 * index, density=density, human_resets=0,
                        env_steps=index * ep.steps, updates=0, wall_s=0.1 * index, states=ep.states())


def tiny_episode(index: int) -> EpisodeEnded:
    """A 5-step episode of one element that reached goal 1, without states: rows by the dozen, no rollout."""
    return EpisodeEnded(episode=index, commanded_goal=1, start_state=0, end_state=1, reached=True, ret=1.0, steps=5,
                        entropy=0.5, density=[index, 1], human_resets=0, env_steps=5 * index, updates=0,
                        wall_s=0.1 * index)


def renumbered(episode: EpisodeEnded, index: int, **changes: Any) -> EpisodeEnded:
    """The same episode under another index, without its states (as an older server stored it)."""
    data = episode.to_dict()
    data.pop("type")
    return EpisodeEnded(**{**data, "episode": index, **changes})


def finished_run(session: Session, config: dict[str, Any], episodes: list[EpisodeEnded],
                 evaluations: list[tuple[int, float, float]] = ()) -> int:
    """A finished run with these episodes (with their replays where they carry states) and
    (episode, success rate, path length) evaluations; returns its id."""
    run_id = run_store.create_run(session, config).id
    run_store.transition(session, run_id, "running")
    k = len(config["elements"])
    for episode in episodes:
        store_event(session, run_id, episode, LoopState(episode.end_state, []), episode_trajectory(episode, k))
    for episode, success, path_length in evaluations:
        records.record_evaluation(session, run_id, episode, success, path_length, [])
    run_store.transition(session, run_id, "finished")
    return run_id
