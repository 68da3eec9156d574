"""The scripted demonstrator toggles each default element open and closed from a few start states."""
import numpy as np
import pytest

from sim.demonstrator import DemonstratorConfig, ScriptedDemonstrator, allowed_toggles
from sim.env import make_env


def run_toggle(env, demonstrator, element, target):
    """Step the demonstrator's toggle; True once the target goal state is reached."""
    for steps, action in enumerate(demonstrator.toggle(element, (target >> element) & 1), start=1):
        env.step(action)
        if env.task_space.reached(env.state, target):
            return steps
        if steps >= 200:
            break
    return None


@pytest.mark.parametrize("start", [0b00, 0b10])
def test_open_and_close_each_element(start):
    env = make_env("slider,cabinet", seed=start)
    env.reset_to(start)
    demonstrator = ScriptedDemonstrator(env, np.random.default_rng(start))
    state = start
    for element in allowed_toggles(env.task_space.elements, start):
        for _ in range(2):  # toggle, then toggle back
            target = state ^ (1 << element)
            steps = run_toggle(env, demonstrator, element, target)
            assert steps is not None and steps <= 200, f"{state}->{target} failed"
            state = target


def test_knob_turn_and_back():
    env = make_env("slider,cabinet,knob", seed=5)
    env.reset_to(0b010)  # cabinet open: the knob is reached under the open door
    demonstrator = ScriptedDemonstrator(env, np.random.default_rng(5))
    assert run_toggle(env, demonstrator, 2, 0b110)
    assert run_toggle(env, demonstrator, 2, 0b010)


@pytest.mark.parametrize("start", [0b0000, 0b0111])
def test_light_on_and_off(start):
    """The light switch, from all closed and from the other three open (the cabinet door beside it)."""
    env = make_env("slider,cabinet,knob,light", seed=start)
    env.reset_to(start)
    demonstrator = ScriptedDemonstrator(env, np.random.default_rng(start))
    assert run_toggle(env, demonstrator, 3, start | 0b1000)
    assert run_toggle(env, demonstrator, 3, start)


def test_the_open_cabinet_rules_out_the_slider_and_switching_the_light_off():
    assert allowed_toggles(("slider", "cabinet"), 0b10) == [1]
    assert allowed_toggles(("slider", "cabinet", "knob"), 0b011) == [1, 2]
    assert allowed_toggles(("slider", "cabinet"), 0b01) == [0, 1]
    four = ("slider", "cabinet", "knob", "light")
    assert allowed_toggles(four, 0b1010) == [1, 2] and allowed_toggles(four, 0b0010) == [1, 2, 3]
    assert allowed_toggles(four, 0b1001) == [0, 1, 2, 3]


def test_actions_depend_on_the_scene_not_on_the_demonstrator_history():
    """What a policy must imitate: mid-transit, a demonstrator that has driven the arm for 20 steps
    and a fresh one asked for the same toggle emit the same action (no hidden integrator)."""
    env = make_env("slider,cabinet", seed=3)
    config = DemonstratorConfig(action_noise=0.0, transit_noise=0.0)
    used = ScriptedDemonstrator(env, np.random.default_rng(0), config).toggle(0, 1)
    for _ in range(20):
        env.step(next(used))
    fresh = ScriptedDemonstrator(env, np.random.default_rng(1), config).toggle(0, 1)
    np.testing.assert_allclose(next(used), next(fresh), atol=1e-6)
