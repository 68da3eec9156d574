"""Discretization, `reached` and the appendix reward on hand-set states (real kitchen kinematics)."""
import numpy as np
import pytest

from sim.task_space import KitchenTaskSpace


@pytest.fixture(scope="module")
def ts3():
    return KitchenTaskSpace("slider,cabinet,knob")


def test_bits_follow_element_order(ts3):
    assert ts3.n_goals == 8 and ts3.dim == 36
    assert ts3.label(5) == "slider open · cabinet closed · knob turned"
    for g in range(8):
        assert ts3.discretize(ts3.goal_observation(g)) == g
        assert ts3.reached(ts3.goal_observation(g), g)


def test_threshold_is_halfway_and_epsilon_relative(ts3):
    s = ts3.goal_observation(0)
    s[ts3.theta] = [0.19, 0.70, -0.45]  # slider past half of 0.37, cabinet short of 0.725, knob past -0.44
    assert ts3.discretize(s) == 0b101
    assert not ts3.reached(s, 0b101)  # half-way is not within ε of anything
    s[ts3.theta] = [0.37 - 0.05, 0.2, -0.88 + 0.1]  # within 0.15·span of open, closed, turned
    assert ts3.reached(s, 0b101) and ts3.discretize(s) == 0b101
    s[ts3.theta.start] = 0.37 - 0.06  # slider 6 cm short: outside 0.15 · 0.37 = 5.55 cm
    assert not ts3.reached(s, 0b101)


def test_reward_negative_and_zero_at_goal(ts3):
    goal, start = 0b010, 0b000  # open the cabinet
    at_goal = ts3.goal_observation(goal)
    assert ts3.reward(at_goal, goal, start) == pytest.approx(0.0, abs=1e-4)
    away = ts3.goal_observation(start)
    r_far = ts3.reward(away, goal, start)
    # halfway open, hand on the handle: better than closed with the hand at home
    half = ts3.goal_observation(start)
    half[ts3.theta.start + 1] = 0.7
    half[18:21] = ts3.goal_observation(goal)[ts3.handles][3:6]
    assert r_far < ts3.reward(half, goal, start) < 0.0
    # the reach term: -20 · distance from end effector to the cabinet handle
    dist = np.linalg.norm(away[18:21] - away[ts3.handles][3:6])
    assert r_far == pytest.approx(-20 * dist - 20 * 1.45, rel=1e-4)


def test_reward_when_goal_equals_start_keeps_scene(ts3):
    s = ts3.goal_observation(3)
    assert ts3.reward(s, 3, 3) == pytest.approx(0.0, abs=1e-4)
    s[ts3.theta.start + 2] = -0.2  # knob nudged: penalised although the goal does not name it
    assert ts3.reward(s, 3, 3) == pytest.approx(-20 * 0.2, rel=1e-3)


def test_goal_encodings():
    onehot = KitchenTaskSpace("slider,cabinet")
    vector = KitchenTaskSpace("slider,cabinet", goal_encoding="vector")
    assert onehot.encode_goal(2).tolist() == [0, 0, 1, 0]
    assert np.allclose(vector.encode_goal(3), vector.goal_observation(3))
    with pytest.raises(ValueError, match="goal_encoding"):
        KitchenTaskSpace("slider", goal_encoding="bits")
    with pytest.raises(ValueError, match="unknown element"):
        KitchenTaskSpace("slider,oven")
