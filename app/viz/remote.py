"""A practice loop that trains in a worker process, as the viewer sees it in the server's.

`PracticeViewer.watch` reads a loop's env (MuJoCo model and data), task graph, task space and
states. The server has no loop of its own, so `RemoteLoop` holds a kitchen of the run's elements
whose MjData takes the poses the worker sends (app.runs.messages.Pose), and the graph's edges and the
states from the worker's events.
"""
from __future__ import annotations

from typing import Any

from app.runs.messages import Built, LoopState, Pose
from core.config import RunConfig
from sim.env import make_env


class Edges:
    """The task graph as far as the viewer reads it: `edges()`."""

    def __init__(self, edges: list[dict[str, Any]]) -> None:
        self._edges = edges

    def edges(self) -> list[dict[str, Any]]:
        return self._edges


class RemoteLoop:
    def __init__(self, config: RunConfig, built: Built) -> None:
        self.env = make_env(config.elements, goal_encoding=config.goal_encoding, seed=config.seed,
                            action_mode=config.action_mode)
        self.task_space = self.env.task_space
        self.graph = Edges(built.state.edges)
        self.current_state: int = built.state.current_state
        self.commanded_goal: int | None = None

    def update(self, state: LoopState) -> None:
        """After each of the worker's events: the graph and the goal state it reports."""
        self.graph = Edges(state.edges)
        self.current_state = state.current_state

    def pose(self, pose: Pose) -> None:
        """The worker's kitchen, copied into this MjData (the viewer's thread reads it as it would
        read a live loop's: a frame drawn mid-copy is replaced by the next)."""
        data = self.env.data
        data.geom_xpos[:] = pose.geom_xpos
        data.geom_xmat[:] = pose.geom_xmat
        data.qpos[:] = pose.qpos
        self.current_state, self.commanded_goal = pose.current_state, pose.commanded_goal
