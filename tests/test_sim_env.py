"""The practice env on the real MuJoCo kitchen: reset-free steps, resets, action semantics."""
import numpy as np
import pytest

from sim.env import make_env
from sim.scene import HOME_ARM


@pytest.mark.parametrize("elements", ["slider,cabinet", "slider,cabinet,knob"])
def test_reset_to_every_goal(elements):
    env = make_env(elements, seed=1)
    for g in range(env.task_space.n_goals):
        obs, info = env.reset_to(g)
        assert info["state"] == g and env.task_space.reached(obs["observation"], g)
        obs, _, terminated, truncated, info = env.step(np.zeros(9))
        assert info["state"] == g and not terminated and not truncated


def test_arm_held_away_leaves_elements_in_place():
    """Hold the arm at home (a position target equal to home each step): 150 steps later
    every element is where it was, in a non-trivial goal state."""
    env = make_env("slider,cabinet,knob", seed=2)
    env.reset_to(0b111)
    before = env.state[env.task_space.theta]
    for _ in range(150):
        a = (HOME_ARM - env.observed_qpos) / (2 * env.dt)
        obs, reward, _, _, info = env.step(a)
    assert np.allclose(env.state[env.task_space.theta], before, atol=0.02)
    assert info["state"] == 0b111 and np.abs(env.data.qpos[:7] - HOME_ARM[:7]).max() < 0.1


def test_observation_goal_and_reward_follow_set_goal():
    env = make_env("slider,cabinet", seed=0)
    obs, info = env.reset()
    assert obs["observation"].shape == (32,) and obs["desired_goal"].tolist() == [1, 0, 0, 0]
    assert env.observation_space.contains(obs)
    env.set_goal(2)
    obs, r, *_ , info = env.step(np.zeros(9))
    assert obs["desired_goal"].tolist() == [0, 0, 1, 0] and r < -20 and not info["reached"]
    with pytest.raises(ValueError):
        env.set_goal(4)


def test_action_is_a_position_target_relative_to_observed_q():
    """q_target = q_observed + 2·a·dt (FrankaKitchen-v1 semantics), and reset refreshes q_observed."""
    env = make_env("slider,cabinet", seed=3)
    env.reset()
    q0 = env.observed_qpos
    assert np.allclose(q0, env.data.qpos[:9], atol=2e-3)
    a = np.zeros(9)
    a[0] = 0.5
    env.step(a)
    assert env.data.ctrl[0] == pytest.approx(q0[0] + 2 * 0.5 * env.dt)
    assert env.data.qpos[0] - q0[0] > 0.03  # the joint moved toward its target
