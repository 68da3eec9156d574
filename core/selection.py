"""High-level practice policies: which goal to command next (core.interfaces.GoalSelector).

`GraphSearchSelector` is the paper's PracticeGoalSelect (Algorithm 1); the others are the paper's
baselines (appendix, "Baseline Details"): random, reset controller and BC task selection (in
core.highlevel_bc). The practice loop calls `next_goal(current_state, density)` and never knows which
one it runs; `make_selector` / `make_planner` build them by name.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar, get_args

import numpy as np

from core.config import PracticeDensity, SelectorName
from core.density import check_density, entropy_bits
from core.graph import TaskGraph
from core.highlevel_bc import MAX_HIGH_LEVEL_STEPS, BCTaskSelector, unroll
from core.interfaces import GoalSelector, Planner

SELECTOR_NAMES: tuple[str, ...] = get_args(SelectorName)
T = TypeVar("T")
TIE_TOLERANCE = 1e-12  # entropies equal up to float rounding (the same counts summed in another order)


class NoReachableGoal(Exception):
    """The task graph leads nowhere from `state` (no demonstrated transition out of it): practice
    cannot continue without a human, so the practice loop asks for a reset."""

    def __init__(self, state: int) -> None:
        self.state = state
        super().__init__(f"no goal state is reachable from goal state {state} in the task graph")


class GraphSearchSelector:
    """PracticeGoalSelect (Algorithm 1), with the paper's gaps closed as follows.

    - ρ (`density`) counts the goal states visited during practice: the practice loop adds one count
      for the goal state reached at the end of every episode.
    - Candidates: every goal state other than the current one that the task graph reaches (the
      paper's loop starts at s_g^1, skipping s_g^0; we do not). Unreachable candidates are skipped;
      when none is reachable, `NoReachableGoal` is raised and the loop asks for a human reset.
    - τ = the graph's shortest path to the candidate (unit weights; the graph's deterministic
      tie rule picks one path among equals); ρ' = ρ + one count for every goal state on τ after the
      current one (the sub-goals and the candidate itself).
    - The candidate whose ρ' has the highest entropy wins; ties (within float rounding) are broken by
      a uniform choice among the tied candidates with the selector's seeded generator, which is used
      for nothing else. The first step of the winner's path is commanded (receding horizon).
    - A gap the paper leaves: when the low level fails, the episode ends where it began, ρ grows only
      at the current state, and the same first step wins again — real3's DBAP runs commanded one failing
      goal for 46–75 episodes in a row (docs/design.md, "Patience"). `patience=k > 0` notices this
      (the next call comes from the state the last command left from) and, once a first step has
      failed k times in a row from here, drops the candidates whose path starts with it; when every
      candidate is dropped the count starts over. `patience=0` is Algorithm 1 exactly.
    - `density="edges"` makes uniform the practice over the graph's edges instead of its goal states. An
      edge counts one for each command along it after which the scene was at its goal (reached, or a
      failed toggle the arm's way home finished: the graph's `made_counts`, which checkpoints keep), and a
      candidate's path adds one to each of its edges. A state ρ counts once however it was reached, so the
      goal density can be near uniform while one way into a state is never made to work; here an edge
      whose command fails keeps a low count and is commanded again. Counting what the scene made keeps
      one pair from taking the practice: when a failed toggle is finished on the way home, the next try
      starts from the other end, patience never sees two failures from one state, and counted as failures
      such a pair took 125 of 200 episodes (docs/design.md, "Practice over edges"). The loop's goal-state
      ρ is still checked and still what the entropy curves show.
    """

    def __init__(self, graph: TaskGraph, seed: int = 0, *, patience: int = 0,
                 density: PracticeDensity = "goals") -> None:
        if patience < 0:
            raise ValueError(f"patience must be >= 0, got {patience}")
        if density not in get_args(PracticeDensity):
            raise ValueError(f"density must be one of {list(get_args(PracticeDensity))}, got {density!r}")
        self.graph, self.patience, self.density = graph, patience, density
        self.rng = np.random.default_rng(seed)
        self.last_target: int | None = None  # the candidate goal the last command heads for (for the UI)
        self._last: tuple[int, int] | None = None  # (state commanded from, first step commanded)
        self._failures: dict[int, int] = {}  # first step -> failed commands in a row from the current state

    def scores(self, current_state: int, density: np.ndarray) -> dict[int, float]:
        """H(ρ') in bits for every reachable candidate goal."""
        rho = check_density(density, self.graph.n_goals)
        candidates = self.graph.reachable_from(current_state)
        if self.density == "edges":
            return self._edge_scores(current_state, candidates)
        visits = np.zeros((len(candidates), self.graph.n_goals))
        for row, goal in zip(visits, candidates):
            row[self.graph.path(current_state, goal)[1:]] = 1.0  # shortest paths never repeat a state
        return dict(zip(candidates, np.atleast_1d(entropy_bits(rho + visits)).tolist()))

    def _edge_scores(self, current_state: int, candidates: list[int]) -> dict[int, float]:
        """H over the graph's edges of their made commands, plus one for each edge of the candidate's path."""
        edge_index = -np.ones((self.graph.n_goals, self.graph.n_goals), dtype=np.int64)
        sources, targets = np.nonzero(self.graph.adjacency)
        edge_index[sources, targets] = np.arange(len(sources))
        counts = self.graph.made_counts()[sources, targets].astype(np.float64)
        visits = np.zeros((len(candidates), len(sources)))
        for row, goal in zip(visits, candidates):
            path = self.graph.path(current_state, goal)
            row[edge_index[path[:-1], path[1:]]] = 1.0
        return dict(zip(candidates, np.atleast_1d(entropy_bits(counts + visits)).tolist()))

    def next_goal(self, current_state: int, density: np.ndarray) -> int:
        scores = self._patient(current_state, self.scores(current_state, density))
        if not scores:
            raise NoReachableGoal(current_state)
        best = max(scores.values())
        tied = [g for g, h in scores.items() if h >= best - TIE_TOLERANCE]
        self.last_target = tied[0] if len(tied) == 1 else int(self.rng.choice(tied))
        first = self.graph.path(current_state, self.last_target)[1]
        self._last = (current_state, first)
        return first

    def _patient(self, current_state: int, scores: dict[int, float]) -> dict[int, float]:
        """Count the last command as failed when it left from `current_state`, and drop the candidates
        whose first step has failed `patience` times in a row from here (all of them: start over)."""
        if not self.patience:
            return scores
        if self._last is not None and self._last[0] == current_state:
            self._failures[self._last[1]] = self._failures.get(self._last[1], 0) + 1
        else:
            self._failures.clear()
        blocked = {step for step, n in self._failures.items() if n >= self.patience}
        kept = {g: h for g, h in scores.items() if self.graph.path(current_state, g)[1] not in blocked}
        if not kept:
            self._failures.clear()
        return kept or scores


class RandomSelector:
    """The random high level (appendix, "Pretrained low-level, random high level controller"): a
    goal state uniformly among those other than the current one, at practice and at test time (as a
    Planner it commands random goals until the goal is hit or `max_steps` are spent). It ignores the
    task graph, as the baseline does."""

    def __init__(self, n_goals: int, seed: int = 0, *, max_steps: int = MAX_HIGH_LEVEL_STEPS) -> None:
        if n_goals < 2:
            raise ValueError(f"random selection needs at least 2 goal states, got {n_goals}")
        self.n_goals, self.max_steps = n_goals, max_steps
        self.rng = np.random.default_rng(seed)

    def _other(self, state: int) -> int:
        if not 0 <= state < self.n_goals:
            raise ValueError(f"goal state {state} is out of range: goal ids are 0..{self.n_goals - 1}")
        g = int(self.rng.integers(self.n_goals - 1))
        return g + (g >= state)  # uniform over the n - 1 goals that are not `state`

    def next_goal(self, current_state: int, density: np.ndarray) -> int:
        check_density(density, self.n_goals)
        return self._other(current_state)

    def plan(self, start: int, goal: int) -> list[int]:
        return unroll(start, goal, self._other, self.max_steps)


class ResetControllerSelector:
    """The reset-controller baseline (appendix): alternate a random goal and a return to the fixed
    start state `home` (goal 0, every element closed). A return is skipped when the agent is already
    home — commanding the state it is in would practice nothing — and the next random goal follows."""

    def __init__(self, n_goals: int, seed: int = 0, *, home: int = 0) -> None:
        if not 0 <= home < n_goals:
            raise ValueError(f"home {home} is out of range: goal ids are 0..{n_goals - 1}")
        self.home = home
        self.random = RandomSelector(n_goals, seed)
        self._return_next = False

    def next_goal(self, current_state: int, density: np.ndarray) -> int:
        goal = self.random.next_goal(current_state, density)  # drawn (and validated) on every call
        if self._return_next and current_state != self.home:
            self._return_next = False
            return self.home
        self._return_next = True
        return goal


def make_selector(name: str, graph: TaskGraph | None = None, demos_goal_sequence: Sequence[int] | None = None,
                  n_goals: int | None = None, seed: int = 0, *, patience: int = 0,
                  density: PracticeDensity = "goals") -> GoalSelector:
    """The practice selector called `name` (core.config.SelectorName). `graph` is needed by
    graph_search, `demos_goal_sequence` by bc; `n_goals` defaults to the graph's; `patience` and
    `density` are graph_search's (GraphSearchSelector)."""
    n = _n_goals(name, graph, n_goals)
    if name == "graph_search":
        return GraphSearchSelector(_need(graph, name, "graph"), seed, patience=patience, density=density)
    if name == "random":
        return RandomSelector(n, seed)
    if name == "bc":
        return BCTaskSelector(_need(demos_goal_sequence, name, "demos_goal_sequence"), n, seed)
    return ResetControllerSelector(n, seed)


def make_planner(name: str, graph: TaskGraph | None = None, demos_goal_sequence: Sequence[int] | None = None,
                 n_goals: int | None = None, seed: int = 0) -> Planner:
    """The test-time high level that goes with practice selector `name`: the task graph's shortest
    paths for graph_search, q's samples for bc, random goals for random and for reset_controller
    (the paper: "In this case, the high-level policy is a random controller")."""
    n = _n_goals(name, graph, n_goals)
    if name == "graph_search":
        return _need(graph, name, "graph")
    if name == "bc":
        return BCTaskSelector(_need(demos_goal_sequence, name, "demos_goal_sequence"), n, seed)
    return RandomSelector(n, seed)


def _n_goals(name: str, graph: TaskGraph | None, n_goals: int | None) -> int:
    if name not in SELECTOR_NAMES:
        raise ValueError(f"unknown selector {name!r}; choose from {list(SELECTOR_NAMES)}")
    if n_goals is None:
        return _need(graph, name, "graph or n_goals").n_goals
    if graph is not None and graph.n_goals != n_goals:
        raise ValueError(f"n_goals={n_goals} disagrees with the task graph's {graph.n_goals} goal states")
    return n_goals


def _need(value: T | None, name: str, what: str) -> T:
    if value is None:
        raise ValueError(f"selector {name!r} needs {what}")
    return value
