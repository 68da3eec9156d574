"""Goal selection: Algorithm 1 worked by hand on the 4-state square, the baselines, the protocol."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from core.graph import TaskGraph
from core.highlevel_bc import BCTaskSelector, relabel
from core.selection import (SELECTOR_NAMES, GraphSearchSelector, NoReachableGoal, RandomSelector,
                            ResetControllerSelector, make_planner, make_selector)

# 0-1-3-2-0, both directions (goal ids of 2 elements: 0 = 00, 1 = 01, 2 = 10, 3 = 11).
# Shortest-path ties take the smaller ids: 0→3 is 0-1-3, 3→0 is 3-1-0, 1→2 is 1-0-2.
SQUARE_PLAY = [0, 1, 3, 2, 0, 2, 3, 1, 0]


@pytest.fixture
def square() -> TaskGraph:
    return TaskGraph.from_goal_sequence(SQUARE_PLAY, 4)


# (current state, ρ, expected H(ρ') per candidate, expected target, expected command), by hand:
HAND_WORKED = [
    # ρ = [1,0,0,0] at 0. →1: ρ'=[1,1,0,0], H=1. →2: [1,0,1,0], H=1. →3 via 1: [1,1,0,1], H=log2 3=1.585.
    # Goal 3 wins; command its first step, 1.
    (0, [1, 0, 0, 0], {1: 1.0, 2: 1.0, 3: np.log2(3)}, 3, 1),
    # ρ = [1,3,0,0] at 0 (1 over-visited). →1: [1,4,0,0], p=(.2,.8), H=.2·2.3219+.8·0.3219=0.7219.
    # →2: [1,3,1,0], p=(.2,.6,.2), H=2·.2·2.3219+.6·0.7370=1.3710.
    # →3 via 1: [1,4,0,1], p=(1/6,2/3,1/6), H=2·(1/6)·2.585+(2/3)·0.585=1.2516.
    # Goal 2 wins (its path avoids 1); command 2.
    (0, [1, 3, 0, 0], {1: 0.7219, 2: 1.3710, 3: 1.2516}, 2, 2),
    # ρ = [2,1,0,2] at 1. →0: [3,1,0,2], p=(1/2,1/6,1/3), H=.5+.4308+.5283=1.4591. →3: [2,1,0,3], the same 1.4591.
    # →2 via 0: [3,1,1,2], p=(3/7,1/7,1/7,2/7), H=.5239+2·.4011+.5164=1.8424.
    # Goal 2 wins; command the first step of 1-0-2, i.e. 0.
    (1, [2, 1, 0, 2], {0: 1.4591, 3: 1.4591, 2: 1.8424}, 2, 0),
]


@pytest.mark.parametrize("current, rho, entropies, target, command", HAND_WORKED)
def test_practice_goal_select_hand_worked_on_the_square(square, current, rho, entropies, target, command):
    selector = GraphSearchSelector(square, seed=0)
    scores = selector.scores(current, np.array(rho))
    assert scores.keys() == entropies.keys()
    for goal, h in entropies.items():
        assert scores[goal] == pytest.approx(h, abs=1e-4)
    assert selector.next_goal(current, np.array(rho)) == command
    assert selector.last_target == target


def test_ties_are_broken_by_the_seed_reproducibly(square):
    # ρ = [2,0,0,0] at 3. →1: [2,1,0,0], H=0.9183. →2: [2,0,1,0], H=0.9183. →0 via 1: [3,1,0,0], H=0.8113.
    # Goals 1 and 2 tie; the seeded generator picks one.
    rho = np.array([2, 0, 0, 0])
    def picks(seed: int) -> list[int]:
        selector = GraphSearchSelector(square, seed)
        return [selector.next_goal(3, rho) for _ in range(40)]
    assert picks(7) == picks(7)
    assert set(picks(7)) == {1, 2}
    assert picks(7) != picks(8)


def stuck_commands(selector: GraphSearchSelector, state: int, episodes: int) -> list[int]:
    """The commands a selector gives while every episode fails: it stays at `state`, and ρ counts
    `state` once per episode, as the practice loop does."""
    rho, commands = np.zeros(4), []
    for _ in range(episodes):
        commands.append(selector.next_goal(state, rho))
        rho[state] += 1
    return commands


def test_algorithm_1_repeats_a_failing_command_and_patience_moves_on(square):
    # Stuck at 0: ρ grows at 0 only, so goal 3 (via 1) keeps the highest entropy and 1 is commanded
    # every time. With patience 2, the third command from 0 skips first step 1 and takes 2; once
    # every first step has failed twice in a row the counts start over.
    assert stuck_commands(GraphSearchSelector(square, seed=0), 0, 8) == [1] * 8
    assert stuck_commands(GraphSearchSelector(square, seed=0, patience=2), 0, 8) == [1, 1, 2, 2, 1, 1, 2, 2]


def test_patience_counts_only_failures_in_a_row_from_one_state(square):
    selector = GraphSearchSelector(square, seed=0, patience=2)
    rho = np.array([1.0, 0, 0, 0])
    assert selector.next_goal(0, rho) == 1  # fails: the next call is from 0 again
    assert selector.next_goal(0, rho) == 1  # fails again: 1 has failed twice from 0
    assert selector.next_goal(1, rho) in (0, 3)  # ...but this one came from 1: the last command succeeded
    assert selector.next_goal(0, rho) == 1  # back at 0, the count started over
    with pytest.raises(ValueError, match="patience"):
        GraphSearchSelector(square, patience=-1)


def test_unreachable_candidates_are_skipped_and_a_dead_end_is_reported():
    directed = TaskGraph.from_goal_sequence([3, 0, 1, 2, 0], 4)  # 3→0, 0→1, 1→2, 2→0: 3 unreachable from 0
    selector = GraphSearchSelector(directed)
    # at 0 with ρ = 0: →1: [0,1,0,0], H=0; →2 via 1: [0,1,1,0], H=1; 3 is skipped. Command 1, aiming for 2.
    assert selector.scores(0, np.zeros(4)) == {1: 0.0, 2: 1.0}
    assert selector.next_goal(0, np.zeros(4)) == 1 and selector.last_target == 2
    dead_end = GraphSearchSelector(TaskGraph.from_goal_sequence([0, 1], 2))
    with pytest.raises(NoReachableGoal) as err:
        dead_end.next_goal(1, np.zeros(2))
    assert err.value.state == 1


@pytest.mark.parametrize("name", SELECTOR_NAMES)
def test_every_selector_obeys_the_protocol(square, name):
    selector = make_selector(name, square, SQUARE_PLAY, 4, seed=3)
    planner = make_planner(name, square, SQUARE_PLAY, 4, seed=3)
    rho, state = np.zeros(4, np.int64), 0
    for _ in range(50):  # a perfect low level: every commanded goal is reached
        goal = selector.next_goal(state, rho)
        assert type(goal) is int and 0 <= goal < 4 and goal != state
        state = goal
        rho[state] += 1
    for start in range(4):
        plan = planner.plan(start, start ^ 3)
        assert 1 <= len(plan) <= 6 and all(type(g) is int and 0 <= g < 4 for g in plan)
        assert planner.plan(start, start) == []
    with pytest.raises(ValueError, match="density"):
        selector.next_goal(0, np.zeros(3))


def test_factory_rejects_bad_names_and_missing_inputs(square):
    with pytest.raises(ValueError, match="unknown selector"):
        make_selector("greedy", square)
    with pytest.raises(ValueError, match="demos_goal_sequence"):
        make_selector("bc", square)
    with pytest.raises(ValueError, match="graph"):
        make_selector("graph_search", n_goals=4)
    with pytest.raises(ValueError, match="disagrees"):
        make_selector("random", square, n_goals=8)


def test_random_selector_is_uniform_over_the_other_goals():
    selector = RandomSelector(4, seed=0)
    counts = Counter(selector.next_goal(2, np.zeros(4)) for _ in range(3000))
    assert set(counts) == {0, 1, 3}
    assert all(abs(c / 3000 - 1 / 3) < 0.03 for c in counts.values())


def test_reset_controller_alternates_a_random_goal_and_home():
    selector = ResetControllerSelector(8, seed=1, home=0)
    state, commands = 0, []
    for _ in range(20):
        state = selector.next_goal(state, np.zeros(8))
        commands.append(state)
    assert commands[1::2] == [0] * 10 and all(g != 0 for g in commands[0::2])
    # a failed return (still away from home) is followed by a random goal, then a return again
    stuck = ResetControllerSelector(4, seed=1)
    first = stuck.next_goal(0, np.zeros(4))
    assert stuck.next_goal(first, np.zeros(4)) == 0
    stuck.next_goal(first, np.zeros(4))
    assert stuck.next_goal(first, np.zeros(4)) == 0
    # a failed random goal leaves the agent home when a return is due: the return is skipped
    at_home = ResetControllerSelector(4, seed=1)
    at_home.next_goal(0, np.zeros(4))
    assert at_home.next_goal(0, np.zeros(4)) != 0


def test_relabelling_within_a_window_by_hand():
    # [0,1,3,1], window 2. t=0: s=0, next=1, desired ∈ {1,3}. t=1: s=1, next=3, desired ∈ {3} (1 = s, skipped).
    # t=2: s=3, next=1, desired ∈ {1}.
    counts = relabel([0, 1, 3, 1], 4, window=2)
    expected = {(0, 1, 1): 1, (0, 3, 1): 1, (1, 3, 3): 1, (3, 1, 1): 1}
    assert {tuple(map(int, k)): int(counts[tuple(k)]) for k in np.argwhere(counts)} == expected


def test_bc_selector_learns_the_demonstrated_next_goals():
    loop = [0, 1, 3, 2] * 10 + [0]  # play that always goes round the square one way
    bc = BCTaskSelector(loop, 4, seed=0, greedy=True)
    np.testing.assert_array_equal(bc.q(0, 3), [0, 1, 0, 0])  # 0 → 1 on the way to 3
    np.testing.assert_array_equal(bc.q(1, 0), [0, 0, 0, 1])  # 1 → 3 → 2 → 0: the cycle, not the edge back
    assert bc.plan(1, 0) == [3, 2, 0]
    rho = np.zeros(4)
    assert Counter(bc.next_goal(0, rho) for _ in range(200)).keys() == {1}  # every next goal is demonstrated
    # fallbacks: a pair never relabelled uses the state's next goals; a state never left is uniform
    sparse = BCTaskSelector([0, 1, 3], 4, window=1)
    np.testing.assert_array_equal(sparse.q(0, 2), [0, 1, 0, 0])
    np.testing.assert_allclose(sparse.q(2, 0), [1 / 3, 1 / 3, 0, 1 / 3])


def test_edge_density_worked_by_hand_on_the_square(square):
    # density="edges": H over the square's 8 edges of their made commands, plus one per edge of the path.
    selector = GraphSearchSelector(square, seed=0, density="edges")
    # Nothing reached yet, at 0. →1: {0→1}, H=0. →2: {0→2}, H=0. →3 via 1: {0→1, 1→3}, H=1. Goal 3; command 1.
    assert selector.scores(0, np.zeros(4)) == {1: 0.0, 2: 0.0, 3: 1.0}
    assert selector.next_goal(0, np.zeros(4)) == 1 and selector.last_target == 3
    # 0→1 made twice (and commanded a third time, in vain). →1: {0→1: 3}, H=0. →2: {0→1: 2, 0→2: 1},
    # H=0.9183. →3: {0→1: 3, 1→3: 1}, H=0.8113. Goal 2 wins, whatever the goal-state ρ says.
    for reached in (True, True, False):
        square.add_practice_command(0, 1, reached)
    scores = selector.scores(0, np.array([0, 5, 0, 0]))
    assert scores == pytest.approx({1: 0.0, 2: 0.9183, 3: 0.8113}, abs=1e-4)
    assert selector.next_goal(0, np.zeros(4)) == 2
    with pytest.raises(ValueError, match="density"):
        GraphSearchSelector(square, density="tasks")


def commands_of_failing_edges(density: str, failing: set[tuple[int, int]], *, moves: bool = False,
                              episodes: int = 120) -> int:
    """Practice on the square where the low level never makes the `failing` edges and makes every other:
    how often a failing edge is commanded. `moves`: a failed command still leaves the scene at its goal,
    as when the arm's way home finishes a half-made toggle (the loop counts it made, not reached)."""
    graph = TaskGraph.from_goal_sequence(SQUARE_PLAY, 4)
    selector = GraphSearchSelector(graph, seed=0, patience=2, density=density)
    rho, state, tries = np.zeros(4), 0, 0
    for _ in range(episodes):
        goal = selector.next_goal(state, rho)
        works = (state, goal) not in failing
        tries += not works
        graph.add_practice_command(state, goal, works, made=works or moves)
        state = goal if works or moves else state
        rho[state] += 1
    return tries


def test_edge_density_keeps_commanding_the_edge_that_fails():
    # The goal-state density balances once 1 is visited the long way; the edge density still counts 0 → 1
    # at zero, so practice comes back to it (patience lets the others go first after two misses in a row).
    goals, edges = (commands_of_failing_edges(density, {(0, 1)}) for density in ("goals", "edges"))
    assert edges > 1.5 * goals, (goals, edges)


def test_edge_density_counts_a_toggle_the_arm_finished_as_made():
    # 0 → 1 and 1 → 0 always fail, but each failure leaves the scene at the goal, as when the arm's way
    # home finishes the toggle. Counted as failing, the next try would start from the other end, patience
    # would never see two misses in a row, and the pair would take every one of the 120 episodes. Counted
    # as made, the pair gets its share: 30 commands, against 31 with the goal density.
    tries = commands_of_failing_edges("edges", {(0, 1), (1, 0)}, moves=True)
    assert tries < 0.3 * 120, tries
