"""When the practice loop asks a human for a reset (RunConfig.reset_policy), and why.

`FixedSchedule` is the paper's: a reset every `reset_every` episodes, whatever happened. `OnDemand`
lets the robot practise on until it cannot go on by itself, and names the reason (docs/design.md,
"Resets on demand"):

- (a) no goal state is reachable from the current one: the selector raises
  core.selection.NoReachableGoal and the loop asks (both policies, with that reason);
- (b) stuck: every first step the task graph offers from the current goal state has failed
  `stuck_after` times in a row (a command of goal j from goal state i that reaches j ends its streak);
- (c) the scene: the task space cannot label the state or the hand left its workspace
  (core.interfaces.TaskSpace.scene_problem);
- (d) a cap: `max_episodes_without_reset` episodes since the last reset.

A human reset clears the streaks: the scene is back at home and every first step gets its
`stuck_after` tries again, so a robot stuck at home is asked about once per `stuck_after` × (first
steps) episodes, never in a loop. The streaks are part of the loop's checkpoint.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class ResetCall:
    """A reset is due; `reason` is what the operator reads."""

    reason: str


class ResetPolicy(Protocol):
    """Told every practice episode's outcome and every reset; asked before each episode."""

    def observe(self, start: int, goal: int, reached: bool) -> None: ...

    def reset_done(self) -> None: ...

    def due(self, episodes_since_reset: int, state: int, first_steps: Sequence[int],
            scene_problem: str | None) -> ResetCall | None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class FixedSchedule:
    """The paper's schedule: a reset every `reset_every` episodes."""

    def __init__(self, reset_every: int) -> None:
        if reset_every < 1:
            raise ValueError(f"reset_every must be >= 1, got {reset_every}")
        self.reset_every = reset_every

    def observe(self, start: int, goal: int, reached: bool) -> None:
        pass

    def reset_done(self) -> None:
        pass

    def due(self, episodes_since_reset: int, state: int, first_steps: Sequence[int],
            scene_problem: str | None) -> ResetCall | None:
        due = episodes_since_reset >= self.reset_every
        return ResetCall(f"scheduled: every {self.reset_every} episodes") if due else None

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class OnDemand:
    """Ask only when practice is stuck (the module docstring's (b)–(d); (a) is the loop's).
    `label` names goal states in the reasons (core.interfaces.TaskSpace.label)."""

    def __init__(self, n_goals: int, label: Callable[[int], str], *, stuck_after: int = 5,
                 max_episodes_without_reset: int = 200) -> None:
        if stuck_after < 1 or max_episodes_without_reset < 1:
            raise ValueError("stuck_after and max_episodes_without_reset must be >= 1, got "
                             f"{stuck_after} and {max_episodes_without_reset}")
        self.label, self.stuck_after, self.cap = label, stuck_after, max_episodes_without_reset
        self.streaks = np.zeros((n_goals, n_goals), dtype=np.int64)  # [from, commanded]: failures in a row

    def observe(self, start: int, goal: int, reached: bool) -> None:
        self.streaks[start, goal] = 0 if reached else self.streaks[start, goal] + 1

    def reset_done(self) -> None:
        self.streaks[:] = 0

    def due(self, episodes_since_reset: int, state: int, first_steps: Sequence[int],
            scene_problem: str | None) -> ResetCall | None:
        if episodes_since_reset >= self.cap:
            return ResetCall(f"{episodes_since_reset} episodes since the last reset: the cap "
                             f"(max_episodes_without_reset {self.cap})")
        if scene_problem:
            return ResetCall(scene_problem)
        steps = list(first_steps)
        if steps and all(self.streaks[state, j] >= self.stuck_after for j in steps):
            names = "; ".join(self.label(j) for j in steps)
            return ResetCall(f"stuck in {self.label(state)}: every first step from here ({names}) failed "
                             f"{self.stuck_after} times in a row")
        return None

    def state_dict(self) -> dict[str, Any]:
        return {"streaks": self.streaks.tolist()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        streaks = np.asarray(state.get("streaks", self.streaks), dtype=np.int64)
        if streaks.shape != self.streaks.shape or (streaks < 0).any():
            raise ValueError(f"streaks must be a {self.streaks.shape} matrix of non-negative counts")
        self.streaks[:] = streaks


def make_reset_policy(name: str, n_goals: int, label: Callable[[int], str], *, reset_every: int,
                      stuck_after: int, max_episodes_without_reset: int) -> ResetPolicy:
    """The policy called `name` (core.config.ResetPolicyName)."""
    if name == "every":
        return FixedSchedule(reset_every)
    if name == "on_demand":
        return OnDemand(n_goals, label, stuck_after=stuck_after, max_episodes_without_reset=max_episodes_without_reset)
    raise ValueError(f"unknown reset policy {name!r}; choose 'every' or 'on_demand'")
