"""The task graph: counting demonstrated transitions, shortest paths, unreachable goals, storage."""
from __future__ import annotations

import json
from collections import deque

import numpy as np
import pytest

from core.graph import TaskGraph, Unreachable
from sim.dataset import Demonstrations


def demos_with_goal_sequence(seq: list[int], elements: tuple[str, ...]) -> Demonstrations:
    """A real Demonstrations object whose changepoints are `seq` (one step per changepoint)."""
    n, d = len(seq) - 1, 3
    steps = np.arange(n, dtype=np.int64)
    return Demonstrations(
        observations=np.zeros((n, d), np.float32), actions=np.zeros((n, 9), np.float32),
        rewards=np.zeros(n, np.float32), next_observations=np.zeros((n, d), np.float32),
        states=np.asarray(seq[1:], np.int64), segment=steps, seg_start=steps, seg_end=steps + 1,
        seg_from=np.asarray(seq[:-1], np.int64), seg_target=np.asarray(seq[1:], np.int64),
        seg_success=np.ones(n, bool), changepoint_step=np.arange(-1, n, dtype=np.int64),
        changepoint_state=np.asarray(seq, np.int64), elements=elements)


def test_counting_a_known_demo_sequence_gives_the_known_graph_and_counts(tmp_path):
    seq = [0, 1, 3, 1, 0, 2, 0, 1]
    demos = Demonstrations.load(demos_with_goal_sequence(seq, ("slider", "cabinet")).save(tmp_path / "d.npz"))
    graph = TaskGraph.from_demos(demos)
    expected = np.zeros((4, 4), np.int64)
    for i, j, c in [(0, 1, 2), (1, 3, 1), (3, 1, 1), (1, 0, 1), (0, 2, 1), (2, 0, 1)]:
        expected[i, j] = c
    assert graph.n_goals == 4
    np.testing.assert_array_equal(graph.counts_matrix("demo"), expected)
    np.testing.assert_array_equal(graph.adjacency, expected > 0)
    # p̂ before practice: the prior mean (1 + min(d, 4)) / (2 + min(d, 4)), d demonstrations
    assert graph.edges() == [
        {"source": i, "target": j, "demo_count": int(expected[i, j]), "practice_count": 0, "in_graph": True,
         "p_hat": round((1 + min(expected[i, j], 4)) / (2 + min(expected[i, j], 4)), 6)}
        for i, j in zip(*np.nonzero(expected))]
    assert graph.successors(0) == [1, 2] and graph.successors(2) == [0]


def test_self_transitions_are_counted_but_never_edges():
    graph = TaskGraph.from_goal_sequence([0, 0, 1], 2)
    assert graph.counts_matrix()[0, 0] == 1 and not graph.adjacency[0, 0]
    assert graph.edges() == [{"source": 0, "target": 1, "demo_count": 1, "practice_count": 0, "in_graph": True,
                              "p_hat": round(2 / 3, 6)}]


def test_practice_transitions_are_counted_and_add_edges_only_when_asked():
    demo = [0, 1, 3, 2]  # 0 → 1 → 3 → 2: nothing leads back to 0
    counted = TaskGraph.from_goal_sequence(demo, 4)
    counted.add_practice_transition(2, 0)
    assert counted.counts_matrix("practice")[2, 0] == 1 and counted.reachable_from(2) == []
    assert {"source": 2, "target": 0, "demo_count": 0, "practice_count": 1, "in_graph": False,
            "p_hat": 0.5} in counted.edges()

    learning = TaskGraph.from_goal_sequence(demo, 4, practice_edges=True)
    assert learning.reachable_from(2) == []  # computes and caches the distances first
    learning.add_practice_transition(2, 0)
    assert learning.plan(2, 1) == [0, 1]  # the cache was refreshed by the new edge
    np.testing.assert_array_equal(learning.counts_matrix("all"), learning.counts_matrix("demo") + learning.counts_matrix("practice"))


def bfs_distances(adj: np.ndarray, start: int) -> dict[int, int]:
    dist, queue = {start: 0}, deque([start])
    while queue:
        u = queue.popleft()
        for v in np.flatnonzero(adj[u]):
            if int(v) not in dist:
                dist[int(v)] = dist[u] + 1
                queue.append(int(v))
    return dist


def all_shortest_paths(adj: np.ndarray, start: int, goal: int, length: int) -> list[list[int]]:
    """Brute force: every walk of exactly `length` edges from start that ends at goal."""
    paths = [[start]]
    for _ in range(length):
        paths = [p + [int(v)] for p in paths for v in np.flatnonzero(adj[p[-1]])]
    return [p for p in paths if p[-1] == goal]


