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
- **Shortest paths** use unit edge weights, as in the paper; all-pairs distances come from
  scipy.sparse.csgraph (breadth-first search) and are cached until the edge set changes.
- **Ties** between equal-length shortest paths: the lexicographically smallest sequence of goal ids
  wins — at every step the smallest-id successor that is one step closer to the goal. It depends only
  on the graph, never on insertion order or a random seed.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

CountKind = Literal["demo", "practice", "all"]


class Unreachable(Exception):
    """No path in the task graph from `start` to `goal`; callers report it (evaluation counts a
    failure, the selector skips the candidate)."""

    def __init__(self, start: int, goal: int) -> None:
        self.start, self.goal = start, goal
        super().__init__(f"goal state {goal} is not reachable from goal state {start} in the task graph")


class TaskGraph:
    """Directed graph over `n_goals` goal states with demo and practice transition counts.

    Implements core.interfaces.Planner through `plan`.
    """

    def __init__(self, n_goals: int, *, practice_edges: bool = False) -> None:
        if not isinstance(n_goals, (int, np.integer)) or n_goals < 1:
            raise ValueError(f"n_goals must be a positive integer, got {n_goals!r}")
        self.n_goals = int(n_goals)
        self.practice_edges = practice_edges
        self._demo = np.zeros((self.n_goals, self.n_goals), dtype=np.int64)
        self._practice = np.zeros((self.n_goals, self.n_goals), dtype=np.int64)
        self._dist: np.ndarray | None = None
        self._paths: dict[tuple[int, int], list[int]] = {}

    # -- building -------------------------------------------------------------------------------
    @classmethod
    def from_goal_sequence(cls, seq: Sequence[int], n_goals: int, *, practice_edges: bool = False) -> "TaskGraph":
        """Count i → j for every pair of consecutive changepoint labels in `seq`."""
        graph = cls(n_goals, practice_edges=practice_edges)
        graph.add_demo_sequence(seq)
        return graph

    @classmethod
    def from_demos(cls, demos: Any, n_goals: int | None = None, *, practice_edges: bool = False) -> "TaskGraph":
        """The graph of a `sim.dataset.Demonstrations` (its `goal_sequences`: the changepoint labels,
        cut at failed toggles); `n_goals` defaults to 2 ** len(demos.elements)."""
        n = 2 ** len(demos.elements) if n_goals is None else n_goals
        graph = cls(n, practice_edges=practice_edges)
        for seq in demos.goal_sequences:
            graph.add_demo_sequence(seq)
        return graph

    def add_demo_sequence(self, seq: Sequence[int]) -> None:
        """Add the transitions of one more demonstrated goal sequence."""
        ids = [self._check(g, "goal state") for g in seq]
        for i, j in zip(ids[:-1], ids[1:]):
            self._count(self._demo, i, j, adds_edge=True)

    def add_practice_transition(self, i: int, j: int) -> None:
        """Count a practice episode that started in goal state i and ended in j."""
        self._count(self._practice, self._check(i, "start"), self._check(j, "end"), adds_edge=self.practice_edges)

    def _count(self, counts: np.ndarray, i: int, j: int, *, adds_edge: bool) -> None:
        new_edge = adds_edge and i != j and not self.adjacency[i, j]
        counts[i, j] += 1
        if new_edge:
            self._dist, self._paths = None, {}

    def _check(self, g: Any, what: str) -> int:
        if isinstance(g, (bool, np.bool_)) or not isinstance(g, (int, np.integer)):
            raise ValueError(f"{what} must be an integer goal id, got {g!r}")
        if not 0 <= g < self.n_goals:
            raise ValueError(f"{what} {g} is out of range: goal ids are 0..{self.n_goals - 1}")
        return int(g)

    # -- the graph ------------------------------------------------------------------------------
    @property
    def adjacency(self) -> np.ndarray:
        """A(i, j) as booleans: demonstrated (or, with practice_edges, practiced) and i != j."""
        counts = self._demo + self._practice if self.practice_edges else self._demo
        adj = counts > 0
        np.fill_diagonal(adj, False)
        return adj

    def successors(self, s: int) -> list[int]:
        """Goal states one edge away from s, in id order."""
        return np.flatnonzero(self.adjacency[self._check(s, "state")]).tolist()

    def _distances(self) -> np.ndarray:
        if self._dist is None:
            self._dist = shortest_path(csr_matrix(self.adjacency.astype(np.float64)), directed=True, unweighted=True)
        return self._dist

    def distance(self, start: int, goal: int) -> int:
        """Number of edges on a shortest path; raises Unreachable when there is none."""
        d = self._distances()[self._check(start, "start"), self._check(goal, "goal")]
        if not np.isfinite(d):
            raise Unreachable(start, goal)
        return int(d)

    def reachable_from(self, s: int) -> list[int]:
        """Goal states other than s that some path from s reaches, in id order."""
        s = self._check(s, "state")
        return [g for g in np.flatnonzero(np.isfinite(self._distances()[s])).tolist() if g != s]

    def path(self, start: int, goal: int) -> list[int]:
        """A shortest path [start, ..., goal] (the lexicographically smallest among equals)."""
        key = (self._check(start, "start"), self._check(goal, "goal"))
        if key not in self._paths:
            dist, adj = self._distances(), self.adjacency
            remaining = self.distance(start, goal)
            path = [start]
            while remaining:
                remaining -= 1
                path.append(int(np.flatnonzero(adj[path[-1]] & (dist[:, goal] == remaining))[0]))
            self._paths[key] = path
        return list(self._paths[key])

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

    def edges(self) -> list[dict[str, Any]]:
        """Every counted transition i != j: {source, target, demo_count, practice_count, in_graph}
        (in_graph: whether the planner uses it)."""
        adj = self.adjacency
        counted = (self._demo + self._practice) > 0
        np.fill_diagonal(counted, False)
        return [{"source": int(i), "target": int(j), "demo_count": int(self._demo[i, j]),
                 "practice_count": int(self._practice[i, j]), "in_graph": bool(adj[i, j])}
                for i, j in zip(*np.nonzero(counted))]

    def to_dict(self) -> dict[str, Any]:
        return {"n_goals": self.n_goals, "practice_edges": self.practice_edges,
                "demo_counts": self._demo.tolist(), "practice_counts": self._practice.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TaskGraph":
        graph = cls(d["n_goals"], practice_edges=bool(d.get("practice_edges", False)))
        graph.load_counts(d)
        return graph

    def load_counts(self, d: dict[str, Any]) -> None:
        """Replace the counts in place from a `to_dict()` (a resumed run keeps its graph object,
        which the selector and planner hold)."""
        for name, target in (("demo_counts", self._demo), ("practice_counts", self._practice)):
            counts = np.asarray(d.get(name, target), dtype=np.int64)
            if counts.shape != target.shape or (counts < 0).any():
                raise ValueError(f"{name} must be a {self.n_goals}x{self.n_goals} matrix of non-negative counts")
            target[:] = counts
        self._dist, self._paths = None, {}

    def __repr__(self) -> str:
        return f"TaskGraph(n_goals={self.n_goals}, edges={int(self.adjacency.sum())})"

