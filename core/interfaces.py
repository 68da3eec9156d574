"""The small seams between core and the rest (docs/architecture.md).

core never imports MuJoCo, SQL or the web: it sees the simulator through `PracticeEnv` and
`TaskSpace`, picks goals through a `GoalSelector`, plans through a `Planner`, and asks for human
resets through a `ResetGate`. Each side can change alone as long as these stay.
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class TaskSpace(Protocol):
    """The discrete goal states of interest over k articulated elements (paper, appendix
    "Details on Task Thresholding"): goal id = the open(1)/closed(0) bits of the elements read as an
    integer, bit i = elements[i] (element 0 is the least significant bit)."""

    elements: tuple[str, ...]
    n_goals: int  # 2 ** len(elements)
    # State indices of the hand's position (3), then of each element's handle (3 each): what the
    # learners' hand-to-handle features read (core.agents.networks.HandleProximity).
    hand_handles: tuple[int, ...]

    def discretize(self, state: np.ndarray) -> int:
        """Threshold every element of a state observation into the goal id it is closest to."""

    def reached(self, state: np.ndarray, goal: int) -> bool:
        """True when every element is within epsilon of the goal's configuration."""

    def encode_goal(self, goal: int) -> np.ndarray:
        """The goal as the policy sees it: one-hot id or the goal's observation vector (a setting)."""

    def goal_observation(self, goal: int) -> np.ndarray:
        """A state observation of the goal configuration (elements at their goal positions)."""

    def reward(self, state: np.ndarray, goal: int, start_state: int) -> float:
        """The appendix reward for commanding `goal` from the goal state `start_state`."""

    def label(self, goal: int) -> str:
        """Human-readable goal state, e.g. 'slider open · cabinet closed'."""

    def scene_problem(self, state: np.ndarray) -> str | None:
        """Why a human must look at the scene, in words: a state it cannot label (not finite, an
        element outside its range) or a hand outside its workspace; None when the scene is fine."""


class PracticeEnv(Protocol):
    """A reset-free goal-conditioned environment. Observations are dicts
    {"observation": state vector, "desired_goal": task_space.encode_goal(commanded goal)}."""

    task_space: TaskSpace
    observation_space: Any
    action_space: Any

    def set_goal(self, goal: int) -> None:
        """Command a goal: changes desired_goal and the reward from the next step on."""

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Never resets the world. info carries "state" (discretized) and "reached" (bool)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """The human reset: every element closed, arm at home (small noise)."""

    def reset_to(self, goal: int) -> tuple[dict[str, np.ndarray], dict]:
        """Put the elements in goal state `goal` (for evaluation)."""

    def home_arm(self) -> tuple[dict[str, np.ndarray], int]:
        """The robot drives its arm to its home posture by itself (no human; the scene is not reset):
        returns the last observation and the steps it took."""


class GoalSelector(Protocol):
    """High-level practice policy: which goal to command next (Algorithm 1 is one of these)."""

    def next_goal(self, current_state: int, density: np.ndarray) -> int: ...


class Planner(Protocol):
    """Test-time high level: the sub-goal sequence from `start` to `goal` (start excluded,
    goal included; [] when start == goal). Raises core.graph.Unreachable when there is none."""

    def plan(self, start: int, goal: int) -> list[int]: ...


class ResetGate(Protocol):
    """How a human reset happens. `wait` blocks until the reset is done and returns True, or returns
    False when the run is being stopped instead. The CLI's gate returns True at once."""

    def wait(self, request: Any) -> bool: ...
