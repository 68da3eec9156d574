"""The task graph (paper, "Task Sequencing via Graph Search"): a directed graph over the 2^k goal
states whose edge i → j means the demonstrations went from goal state i straight to goal state j.

The paper builds A(i, j) = 1 from the demonstrations by counting transitions between consecutive
changepoint labels. We keep the counts themselves (for the heatmap and the UI) and, separately, the
transitions practice produced. Design choices the paper leaves open:

- **Practice edges.** By default practice transitions are only counted: the planner's graph is the
  paper's, built from demonstrations alone. A transition that happened once in practice (two elements
  knocked in one episode, say) is no evidence the policy can repeat it, and an edge the low level
  cannot follow makes every plan through it fail. `practice_edges=True` lets practice add edges.
- **Self-transitions** (i → i: a failed practice episode) are counted on the diagonal of the counts
  but are never edges: a path never stays in place.
- **Edge weights** (`weights`). `unit`, the paper's: every edge costs 1. `learned`: edge i → j costs
  −log p̂(i → j), p̂ the posterior mean success of the practice commands of goal j from goal state i
  under a Beta(1 + min(d, PRIOR_DEMOS), 1) prior, d = the edge's demonstration count: each
  demonstration is evidence the step can be made, but by the demonstrator, not the low level, so at
  most PRIOR_DEMOS = 4 of them count (prior mean 5/6, worth 6 trials): after a dozen practice commands
  the low level's own record dominates. Before any practice every edge demonstrated ≥ 4 times costs the
  same, so the learned planner starts as the paper's. With learned weights a practice transition
  seen LEARNED_EDGE_AFTER = 3 times becomes an edge (once could be an accident; its prior is
  Beta(1, 1)). p̂ is reported for every counted transition in either mode (`edges()`).
- **Shortest paths**: all-pairs distances from scipy.sparse.csgraph (breadth-first for unit weights,
  Dijkstra for learned ones), cached until an edge or a weight changes (`ShortestPaths`).
- **Ties** between equally short paths: the lexicographically smallest sequence of goal ids wins — at
  every step the smallest-id successor that lies on a shortest path (weights compared to within
  1e-9). It depends only on the graph, never on insertion order or a random seed.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

CountKind = Literal["demo", "practice", "all"]
Weights = Literal["unit", "learned"]  # core.config.GraphWeights
PRIOR_DEMOS = 4  # demonstrations that count as prior successes of an edge (module docstring)
LEARNED_EDGE_AFTER = 3  # practice transitions that make an edge with learned weights
TIE_TOLERANCE = 1e-9


class Unreachable(Exception):
    """No path in the task graph from `start` to `goal`; callers report it (evaluation counts a
    failure, the selector skips the candidate)."""

    def __init__(self, start: int, goal: int) -> None:
        self.start, self.goal = start, goal
        super().__init__(f"goal state {goal} is not reachable from goal state {start} in the task graph")


def edge_success(demo: np.ndarray, commanded: np.ndarray, reached: np.ndarray) -> np.ndarray:
    """p̂ per edge: the posterior mean (α + reached) / (α + 1 + commanded) with α = 1 + min(demo, PRIOR_DEMOS)."""
    alpha = 1.0 + np.minimum(demo, PRIOR_DEMOS)
    return (alpha + reached) / (alpha + 1.0 + commanded)


def edge_weights(adjacency: np.ndarray, p_hat: np.ndarray | None) -> np.ndarray:
    """The planner's cost per edge (0 where there is none, as scipy's sparse graphs read it): 1 for unit
    weights (`p_hat` None), −log p̂ for learned ones (p̂ < 1 always, so every edge costs more than 0)."""
    costs = np.ones(adjacency.shape) if p_hat is None else -np.log(p_hat)
    return np.where(adjacency, costs, 0.0)


class ShortestPaths:
    """All-pairs shortest paths over a matrix of edge costs (0 = no edge) with the module's tie rule.
    Implements core.interfaces.Planner through `plan`; the stored graph of a run plans through one too
    (app/api/routes/planning.py), so both follow the same rule."""

    def __init__(self, costs: np.ndarray) -> None:
        self.costs = np.asarray(costs, dtype=np.float64)
        self.unit = bool(np.all((self.costs == 0) | (self.costs == 1)))
        self.dist = shortest_path(csr_matrix(self.costs), directed=True, unweighted=self.unit)
        self._paths: dict[tuple[int, int], list[int]] = {}

    def distance(self, start: int, goal: int) -> float:
        d = self.dist[start, goal]
        if not np.isfinite(d):
            raise Unreachable(start, goal)
        return float(d)

    def reachable_from(self, s: int) -> list[int]:
        return [g for g in np.flatnonzero(np.isfinite(self.dist[s])).tolist() if g != s]

    def path(self, start: int, goal: int) -> list[int]:
        key = (start, goal)
        if key not in self._paths:
            self.distance(start, goal)  # raises Unreachable
            path, to_goal = [start], self.dist[:, goal]
            while path[-1] != goal:
                i = path[-1]
                on_path = (self.costs[i] > 0) & (np.abs(self.costs[i] + to_goal - to_goal[i]) <= TIE_TOLERANCE)
                path.append(int(np.flatnonzero(on_path)[0]))
            self._paths[key] = path
        return list(self._paths[key])

    def plan(self, start: int, goal: int) -> list[int]:
        return self.path(start, goal)[1:]


class TaskGraph:
    """Directed graph over `n_goals` goal states with demo and practice transition counts, and the
    practice commands along each edge (the loop's per-task counts: how often goal j was commanded from
    goal state i, and how often it was reached).

    Implements core.interfaces.Planner through `plan`.
    """

    def __init__(self, n_goals: int, *, practice_edges: bool = False, weights: Weights = "unit") -> None:
        if not isinstance(n_goals, (int, np.integer)) or n_goals < 1:
            raise ValueError(f"n_goals must be a positive integer, got {n_goals!r}")
        if weights not in ("unit", "learned"):
            raise ValueError(f"weights must be 'unit' or 'learned', got {weights!r}")
        self.n_goals = int(n_goals)
        self.practice_edges, self.weights = practice_edges, weights
        shape = (self.n_goals, self.n_goals)
        self._demo, self._practice = np.zeros(shape, dtype=np.int64), np.zeros(shape, dtype=np.int64)
        self._commanded, self._reached = np.zeros(shape, dtype=np.int64), np.zeros(shape, dtype=np.int64)
        self._made = np.zeros(shape, dtype=np.int64)
        self._planner: ShortestPaths | None = None

    # -- building -------------------------------------------------------------------------------
    @classmethod
    def from_goal_sequence(cls, seq: Sequence[int], n_goals: int, **options: Any) -> "TaskGraph":
        """Count i → j for every pair of consecutive changepoint labels in `seq`; `options` are the
        constructor's (practice_edges, weights)."""
        graph = cls(n_goals, **options)
        graph.add_demo_sequence(seq)
        return graph

    @classmethod
    def from_demos(cls, demos: Any, n_goals: int | None = None, **options: Any) -> "TaskGraph":
        """The graph of a `sim.dataset.Demonstrations` (its `goal_sequences`: the changepoint labels,
        cut at failed toggles); `n_goals` defaults to 2 ** len(demos.elements)."""
        n = 2 ** len(demos.elements) if n_goals is None else n_goals
        graph = cls(n, **options)
        for seq in demos.goal_sequences:
            graph.add_demo_sequence(seq)
        return graph

    def add_demo_sequence(self, seq: Sequence[int]) -> None:
        """Add the transitions of one more demonstrated goal sequence."""
        ids = [self._check(g, "goal state") for g in seq]
        for i, j in zip(ids[:-1], ids[1:]):
            self._demo[i, j] += 1
        self._planner = None

    def add_practice_transition(self, i: int, j: int) -> None:
        """Count a practice episode that started in goal state i and ended in j."""
        i, j = self._check(i, "start"), self._check(j, "end")
        had_edge = self.adjacency[i, j]
        self._practice[i, j] += 1
        if had_edge != self.adjacency[i, j]:
            self._planner = None

    def add_practice_command(self, start: int, goal: int, reached: bool, *, made: bool = False) -> None:
        """Count a practice episode that commanded `goal` from goal state `start`: p̂'s evidence. `made`:
        the scene ended at `goal` all the same (the arm's way home finished a failed toggle)."""
        start, goal = self._check(start, "start"), self._check(goal, "goal")
        self._commanded[start, goal] += 1
        self._reached[start, goal] += bool(reached)
        self._made[start, goal] += bool(reached or made)
        if self.weights == "learned":
            self._planner = None

    def _check(self, g: Any, what: str) -> int:
        if isinstance(g, (bool, np.bool_)) or not isinstance(g, (int, np.integer)):
            raise ValueError(f"{what} must be an integer goal id, got {g!r}")
        if not 0 <= g < self.n_goals:
            raise ValueError(f"{what} {g} is out of range: goal ids are 0..{self.n_goals - 1}")
        return int(g)

    # -- the graph ------------------------------------------------------------------------------
    @property
    def adjacency(self) -> np.ndarray:
        """A(i, j) as booleans, i != j: demonstrated; or practiced, with practice_edges; or practiced
        LEARNED_EDGE_AFTER times, with learned weights."""
        adj = self._demo > 0
        if self.practice_edges:
            adj |= self._practice > 0
        if self.weights == "learned":
            adj |= self._practice >= LEARNED_EDGE_AFTER
        np.fill_diagonal(adj, False)
        return adj

    @property
    def success(self) -> np.ndarray:
        """p̂[i, j] for every pair (module docstring), whether or not i → j is an edge."""
        return edge_success(self._demo, self._commanded, self._reached)

    def _paths(self) -> ShortestPaths:
        if self._planner is None:
            self._planner = ShortestPaths(edge_weights(self.adjacency, self.success if self.weights == "learned"
                                                       else None))
        return self._planner

    def successors(self, s: int) -> list[int]:
        """Goal states one edge away from s, in id order."""
        return np.flatnonzero(self.adjacency[self._check(s, "state")]).tolist()

    def distance(self, start: int, goal: int) -> float:
        """Length of a shortest path in the graph's weights (edges, for unit weights); raises
        Unreachable when there is none."""
        return self._paths().distance(self._check(start, "start"), self._check(goal, "goal"))

    def reachable_from(self, s: int) -> list[int]:
        """Goal states other than s that some path from s reaches, in id order."""
        return self._paths().reachable_from(self._check(s, "state"))

    def path(self, start: int, goal: int) -> list[int]:
        """A shortest path [start, ..., goal] (the lexicographically smallest among equals)."""
        return self._paths().path(self._check(start, "start"), self._check(goal, "goal"))

    def plan(self, start: int, goal: int) -> list[int]:
        """Planner protocol: the sub-goals to command, start excluded, goal included."""
        return self.path(start, goal)[1:]

    # -- reading it out -------------------------------------------------------------------------
    def counts_matrix(self, kind: CountKind = "demo") -> np.ndarray:
        """Transition counts [from, to] for the heatmap (the paper's demo-distribution figures)."""
        if kind == "demo":
            return self._demo.copy()
        if kind == "practice":
            return self._practice.copy()
        if kind == "all":
            return self._demo + self._practice
        raise ValueError(f"kind must be 'demo', 'practice' or 'all', got {kind!r}")

    def made_counts(self) -> np.ndarray:
        """[start, goal]: practice commands of `goal` from `start` after which the scene was at `goal`,
        reached or finished by the arm's way home (the edge density's counts, core.selection)."""
        return self._made.copy()

    def practice_tasks(self) -> list[dict[str, int]]:
        """Every (start goal state, commanded goal) practised so far: how often, how often reached."""
        return [{"start": int(i), "goal": int(j), "commanded": int(self._commanded[i, j]),
                 "reached": int(self._reached[i, j])} for i, j in zip(*np.nonzero(self._commanded))]

    def edges(self) -> list[dict[str, Any]]:
        """Every counted transition i != j: {source, target, demo_count, practice_count, in_graph,
        p_hat} (in_graph: whether the planner uses it; p_hat: its posterior practice success)."""
        adj, p_hat = self.adjacency, self.success
        counted = (self._demo + self._practice) > 0
        np.fill_diagonal(counted, False)
        return [{"source": int(i), "target": int(j), "demo_count": int(self._demo[i, j]),
                 "practice_count": int(self._practice[i, j]), "in_graph": bool(adj[i, j]),
                 "p_hat": round(float(p_hat[i, j]), 6)}
                for i, j in zip(*np.nonzero(counted))]

    _COUNTS = (("demo_counts", "_demo"), ("practice_counts", "_practice"), ("commanded_counts", "_commanded"),
               ("reached_counts", "_reached"), ("made_counts", "_made"))

    def to_dict(self) -> dict[str, Any]:
        return {"n_goals": self.n_goals, "practice_edges": self.practice_edges, "weights": self.weights,
                **{name: getattr(self, attr).tolist() for name, attr in self._COUNTS}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TaskGraph":
        graph = cls(d["n_goals"], practice_edges=bool(d.get("practice_edges", False)), weights=d.get("weights", "unit"))
        graph.load_counts(d)
        return graph

    def load_counts(self, d: dict[str, Any]) -> None:
        """Replace the counts in place from a `to_dict()` (a resumed run keeps its graph object,
        which the selector and planner hold); counts a dict lacks are kept, but for made counts, which
        are its reached counts where it has those (it was written before they were kept)."""
        if "made_counts" not in d and "reached_counts" in d:
            d = {**d, "made_counts": d["reached_counts"]}
        for name, attr in self._COUNTS:
            target = getattr(self, attr)
            counts = np.asarray(d.get(name, target), dtype=np.int64)
            if counts.shape != target.shape or (counts < 0).any():
                raise ValueError(f"{name} must be a {self.n_goals}x{self.n_goals} matrix of non-negative counts")
            target[:] = counts
        self._planner = None

    def __repr__(self) -> str:
        return f"TaskGraph(n_goals={self.n_goals}, edges={int(self.adjacency.sum())}, weights={self.weights!r})"
