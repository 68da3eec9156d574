"""The chain-MDP ablation (paper, "Visualizations and Ablations", the chain-MDP entropy figure).

32 goal states in a line, each linked to its neighbours; a perfect low level reaches every commanded
goal. Practicing for N steps with graph search (Algorithm 1) keeps the visitation density near
uniform; a random walk on tasks (a random neighbour each step) covers the chain slowly. We record the
entropy (bits) of the visitation density after every step; the maximum is log2 32 = 5 bits.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.density import check_density, entropy_bits
from core.graph import TaskGraph
from core.interfaces import GoalSelector
from core.selection import GraphSearchSelector, NoReachableGoal

CHAIN_METHODS = ("graph_search", "random_walk")


def chain_graph(n_states: int = 32) -> TaskGraph:
    """The chain as a task graph: the one a demonstration walking the chain out and back gives."""
    walk = list(range(n_states)) + list(range(n_states - 2, -1, -1))
    return TaskGraph.from_goal_sequence(walk, n_states)


class RandomWalkSelector:
    """A random walk on tasks: a uniformly random successor of the current state in the task graph."""

    def __init__(self, graph: TaskGraph, seed: int = 0) -> None:
        self.graph = graph
        self.rng = np.random.default_rng(seed)

    def next_goal(self, current_state: int, density: np.ndarray) -> int:
        check_density(density, self.graph.n_goals)
        successors = self.graph.successors(current_state)
        if not successors:
            raise NoReachableGoal(current_state)
        return int(self.rng.choice(successors))


def chain_selector(method: str, graph: TaskGraph, seed: int) -> GoalSelector:
    if method == "graph_search":
        return GraphSearchSelector(graph, seed)
    if method == "random_walk":
        return RandomWalkSelector(graph, seed)
    raise ValueError(f"unknown chain method {method!r}; choose from {list(CHAIN_METHODS)}")


def practice_chain(method: str, *, n_states: int = 32, steps: int = 1000, seed: int = 0, start: int = 0) -> np.ndarray:
    """Entropy (bits) of the visitation density after each of `steps` practice steps from `start`
    (an end of the chain): ρ counts the goal state reached by every step, as in the practice loop."""
    graph = chain_graph(n_states)
    selector = chain_selector(method, graph, seed)
    rho = np.zeros(n_states, dtype=np.int64)
    state, curve = start, np.empty(steps)
    for t in range(steps):
        state = selector.next_goal(state, rho)  # the perfect low level reaches every commanded goal
        rho[state] += 1
        curve[t] = entropy_bits(rho)
    return curve


def seed_summary(values: Sequence[float]) -> dict[str, float | list[float]]:
    """{"mean", "std", "per_seed"} as SUITE.json holds a metric; std over seeds with ddof=0."""
    v = np.asarray(values, dtype=np.float64)
    return {"mean": float(v.mean()), "std": float(v.std()), "per_seed": v.tolist()}


@dataclass
class ChainResult:
    n_states: int
    steps: int
    seeds: list[int]
    curves: dict[str, np.ndarray]  # method -> (len(seeds), steps) entropy in bits after each step

    def entropy_at(self, method: str, step: int) -> list[float]:
        """Per-seed entropy after `step` practice steps (1..steps)."""
        return self.curves[method][:, step - 1].tolist()

    def methods(self) -> dict[str, dict[str, dict[str, float | list[float]]]]:
        """The `methods` part of chain.json: final_entropy per method."""
        return {m: {"final_entropy": seed_summary(self.entropy_at(m, self.steps))} for m in self.curves}


def chain_experiment(methods: Sequence[str] = CHAIN_METHODS, seeds: Sequence[int] = (0, 1, 2), steps: int = 1000,
                     n_states: int = 32) -> ChainResult:
    """Per-seed entropy curves for every method."""
    curves = {m: np.stack([practice_chain(m, n_states=n_states, steps=steps, seed=s) for s in seeds]) for m in methods}
    return ChainResult(n_states=n_states, steps=steps, seeds=list(seeds), curves=curves)
