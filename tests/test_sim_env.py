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


@pytest.mark.parametrize("action_mode", ["joint", "ee"])
def test_home_arm_brings_the_arm_home_from_anywhere_and_leaves_the_scene(action_mode):
    """Fling the arm away with full-scale actions, then home_arm: every arm joint ends within 0.03 rad of
    home and at rest, the fingers open, the elements where they were, and the ticks are counted."""
    env = make_env("slider,cabinet,knob", seed=3, action_mode=action_mode)
    env.reset_to(0b101)
    rng = np.random.default_rng(0)
    for _ in range(15):
        env.step(rng.choice([-1.0, 1.0], size=env.action_space.shape))
    assert np.abs(env.data.qpos[:7] - HOME_ARM[:7]).max() > 0.2  # really away
    before = env.state[env.task_space.theta]
    obs, ticks = env.home_arm()
    assert 8 < ticks <= 160
    assert np.abs(env.data.qpos[:7] - HOME_ARM[:7]).max() < 0.03 and np.abs(env.data.qvel[:7]).max() < 0.2
    assert env.data.qpos[7:9].min() > 0.03  # fingers open
    assert np.allclose(env.state[env.task_space.theta], before, atol=0.02)
    assert env.task_space.discretize(obs["observation"]) == 0b101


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


def test_ee_action_moves_the_hand_by_the_commanded_displacement():
    """action_mode="ee": a zero action holds the arm (the gravity offset is the env's), and a[:3] moves
    the hand by about a·EE_POS_SCALE per step, in the commanded direction only."""
    from sim.arm import EE_POS_SCALE
    env = make_env("slider,cabinet", seed=4, action_mode="ee")
    assert env.action_space.shape == (7,)
    hand = env.state[18:21]
    for _ in range(10):
        env.step(np.zeros(7))
    assert np.linalg.norm(env.state[18:21] - hand) < 0.01
    hand = env.state[18:21]
    a = np.zeros(7)
    a[0] = 0.2  # 3 cm per step along +x
    for _ in range(5):
        env.step(a)
    moved = env.state[18:21] - hand
    assert 0.5 * 5 * 0.2 * EE_POS_SCALE < moved[0] < 1.2 * 5 * 0.2 * EE_POS_SCALE
    assert np.abs(moved[1:]).max() < 0.3 * moved[0]
    with pytest.raises(ValueError, match="action_mode"):
        make_env("slider", action_mode="cartesian")


def test_ee_action_from_joint_moves_the_hand_as_the_joint_action_does():
    """The conversion the scripted play uses in the ee mode: from one state, a joint-mode action and its
    converted ee action move the hand to within a few millimetres of each other."""
    from sim.arm import ee_action_from_joint
    joint, ee = make_env("slider", seed=5), make_env("slider", seed=5, action_mode="ee")
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-0.5, 0.5, 9)
        converted = ee_action_from_joint(ee.arm, ee.observed_qpos, a, ee.dt)
        joint.step(a)
        ee.step(converted)
        assert np.linalg.norm(joint.state[18:21] - ee.state[18:21]) < 0.005