def test_planner_paths_are_shortest_and_ties_take_the_smallest_ids():
    rng = np.random.default_rng(0)
    checked_unreachable = 0
    for _ in range(30):
        n = int(rng.integers(3, 9))
        seq = rng.integers(n, size=int(rng.integers(2, 3 * n))).tolist()
        graph = TaskGraph.from_goal_sequence(seq, n)
        adj = graph.adjacency
        for s in range(n):
            truth = bfs_distances(adj, s)
            assert graph.reachable_from(s) == sorted(g for g in truth if g != s)
            for g in range(n):
                if g not in truth:
                    with pytest.raises(Unreachable) as err:
                        graph.plan(s, g)
                    assert (err.value.start, err.value.goal) == (s, g)
                    checked_unreachable += 1
                    continue
                path = graph.path(s, g)
                assert graph.distance(s, g) == truth[g] == len(path) - 1
                assert path == min(all_shortest_paths(adj, s, g, truth[g]))
                assert graph.plan(s, g) == path[1:]
    assert checked_unreachable > 0


def test_square_graph_paths_and_reachability():
    square = TaskGraph.from_goal_sequence([0, 1, 3, 2, 0, 2, 3, 1, 0], 4)  # 0-1-3-2-0, both directions
    assert square.path(0, 3) == [0, 1, 3]  # 0-1-3 and 0-2-3 tie; the smaller ids win
    assert square.path(3, 0) == [3, 1, 0]
    assert square.plan(2, 2) == [] and square.distance(2, 2) == 0
    assert square.reachable_from(1) == [0, 2, 3]


def test_storage_round_trip_and_bad_input():
    graph = TaskGraph.from_goal_sequence([0, 1, 3, 2], 4)
    graph.add_practice_transition(2, 0)
    stored = json.loads(json.dumps(graph.to_dict()))
    back = TaskGraph.from_dict(stored)
    assert back.to_dict() == graph.to_dict() and back.edges() == graph.edges()
    with pytest.raises(ValueError, match="demo_counts"):
        TaskGraph.from_dict({**stored, "demo_counts": [[1, 2]]})
    with pytest.raises(ValueError, match="out of range"):
        graph.add_practice_transition(0, 4)
    with pytest.raises(ValueError, match="integer"):
        graph.path(0.5, 1)
    with pytest.raises(ValueError, match="kind"):
        graph.counts_matrix("everything")
    with pytest.raises(ValueError, match="n_goals"):
        TaskGraph(0)


def test_labels_either_side_of_a_failed_toggle_are_not_an_edge():
    """Play 0 →(slider)→ 1, a failed toggle that leaves the scene astray, then a toggle that reaches 2,
    then 2 → 0: the labels read 0, 1, 2, 0, but 1 → 2 (two elements at once) was never demonstrated."""
    n, d = 4, 3
    steps = np.arange(n, dtype=np.int64)
    demos = Demonstrations(
        observations=np.zeros((n, d), np.float32), actions=np.zeros((n, 9), np.float32),
        rewards=np.zeros(n, np.float32), next_observations=np.zeros((n, d), np.float32),
        states=np.array([1, 1, 2, 0]), segment=steps, seg_start=steps, seg_end=steps + 1,
        seg_from=np.array([0, 1, 3, 2]), seg_target=np.array([1, 0, 2, 0]),
        seg_success=np.array([True, False, True, True]), changepoint_step=np.array([-1, 0, 2, 3]),
        changepoint_state=np.array([0, 1, 2, 0]), elements=("slider", "cabinet"))
    assert demos.goal_sequence == [0, 1, 2, 0]
    assert demos.goal_sequences == [[0, 1], [2, 0]]
    graph = TaskGraph.from_demos(demos)
    assert {(e["source"], e["target"]) for e in graph.edges() if e["demo_count"]} == {(0, 1), (2, 0)}


