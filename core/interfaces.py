"""The small seams between core and the rest (docs/architecture.md).

core never imports MuJoCo, SQL or the web: it sees the simulator through `PracticeEnv` and
`TaskSpace`, picks goals through a `GoalSelector`, plans through a `Planner`, and asks for human
resets through a `ResetGate` and for a scene set up by hand through a `SetupGate`. Each side can
change alone as long as these stay.

What a simulator can do by magic is a capability the env declares (`PracticeEnv.capabilities`), never
an assumption of the loop: `"reset_to"` puts the scene in any goal state; an env without it (a robot)
has its evaluation start states set up by a human. An env behind a network may fail mid-episode: it
raises `EnvFault`, and one that can reconnect declares `"reconnect"`.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, Protocol, runtime_checkable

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


RESET_TO = "reset_to"  # the env puts the elements in any goal state itself (a simulator)
RECONNECT = "reconnect"  # the env can wait for its robot to come back after an EnvFault
Reconnected = Literal["back", "restarted", "stopped"]


class EnvFault(RuntimeError):
    """The env cannot go on: its robot is unreachable, or restarted (`restarted`: the scene is unknown
    and only a human can say it is back). The episode under way is lost; the loop waits
    (`PracticeEnv.reconnect`) and goes on."""

    def __init__(self, reason: str, restarted: bool = False) -> None:
        super().__init__(reason)
        self.reason, self.restarted = reason, restarted
        self.steps = 0  # steps of the episode under way before the fault (set by core.evaluation.rollout)


class PracticeEnv(Protocol):
    """A reset-free goal-conditioned environment. Observations are dicts
    {"observation": state vector, "desired_goal": task_space.encode_goal(commanded goal)}."""

    task_space: TaskSpace
    observation_space: Any
    action_space: Any
    capabilities: frozenset[str]  # RESET_TO, RECONNECT: what it can do beyond the methods below

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the world as it is now (no step)."""

    def set_goal(self, goal: int) -> None:
        """Command a goal: changes desired_goal and the reward from the next step on."""

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Never resets the world. info carries "state" (discretized) and "reached" (bool)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """The human reset: every element closed, arm at home (small noise)."""

    def reset_to(self, goal: int) -> tuple[dict[str, np.ndarray], dict]:
        """Put the elements in goal state `goal` (for evaluation); only with the RESET_TO capability."""

    def home_arm(self) -> tuple[dict[str, np.ndarray], int]:
        """The robot drives its arm to its home posture by itself (no human; the scene is not reset):
        returns the last observation and the steps it took."""


class ReconnectingEnv(PracticeEnv, Protocol):
    """A PracticeEnv with the RECONNECT capability (a robot behind a network)."""

    def reconnect(self, should_stop: Callable[[], bool]) -> Reconnected:
        """After an EnvFault: block, retrying with backoff, until the robot answers again ("back": the
        same session, the scene as the robot held it; "restarted": a new session, the scene unknown)
        or should_stop() ("stopped")."""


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


class SetupGate(Protocol):
    """How a human sets the scene to an evaluation task's start state on an env without RESET_TO.
    `wait` blocks until the human says it is set (True; the loop then checks the env's own reading
    and asks again if it disagrees) or the run is being stopped (False)."""

    def wait(self, request: Any) -> bool: ...

