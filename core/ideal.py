"""The BC-vs-graph-search ablation (paper, "Visualizations and Ablations", the path-length figure):
with a perfect low level, how many sub-goals does each high level command on the inverted-goal tasks
when both learn from the same cyclic play data?

Play: starting from every element closed, the demonstrator toggles one element chosen uniformly at
random, again and again — a random walk on the toggle graph (the k-cube), so the data is full of
cycles (an element toggled straight back, loops around the cube) and detours, as play is. The task
graph and the BC high level (core.highlevel_bc) are built from that one goal sequence. Evaluation is
the paper's protocol (core.evaluation) with the low level replaced by "the commanded goal is
reached": every start s, goal = s with every bit flipped, re-planning after every sub-goal, at most 6
high-level steps; a failed task's path length is the full budget. The optimum is k sub-goals.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from core.chain import seed_summary
from core.evaluation import inverted
from core.graph import TaskGraph, Unreachable
from core.highlevel_bc import DEFAULT_WINDOW, MAX_HIGH_LEVEL_STEPS, BCTaskSelector
from core.interfaces import Planner

IDEAL_METHODS = ("graph_search", "bc")  # "bc_greedy" (argmax of q instead of a sample) is also accepted


def toggle_play(n_elements: int, n_toggles: int, seed: int) -> list[int]:
    """A cyclic play goal sequence: n_toggles random single-element toggles from state 0."""
    rng = np.random.default_rng(seed)
    seq = [0]
    for bit in rng.integers(n_elements, size=n_toggles):
        seq.append(seq[-1] ^ (1 << int(bit)))
    return seq


def run_ideal_task(planner: Planner, start: int, goal: int, max_steps: int = MAX_HIGH_LEVEL_STEPS) -> int | None:
    """Sub-goals commanded to reach `goal` from `start` with a perfect low level; None on failure."""
    state, commanded = start, 0
    while state != goal and commanded < max_steps:
        try:
            plan = planner.plan(state, goal)
        except Unreachable:
            return None
        state, commanded = plan[0], commanded + 1
    return commanded if state == goal else None


def evaluate_ideal(planner: Planner, n_goals: int, *, repeats: int = 1,
                   max_steps: int = MAX_HIGH_LEVEL_STEPS) -> tuple[float, float]:
    """(success rate, mean path length) over the 2^k inverted-goal tasks, each run `repeats` times
    (a sampling planner differs run to run); a failed run counts `max_steps`."""
    lengths = [run_ideal_task(planner, s, inverted(s, n_goals), max_steps) for s in range(n_goals) for _ in range(repeats)]
    return float(np.mean([n is not None for n in lengths])), float(np.mean([max_steps if n is None else n for n in lengths]))


def ideal_planner(method: str, play: Sequence[int], n_goals: int, seed: int, window: int) -> Planner:
    if method == "graph_search":
        return TaskGraph.from_goal_sequence(play, n_goals)
    if method in ("bc", "bc_greedy"):
        return BCTaskSelector(play, n_goals, seed, window=window, greedy=method == "bc_greedy")
    raise ValueError(f"unknown ideal method {method!r}; choose from {[*IDEAL_METHODS, 'bc_greedy']}")


@dataclass
class IdealResult:
    seeds: list[int]
    n_toggles: int
    window: int
    # n_elements -> method -> metric ("success_rate" | "path_length") -> per-seed values
    per_seed: dict[int, dict[str, dict[str, list[float]]]] = field(default_factory=dict)

    def methods(self, n_elements: int) -> dict[str, dict[str, dict[str, float | list[float]]]]:
        """The `methods` part of ideal.json for one element count."""
        return {m: {k: seed_summary(v) for k, v in metrics.items()} for m, metrics in self.per_seed[n_elements].items()}


def ideal_experiment(element_counts: Sequence[int] = (2, 3), methods: Sequence[str] = IDEAL_METHODS,
                     seeds: Sequence[int] = (0, 1, 2), n_toggles: int = 200, window: int = DEFAULT_WINDOW,
                     repeats: int = 20) -> IdealResult:
    """Per seed: one play sequence per element count; every method learns from it and is evaluated."""
    result = IdealResult(seeds=list(seeds), n_toggles=n_toggles, window=window)
    for k in element_counts:
        n_goals = 2 ** k
        table = result.per_seed.setdefault(k, {m: {"success_rate": [], "path_length": []} for m in methods})
        for seed in seeds:
            play = toggle_play(k, n_toggles, seed)
            for m in methods:
                success, length = evaluate_ideal(ideal_planner(m, play, n_goals, seed, window), n_goals, repeats=repeats)
                table[m]["success_rate"].append(success)
                table[m]["path_length"].append(length)
    return result
