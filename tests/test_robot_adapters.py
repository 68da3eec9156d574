"""Robots that are not our kitchen, served: a LeRobot-style robot through LeRobotAdapter (a small fake
with LeRobot's methods), and the stock gymnasium-robotics FrankaKitchen-v1 in our state layout."""
from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.robot.client import RobotClient, RobotRefused
from app.robot.gym_kitchen import GymKitchenRobot
from app.robot.interface import ElementSpec
from app.robot.lerobot_adapter import LeRobotAdapter
from app.robot.server import RobotServer, serve_robot
from app.robot.tokens import hash_token
from sim.layout import state_dim

TOKEN = "adapter-token"


class FakeLeRobot:
    """LeRobot's Robot contract for a 2-joint position-controlled arm beside a drawer, plus a 3-axis
    wrist force: each command moves the joints halfway to their target."""

    observation_features = {"shoulder.pos": float, "elbow.pos": float, "drawer.pos": float, "wrist.force": (3,)}
    action_features = {"shoulder.pos": float, "elbow.pos": float}

    def __init__(self) -> None:
        self.joints = {"shoulder.pos": 0.5, "elbow.pos": -0.5}
        self.sent: list[dict[str, float]] = []
        self.connected = False

    def connect(self) -> None:
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def get_observation(self) -> dict:
        assert self.connected
        return {**self.joints, "drawer.pos": 0.1, "wrist.force": np.array([0.0, 1.0, 2.0])}

    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        assert self.connected and set(action) == set(self.action_features)
        self.sent.append(dict(action))
        for k, target in action.items():
            self.joints[k] += 0.5 * (target - self.joints[k])
        return action


def _serve(robot) -> RobotServer:
    return serve_robot(robot, "127.0.0.1:0", token_hash=hash_token(TOKEN))


@pytest.fixture
def lerobot() -> Iterator[tuple[FakeLeRobot, RobotClient, RobotServer]]:
    fake = FakeLeRobot()
    adapter = LeRobotAdapter(fake, robot_id="fake-arm", state_keys=["shoulder.pos", "elbow.pos", "drawer.pos", "wrist.force"],
                             action_low=(-1.0, -1.0), action_high=(1.0, 1.0), control_rate_hz=50.0,
                             home_pose={"shoulder.pos": 0.0, "elbow.pos": 0.0},
                             elements=[ElementSpec("drawer", 2, 0.0, 0.3)], home_tolerance=0.01)
    server = _serve(adapter)
    client = RobotClient(server.address, TOKEN)
    yield fake, client, server
    client.close()
    server.stop(grace_s=0)


def test_a_lerobot_robot_is_served_through_the_adapter(lerobot):
    fake, client, server = lerobot
    spec = client.connect().spec
    assert (spec.robot_id, spec.observation_dim, spec.paced, spec.simulated, spec.state_layout) == (
        "fake-arm", 6, True, False, "custom")
    assert client.observe().tolist() == [0.5, -0.5, 0.1, 0.0, 1.0, 2.0]
    assert client.act(np.array([0.9, 3.0])).tolist()[:2] == pytest.approx([0.7, 0.25])
    assert fake.sent[-1] == {"shoulder.pos": 0.9, "elbow.pos": 1.0}  # clipped by the robot's server
    start = time.monotonic()
    for _ in range(5):
        client.act(np.array([0.9, 1.0]))
    assert time.monotonic() - start >= 5 * 0.02 * 0.9  # the client keeps the robot's 50 Hz
    with pytest.raises(RobotRefused, match="not simulated"):
        client.arrange(1)


def test_the_adapter_holds_the_last_observed_joints_homes_and_disconnects(lerobot):
    fake, client, server = lerobot
    client.connect()
    client.act(np.array([0.9, 0.9]))
    time.sleep(0.15)  # more than 2 periods without an action: the watchdog holds
    assert client.status().holds == 1
    assert fake.sent[-1] == {k: fake.joints[k] for k in FakeLeRobot.action_features}
    state, ticks = client.home()
    assert 1 < ticks < 20 and np.abs(state[:2]).max() <= 0.01
    server.stop(grace_s=0)
    assert not fake.connected


def test_the_adapter_refuses_keys_the_robot_does_not_have():
    with pytest.raises(ValueError, match="hand.pos not among the robot's observation features"):
        LeRobotAdapter(FakeLeRobot(), robot_id="fake-arm", state_keys=["hand.pos"], action_low=(-1, -1),
                       action_high=(1, 1), control_rate_hz=50.0, home_pose={})


def test_the_stock_gymnasium_kitchen_is_served_in_our_state_layout():
    server = _serve(GymKitchenRobot(("slide cabinet", "hinge cabinet")))
    client = RobotClient(server.address, TOKEN)
    try:
        info = client.connect()
        assert (info.robot_id, info.spec.observation_dim, info.spec.simulated) == ("gym-franka-kitchen", state_dim(2), True)
        assert [(e.name, e.index) for e in info.spec.elements] == [("slider", 24), ("cabinet", 25)]
        rng = np.random.default_rng(0)
        states = [client.act(a) for a in rng.uniform(-1, 1, (20, 9))]
        assert all(s.shape == (32,) and np.isfinite(s).all() for s in states)
        assert not np.allclose(states[0][:9], states[-1][:9])  # the arm moved
        arranged = client.arrange(3, seed=1)
        assert arranged[24:26].tolist() == [0.37, 1.45]
        _, ticks = client.home()
        assert ticks >= 8
    finally:
        client.close()
        server.stop(grace_s=0)
