"""`core.evaluation.run_task`, the paper's long-horizon protocol, case by case on the real kitchen: the
low level is a scripted act function (the scripted demonstrator driving the commanded toggle, or a
still arm), the high level the real TaskGraph."""
from __future__ import annotations

import numpy as np
import pytest

from core.evaluation import first_tries, run_task
from core.graph import TaskGraph
from sim.demonstrator import ScriptedDemonstrator
from sim.env import make_env

T = 250  # steps per sub-goal: a scripted toggle takes up to 200 (DemonstratorConfig.max_toggle_steps)


def demonstrator_act(env, misdirect: dict[int, int] | None = None):
    """An act function that toggles, with the scripted demonstrator, the element the commanded goal
    changes. `misdirect` {commanded goal: element}: the first time that goal is commanded, toggle this
    element instead, so the episode lands in another goal state than the one commanded."""
    ts, demonstrator = env.task_space, ScriptedDemonstrator(env, np.random.default_rng(0))
    misdirect = dict(misdirect or {})
    held: dict = {"goal": None, "stream": iter(())}

    def act(x: np.ndarray) -> np.ndarray:
        goal = int(np.argmax(x[-ts.n_goals:]))
        if goal != held["goal"]:  # a new command: start the toggle it asks for
            current = ts.discretize(env.state)
            element = misdirect.pop(goal, None)
            if element is None:
                element = ((current ^ goal) & -(current ^ goal)).bit_length() - 1  # the lowest changed bit
            held["goal"], held["stream"] = goal, demonstrator.toggle(element, ts.bit(current ^ (1 << element), element))
        return next(held["stream"], np.zeros(env.action_space.shape[0]))

    return act


def still(x: np.ndarray) -> np.ndarray:
    return np.zeros(9)


@pytest.fixture(scope="module")
def kitchen():
    """slider (bit 0), cabinet (bit 1); with the cabinet open the slider is blocked, so the graph is
    0 ↔ 1, 0 ↔ 2, 1 ↔ 3 (no 2 ↔ 3), as the demonstrator plays it."""
    return make_env(("slider", "cabinet"), seed=3), TaskGraph.from_goal_sequence([0, 1, 3, 1, 0, 2, 0], 4)


def test_success_counts_the_sub_goals_commanded(kitchen):
    env, graph = kitchen
    result = run_task(env, demonstrator_act(env), graph, start=0, goal=3, max_steps=T, max_high_level_steps=6)
    assert result.success and result.subgoals == [1, 3] and result.path == [0, 1, 3]
    assert result.path_length == 2  # the optimum for two elements


def test_replans_from_where_a_sub_goal_landed(kitchen):
    env, graph = kitchen
    assert graph.plan(1, 2) == [0, 2]
    # commanded 0 (close the slider), the arm opens the cabinet instead and lands in 3; the plan from 3
    # to 2 goes back through 1 and 0
    act = demonstrator_act(env, misdirect={0: 1})
    result = run_task(env, act, graph, start=1, goal=2, max_steps=T, max_high_level_steps=6)
    assert result.path == [1, 3, 1, 0, 2] and result.subgoals == [0, 1, 0, 2]
    assert result.success and result.path_length == 4


def test_a_failing_low_level_stops_at_the_sub_goal_cap_and_counts_it(kitchen):
    env, graph = kitchen
    result = run_task(env, still, graph, start=0, goal=3, max_steps=5, max_high_level_steps=6)
    assert not result.success and result.subgoals == [1] * 6 and result.path == [0] * 7
    assert result.path_length == 6
    capped = run_task(env, still, graph, start=0, goal=3, max_steps=5, max_high_level_steps=2)
    assert capped.subgoals == [1, 1] and capped.path_length == 2


def test_an_unreachable_goal_counts_the_whole_budget(kitchen):
    env, graph = kitchen
    assert graph.plan(2, 1) == [0, 1]  # reachable in the full graph
    lonely = TaskGraph.from_goal_sequence([0, 1, 0], 4)  # nothing leads out of 2 or into 3
    for start, goal in ((2, 1), (0, 3)):
        result = run_task(env, still, lonely, start=start, goal=goal, max_steps=5, max_high_level_steps=6)
        assert not result.success and result.subgoals == [] and result.path == [start]
        assert result.path_length == 6  # how the paper's no-pretraining row reads 6.0


@pytest.mark.parametrize("arm_home, home_at_end", [("never", False), ("after_failure", True), ("always", True)])
def test_arm_home_between_sub_goals(kitchen, arm_home, home_at_end):
    """A low level that flings the arm away and reaches nothing: with arm_home the arm is driven home
    after each failed sub-goal (so every retry starts from home), without it the arm stays where it went."""
    from sim.scene import HOME_ARM

    env, graph = kitchen

    def fling(x: np.ndarray) -> np.ndarray:
        return np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 0.0, 0.0])

    result = run_task(env, fling, graph, start=0, goal=3, max_steps=8, max_high_level_steps=2, arm_home=arm_home)
    assert not result.success and result.subgoals == [1, 1]
    assert (np.abs(env.data.qpos[:7] - HOME_ARM[:7]).max() < 0.03) == home_at_end


def test_a_retry_acts_with_its_own_policy_and_first_tries_count_the_rest(kitchen):
    """A first try that stands still and a retry that plays the toggle: the sub-goal is missed once, then
    made by the retry from the goal state where it was missed; first_tries counts 0 of the 1 first command."""
    env, graph = kitchen
    result = run_task(env, still, graph, start=0, goal=1, max_steps=T, max_high_level_steps=6,
                      retry_act=demonstrator_act(env))
    assert result.success and result.subgoals == [1, 1] and result.path == [0, 0, 1]
    assert first_tries([result]) == (0, 1)
    made = run_task(env, demonstrator_act(env), graph, start=0, goal=3, max_steps=T, max_high_level_steps=6,
                    retry_act=still)  # never a retry: the retry policy is never asked
    assert made.path == [0, 1, 3] and first_tries([made, result]) == (2, 3)
