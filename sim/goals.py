"""The goal-conditioned half of a practice env (core.interfaces.PracticeEnv) over a state vector: the
commanded goal, the goal state it was commanded from, and the observation, reward and info made of
them by the task space. The kitchen in process (sim/env.py) and a robot behind a network
(app/robot/remote_env.py) share it: they differ only in where the state vector comes from."""
from __future__ import annotations

from typing import Any

import numpy as np

from sim.task_space import KitchenTaskSpace


class GoalCommands:
    """Mixed into an env that keeps its latest state vector in `_state` (float64)."""

    task_space: KitchenTaskSpace
    goal: int = 0
    start_state: int = 0  # the goal state the world was in when `goal` was commanded
    _state: np.ndarray

    def set_goal(self, goal: int) -> None:
        """Command a goal: desired_goal and the reward follow it from the next step on."""
        if not 0 <= goal < self.task_space.n_goals:
            raise ValueError(f"goal must be in [0, {self.task_space.n_goals}), not {goal}")
        self.goal = int(goal)
        self.start_state = self.task_space.discretize(self._state)

    def _stepped(self) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """What `step` returns once `_state` is the state after the action: never terminal (the
        practice loop owns episode length)."""
        reward = self.task_space.reward(self._state, self.goal, self.start_state)
        return self._obs(), reward, False, False, self._info()

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._state.astype(np.float32),
                "desired_goal": self.task_space.encode_goal(self.goal).copy()}

    def _info(self) -> dict[str, Any]:
        return {"state": self.task_space.discretize(self._state),
                "reached": self.task_space.reached(self._state, self.goal),
                "start_state": self.start_state}