def test_learned_weights_route_around_an_edge_practice_keeps_failing():
    square = [0, 1, 3, 2, 0, 2, 3, 1, 0] * 4  # 0-1-3-2-0 both directions, every edge demonstrated 4 times
    unit = TaskGraph.from_goal_sequence(square, 4)
    learned = TaskGraph.from_goal_sequence(square, 4, weights="learned")
    assert learned.path(0, 3) == unit.path(0, 3) == [0, 1, 3]  # before practice: the paper's planner
    for _ in range(3):
        learned.add_practice_command(0, 1, reached=False)
        unit.add_practice_command(0, 1, reached=False)
    # p̂(0 → 1) = 5 / 9: −log p̂ + −log 5/6 > 2 · −log 5/6, so the plan goes through 2
    assert learned.edges()[0] == {"source": 0, "target": 1, "demo_count": 4, "practice_count": 0, "in_graph": True,
                                  "p_hat": round(5 / 9, 6)}
    assert learned.path(0, 3) == [0, 2, 3] and unit.path(0, 3) == [0, 1, 3]
    assert learned.distance(0, 3) == pytest.approx(-2 * np.log(5 / 6))
    learned.add_practice_command(0, 1, reached=True)
    for _ in range(3):
        learned.add_practice_command(0, 2, reached=False)
    assert learned.path(0, 3) == [0, 1, 3]  # 0 → 1 has the better record now: 6 / 10 against 5 / 9
    assert TaskGraph.from_dict(json.loads(json.dumps(learned.to_dict()))).edges() == learned.edges()


def test_a_practice_transition_seen_three_times_becomes_a_learned_edge():
    learned = TaskGraph.from_goal_sequence([0, 1, 3], 4, weights="learned")
    for n in range(1, 4):
        assert learned.reachable_from(0) == [1, 3]
        learned.add_practice_transition(0, 2)
    assert learned.reachable_from(0) == [1, 2, 3] and learned.successors(0) == [1, 2]
    assert {"source": 0, "target": 2, "demo_count": 0, "practice_count": 3, "in_graph": True,
            "p_hat": 0.5} in learned.edges()
    unit = TaskGraph.from_goal_sequence([0, 1, 3], 4)
    for _ in range(3):
        unit.add_practice_transition(0, 2)
    assert unit.reachable_from(0) == [1, 3]
    with pytest.raises(ValueError, match="weights"):
        TaskGraph(4, weights="heavy")


def test_learned_paths_are_the_cheapest_and_ties_take_the_smallest_ids():
    """scipy's Dijkstra and the tie rule against every simple path, on random graphs and records."""
    rng = np.random.default_rng(1)
    for _ in range(25):
        n = int(rng.integers(3, 7))
        graph = TaskGraph.from_goal_sequence(rng.integers(n, size=3 * n).tolist(), n, weights="learned")
        for _ in range(4 * n):
            graph.add_practice_command(int(rng.integers(n)), int(rng.integers(n)), bool(rng.integers(2)))
        cost = -np.log(graph.success)
        adj = graph.adjacency
        for s in range(n):
            for g in graph.reachable_from(s):
                paths = simple_paths(adj, s, g)
                best = min(sum(cost[a, b] for a, b in zip(p, p[1:])) for p in paths)
                assert graph.distance(s, g) == pytest.approx(best)
                cheapest = [p for p in paths if sum(cost[a, b] for a, b in zip(p, p[1:])) <= best + 1e-9]
                assert graph.path(s, g) == min(cheapest)


def simple_paths(adj: np.ndarray, s: int, g: int) -> list[list[int]]:
    out, stack = [], [[s]]
    while stack:
        p = stack.pop()
        if p[-1] == g:
            out.append(p)
            continue
        stack.extend(p + [int(j)] for j in np.flatnonzero(adj[p[-1]]) if j not in p)
    return out


def test_a_command_the_scene_made_counts_as_made_not_reached():
    """made: the scene ended at the goal though the command failed (the arm's way home finished the
    toggle). p̂ and the reached counts take it as the failure it was; the edge density's made counts do
    not. A dict written before made counts were kept gives them its reached counts."""
    graph = TaskGraph.from_goal_sequence([0, 1, 0], 2)
    graph.add_practice_command(0, 1, reached=False, made=True)
    graph.add_practice_command(0, 1, reached=True)
    graph.add_practice_command(1, 0, reached=False)
    assert graph.made_counts().tolist() == [[0, 2], [0, 0]]
    assert [(t["start"], t["goal"], t["commanded"], t["reached"]) for t in graph.practice_tasks()] == [(0, 1, 2, 1),
                                                                                                    (1, 0, 1, 0)]
    assert TaskGraph.from_dict(json.loads(json.dumps(graph.to_dict()))).made_counts().tolist() == [[0, 2], [0, 0]]
    older = {k: v for k, v in graph.to_dict().items() if k != "made_counts"}
    assert TaskGraph.from_dict(older).made_counts().tolist() == [[0, 1], [0, 0]]
