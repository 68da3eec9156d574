"""The practice loop on a robot behind the robot server (app/robot/remote_env.py), loopback gRPC, the
real MuJoCo kitchen on the robot's side:

- same seed, same run: a smoke run through the served kitchen records the same practice episodes, bit
  for bit, as the kitchen in process (the robot reports states; reward and goal states are computed
  on the supervisor's side from the same float64 vector);
- a robot that cannot place its scene has each evaluation start state set by a human through the
  setup gate, asked again while the robot's own reading disagrees, and not asked when it already reads it;
- the env's declared capabilities decide, never a flag: no RESET_TO on a robot, so a long-horizon
  query on its live policy is refused rather than moving the robot under practice.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.assembly import build_loop
from app.robot.kitchen_robot import KitchenRobot
from app.robot.remote_env import RemotePracticeEnv, RobotMismatch
from app.robot.client import RobotClient
from app.robot.server import serve_robot
from app.robot.target import RobotTarget
from app.robot.tokens import hash_token
from core.config import RunConfig
from core.events import EpisodeEnded, Evaluated, SetupDue
from core.interfaces import RECONNECT, RESET_TO
from core.practice import ImmediateResetGate
from sim.task_space import KitchenTaskSpace

TOKEN = "a-robot-token-for-the-practice-tests"
CONFIG = RunConfig(elements=["slider", "cabinet"], preset="smoke", episodes=12, reset_every=5, seed=3)


class HandSetKitchen(KitchenRobot):
    """The kitchen declared as a real robot: it cannot arrange its scene, a human (the test) does."""

    def spec(self):
        return replace(super().spec(), simulated=False)


@pytest.fixture()
def served(request):
    robot = (request.param if hasattr(request, "param") else KitchenRobot)(("slider", "cabinet"), seed=0)
    server = serve_robot(robot, "127.0.0.1:0", token_hash=hash_token(TOKEN))
    yield robot, RobotTarget("kitchen", f"127.0.0.1:{server.port}", TOKEN)
    server.stop()


class AutoSetups:
    """The setup gate of an `auto_setup` run (app/runs/worker.py): the simulated robot arranges itself."""

    def __init__(self) -> None:
        self.env = None
        self.asked: list[SetupDue] = []

    def wait(self, request: SetupDue) -> bool:
        self.asked.append(request)
        self.env.arrange(request.goal_state)
        return True


def _episodes(loop) -> list[EpisodeEnded]:
    return [e for e in loop.run() if isinstance(e, EpisodeEnded)]


def test_the_served_kitchen_practises_bit_for_bit_as_the_kitchen_in_process(served, tmp_path):
    """The serial loop on both sides: a robot's practice is split by default (its actor beside a learner
    thread, core/learner.py), whose policy at each step depends on the learner's timing."""
    robot, target = served
    cache = tmp_path / "cache"
    local = build_loop(CONFIG, tmp_path / "local", ImmediateResetGate(), cache_dir=cache)
    setups = AutoSetups()
    remote = build_loop(CONFIG, tmp_path / "remote", ImmediateResetGate(), cache_dir=cache, robot=target,
                        setup_gate=setups)
    assert remote.settings.actor_learner
    remote.settings = replace(remote.settings, actor_learner=False)
    setups.env = remote.env
    assert RESET_TO not in remote.env.capabilities and RECONNECT in remote.env.capabilities
    ours, theirs = _episodes(local), _episodes(remote)
    remote.env.close()
    assert len(ours) == len(theirs) == CONFIG.episodes
    for a, b in zip(ours, theirs):
        assert (a.commanded_goal, a.start_state, a.end_state, a.reached, a.ret, a.steps, a.human_resets) == \
               (b.commanded_goal, b.start_state, b.end_state, b.reached, b.ret, b.steps, b.human_resets)
        np.testing.assert_array_equal(a.states, b.states)
    # the final evaluation set each start state through the gate, unless the robot already read it
    assert setups.asked and all(s.attempt == 1 and s.reading != s.goal_state for s in setups.asked)


@pytest.mark.parametrize("served", [HandSetKitchen], indirect=True)
def test_a_robot_that_cannot_arrange_its_scene_is_set_up_by_a_human_until_it_reads_right(served, tmp_path):
    robot, target = served

    class Human:
        """Says "set" once without touching the scene, then sets it by hand."""

        def __init__(self) -> None:
            self.asked: list[SetupDue] = []

        def wait(self, request: SetupDue) -> bool:
            self.asked.append(request)
            if request.attempt > 1:
                robot.env.reset_to(request.goal_state)
            return True

    human = Human()
    config = CONFIG.model_copy(update={"episodes": 2})
    loop = build_loop(config, tmp_path / "run", ImmediateResetGate(), cache_dir=tmp_path / "cache", robot=target,
                      setup_gate=human)
    events = list(loop.run())
    loop.env.close()
    evaluation = next(e for e in events if isinstance(e, Evaluated))
    assert len(evaluation.tasks) == 4
    first, again = human.asked[0], human.asked[1]
    assert (again.goal_state, again.attempt) == (first.goal_state, 2)
    assert "the robot reads" in again.reason and first.reason is None
    # every task started where it was asked to (the robot's own reading agreed before it began)
    assert [t.path[0] for t in evaluation.tasks] == [t.start for t in evaluation.tasks]
    with pytest.raises(ValueError, match="practises on a robot"):
        loop.long_horizon(0, 3)


def test_a_robot_with_other_elements_is_refused_naming_them(served):
    _, target = served
    client = RobotClient(target.address, target.token)
    with pytest.raises(RobotMismatch, match=r"has elements \['slider', 'cabinet'\], the run asks for \['knob'\]"):
        RemotePracticeEnv(client, KitchenTaskSpace(["knob"]))
    client.close()
