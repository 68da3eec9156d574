"""The BC task-selection baseline's high level (appendix, "Pretrained low-level, BC task selection"):
q(s_g | s, s_g^desired) trained by supervised learning on the demonstrations' goal sequences, with
the desired goal relabelled from the goal states visited within a window ahead (relay policy
learning, Gupta et al. 2019).

Why a table and not a network: the inputs are two discrete goal ids and the output a categorical
over goal ids, so the cross-entropy minimizer over (s, s_desired) pairs seen in the data is exactly
the normalized count table — what an MLP on one-hot inputs converges to, without the training time,
the seed noise or the hyperparameters. The only thing a network adds is guesses for pairs never seen
in the data; the table answers those with explicit fallbacks (see `BCTaskSelector.q`).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from core.density import check_density

DEFAULT_WINDOW = 6  # future changepoints a goal is relabelled from = the evaluation's 6 high-level steps
MAX_HIGH_LEVEL_STEPS = 6  # appendix table, "Max High Level Steps"


def relabel(goal_sequence: Sequence[int], n_goals: int, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """Counts[s, desired, next] over every changepoint t and every later changepoint t + k,
    1 <= k <= window: at s = seq[t] the data went to next = seq[t + 1] on its way to desired =
    seq[t + k]. Tuples whose next or desired goal equals s say nothing about where to go; skipped."""
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    seq = [int(g) for g in goal_sequence]
    if any(not 0 <= g < n_goals for g in seq):
        raise ValueError(f"goal sequence holds ids outside 0..{n_goals - 1}")
    counts = np.zeros((n_goals, n_goals, n_goals), dtype=np.int64)
    for t in range(len(seq) - 1):
        s, nxt = seq[t], seq[t + 1]
        if nxt == s:
            continue
        for desired in seq[t + 1:t + 1 + window]:
            if desired != s:
                counts[s, desired, nxt] += 1
    return counts


def unroll(start: int, goal: int, choose: Callable[[int], int], max_steps: int) -> list[int]:
    """Roll a high level forward assuming every sub-goal is reached (a perfect low level): the
    sub-goals it commands from `start` until `goal` or `max_steps`. Re-planning callers use [0]."""
    plan, s = [], start
    while s != goal and len(plan) < max_steps:
        s = choose(s)
        plan.append(s)
    return plan


class BCTaskSelector:
    """GoalSelector (practice) and Planner (test time) from a tabular q(next | s, desired).

    Practice: a desired goal uniformly among those other than the current state, then a next goal
    sampled from q (appendix). Test time: desired = the task's goal; the next goal is sampled from q
    (appendix), or its argmax (lowest id among ties) with `greedy=True`; at most `max_steps`.
    """

    def __init__(self, goal_sequence: Sequence[int], n_goals: int, seed: int = 0, *,
                 window: int = DEFAULT_WINDOW, max_steps: int = MAX_HIGH_LEVEL_STEPS, greedy: bool = False) -> None:
        if n_goals < 2:
            raise ValueError(f"BC task selection needs at least 2 goal states, got {n_goals}")
        self.n_goals, self.window, self.max_steps, self.greedy = n_goals, window, max_steps, greedy
        self.counts = relabel(goal_sequence, n_goals, window)
        self.rng = np.random.default_rng(seed)

    def q(self, state: int, desired: int) -> np.ndarray:
        """q(· | state, desired) as probabilities. Fallbacks for a pair the data never relabelled:
        the next-goal distribution from `state` whatever the desired goal; for a state the data never
        left, uniform over the other goal states."""
        for counts in (self.counts[state, desired], self.counts[state].sum(axis=0)):
            if counts.sum() > 0:
                return counts / counts.sum()
        p = np.full(self.n_goals, 1.0 / (self.n_goals - 1))
        p[state] = 0.0
        return p

    def _next(self, state: int, desired: int, greedy: bool) -> int:
        p = self.q(state, desired)
        return int(np.argmax(p)) if greedy else int(self.rng.choice(self.n_goals, p=p))

    def next_goal(self, current_state: int, density: np.ndarray) -> int:
        check_density(density, self.n_goals)
        self._check(current_state)
        desired = int(self.rng.choice([g for g in range(self.n_goals) if g != current_state]))
        return self._next(current_state, desired, greedy=False)

    def plan(self, start: int, goal: int) -> list[int]:
        self._check(start)
        self._check(goal)
        return unroll(start, goal, lambda s: self._next(s, goal, self.greedy), self.max_steps)

    def _check(self, g: int) -> None:
        if not 0 <= g < self.n_goals:
            raise ValueError(f"goal state {g} is out of range: goal ids are 0..{self.n_goals - 1}")
